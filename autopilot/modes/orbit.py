"""Orbit (PX4 POSCTL sub-mode ORBIT, flown by MAV_CMD_DO_ORBIT): an entry move to the circle,
then the circle, for a number of turns (0: until another mode), then Hold."""

from __future__ import annotations

import math

import numpy as np

from autopilot.events import INFO
from autopilot.modes import trajectory as tj
from autopilot.modes.base import FlightMode, register
from autopilot.wire import PX4_AUTO_LOITER, PX4_MAIN_AUTO, PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT


@register
class Orbit(FlightMode):
    key = (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT)
    name = "Orbit"
    not_selectable = "Orbit: use MAV_CMD_DO_ORBIT"

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        self.turns: float | None = None  #: None: not orbiting
        self._segment: np.ndarray | None = None  #: the circle, once the entry move is done

    def begin(self, t_us: int, centre: np.ndarray, radius: float, v_signed: float,
              yaw_mode: int, turns: float) -> None:
        self.turns = turns
        self.nav.plan_orbit(t_us, centre, radius, v_signed, yaw_mode)
        self._segment = None

    def update(self, t_us: int, s: np.ndarray) -> None:
        if self.turns is None:
            return
        if self._segment is None:
            if self.nav.move_done(t_us):
                self._segment = self.nav.start_orbit(t_us)
            return
        if self.turns > 0 and abs(tj.orbit_angle(self._segment, t_us * 1e-6)) >= \
                2.0 * math.pi * self.turns:
            self.host.text(t_us, "Orbit complete, holding", INFO)
            self.host.switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER))

    def exit(self, t_us: int) -> None:
        self.turns = None
