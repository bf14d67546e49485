"""Mission (PX4 AUTO_MISSION): the uploaded mission flown item by item by the
``MissionRunner``; switching away pauses it, switching back resumes the current item."""

from __future__ import annotations

import numpy as np

from autopilot.events import INFO
from autopilot.modes.base import FlightMode, Refusal, register
from autopilot.modes.mission_runner import STATE_ACTIVE, MissionItem, MissionRunner
from autopilot.morphing import FoldState
from autopilot.params import ParamTable
from autopilot.wire import (
    EVENT_MISSION_ITEM,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_RTL,
    PX4_MAIN_AUTO,
)


@register
class Mission(FlightMode):
    """PX4 AUTO_MISSION: the uploaded mission, item by item (``MissionRunner``); switching
    away pauses it, switching back resumes the current item."""

    key = (PX4_MAIN_AUTO, PX4_AUTO_MISSION)
    name = "Mission"
    kept_on_disarm = True
    ends_takeoff_itself = True
    handles_fold_failure = True  # it pauses in Hold itself

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        self.runner = MissionRunner(self, host.nav)

    # -- what the runner needs (MissionHost) ------------------------------------------------

    @property
    def p(self) -> ParamTable:
        return self.host.p

    @property
    def home(self) -> np.ndarray:
        return self.host.home

    @property
    def landed(self) -> bool:
        return self.host.flight.landed

    def item_position(self, item: MissionItem) -> np.ndarray:
        """World ENU position of an item now; NaN where it gives none."""
        if item.position is None:
            return np.full(3, np.nan)
        return item.position.resolve(float(self.host.home[2]), self.host.flight.ground_z)

    def text(self, t_us: int, text: str, severity: int = INFO) -> None:
        self.host.text(t_us, text, severity)

    def fold(self, t_us: int, config_id: int, duration_s: float | None) -> Refusal | None:
        return self.host.fold(t_us, config_id, duration_s)

    def set_arm_angle(self, t_us: int, arm: int, angle: float) -> Refusal | None:
        return self.host.set_arm_angle(t_us, arm, angle)

    def fold_state(self) -> tuple[FoldState, str]:
        return self.host.fold_state()

    def pause_mission_to_hold(self, t_us: int) -> None:
        self.host.switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER))

    def mission_return(self, t_us: int) -> None:
        self.host.switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_RTL))

    def mission_reached(self, t_us: int, seq: int) -> None:
        self.host.emit(t_us, EVENT_MISSION_ITEM, float(seq), f"Mission: item {seq} reached",
                       INFO)

    def mission_complete(self, t_us: int) -> None:
        self.host.text(t_us, "Mission finished, holding", INFO)
        if not self.host.flight.landed:
            self.nav.stop(t_us)

    # -- the mode -----------------------------------------------------------------------------

    def can_enter(self, t_us: int) -> Refusal | None:
        return None if self.runner.items else Refusal("Mission: no mission uploaded")

    def enter(self, t_us: int) -> None:
        if self.host.armed:
            self.runner.start(t_us)

    def on_armed(self, t_us: int) -> None:
        self.runner.start(t_us)

    def update(self, t_us: int, s: np.ndarray) -> None:
        self.runner.update(t_us, s)

    def exit(self, t_us: int) -> None:
        self.runner.pause()

    def on_disarmed(self, t_us: int) -> None:
        if self.runner.state == STATE_ACTIVE:
            self.runner.pause()

    def delays_auto_disarm(self) -> bool:
        return self.runner.state == STATE_ACTIVE  # waiting on the ground for its takeoff
