"""Mission items and their execution in Mission mode.

An item is kept exactly as the MAVLink mission protocol carries it (MISSION_ITEM_INT fields:
x, y are degE7 in global frames and metres x 1e4 in local frames), so a download returns what
was uploaded. The runner executes one item at a time through the commander's moves: take-off,
waypoints (a smooth stop at each, hold time, acceptance radius), loiter unlimited / time /
turns, the fold command, change speed, jump, delays, land and return. Items it cannot execute
are accepted at upload and skipped at run time with a warning (PX4/ArduPilot practice).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from autopilot.events import INFO, WARNING
from autopilot.frames import Position
from autopilot.modes import trajectory as tj
from autopilot.modes.base import Refusal
from autopilot.modes.navigator import Navigator
from autopilot.morphing import FoldState
from autopilot.params import ParamTable
from autopilot.wire import MissionCommand, arm_angle


class MissionHost(Protocol):
    """What the runner needs besides the navigation API (the Mission mode provides it)."""

    p: ParamTable
    home: np.ndarray
    landed: bool

    def item_position(self, item: MissionItem) -> np.ndarray: ...

    def text(self, t_us: int, text: str, severity: int = INFO) -> None: ...

    def fold(self, t_us: int, config_id: int, duration_s: float | None) -> Refusal | None: ...

    def set_arm_angle(self, t_us: int, arm: int, angle: float) -> Refusal | None: ...

    def fold_state(self) -> tuple[FoldState, str]: ...

    def pause_mission_to_hold(self, t_us: int) -> None: ...

    def mission_return(self, t_us: int) -> None: ...

    def mission_reached(self, t_us: int, seq: int) -> None: ...

    def mission_complete(self, t_us: int) -> None: ...


#: MISSION_CURRENT.mission_state values (MISSION_STATE enum).
STATE_NO_MISSION, STATE_NOT_STARTED, STATE_ACTIVE = 1, 2, 3
STATE_PAUSED, STATE_COMPLETE = 4, 5

#: Items the runner executes; anything else is skipped with a warning.
NAV_COMMANDS = {
    MissionCommand.NAV_WAYPOINT, MissionCommand.NAV_LOITER_UNLIM,
    MissionCommand.NAV_LOITER_TURNS, MissionCommand.NAV_LOITER_TIME,
    MissionCommand.NAV_RETURN_TO_LAUNCH, MissionCommand.NAV_LAND, MissionCommand.NAV_TAKEOFF,
    MissionCommand.NAV_DELAY,
}
DO_COMMANDS = {
    MissionCommand.DO_CHANGE_SPEED, MissionCommand.FOLD, MissionCommand.DO_SET_ACTUATOR,
    MissionCommand.DO_JUMP, MissionCommand.CONDITION_DELAY,
}
SUPPORTED_COMMANDS = NAV_COMMANDS | DO_COMMANDS

#: A waypoint that is not reached this long after its move ended is given up on [s].
REACH_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class MissionItem:
    """One item, as MISSION_ITEM_INT carries it."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = 0
    #: Where it flies to and its heading (ENU yaw), decoded from the wire when the plan is
    #: stored (None: nowhere / keep the current one).
    position: Position | None = field(default=None, compare=False)
    yaw: float | None = field(default=None, compare=False)


class MissionRunner:
    """Executes a mission item by item for the commander's Mission mode."""

    def __init__(self, host: MissionHost, nav: Navigator) -> None:
        self.host = host
        self.nav = nav
        self.items: list[MissionItem] = []
        self.seq = 0  #: the current item
        self.state = STATE_NO_MISSION
        self.cruise: float | None = None  #: DO_CHANGE_SPEED for this mission [m/s]
        self._phase = ""
        self._t_phase_us = 0
        self._target: np.ndarray | None = None
        self._jumps: dict[int, int] = {}
        self._orbit_seg: np.ndarray | None = None
        self._turns = 0.0
        self._hold_s = 0.0

    # -- plan management ---------------------------------------------------------------------

    def load(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        flagged = [i for i, it in enumerate(self.items) if it.current]
        self.seq = flagged[0] if len(flagged) == 1 else 0
        self.state = STATE_NOT_STARTED if self.items else STATE_NO_MISSION
        self.cruise = None
        self._jumps.clear()
        self._phase = ""

    def set_current(self, seq: int) -> None:
        self.seq = seq
        self._phase = ""
        if self.state == STATE_COMPLETE:
            self.state = STATE_PAUSED

    # -- execution -----------------------------------------------------------------------------

    def start(self, t_us: int) -> None:
        """(Re)start the current item from where the vehicle is."""
        if not self.items:
            return
        if self.state == STATE_COMPLETE:
            self.seq = 0
            self._jumps.clear()
        self.state = STATE_ACTIVE
        self._begin(t_us)

    def pause(self) -> None:
        if self.state == STATE_ACTIVE:
            self.state = STATE_PAUSED
        self._phase = ""

    def update(self, t_us: int, s: np.ndarray) -> None:
        if self.state != STATE_ACTIVE or not self.items:
            return
        if self._phase == "":
            self._begin(t_us)
        item = self.items[self.seq]
        host, nav = self.host, self.nav
        elapsed = (t_us - self._t_phase_us) * 1e-6
        if self._phase == "implicit":
            if nav.climb_done(t_us, s):
                self._begin(t_us)  # the item itself, now in the air
        elif self._phase == "takeoff":
            if nav.climb_done(t_us, s):
                self._next(t_us)
        elif self._phase == "goto":
            own_radius = item.command == MissionCommand.NAV_WAYPOINT and item.param2 > 0
            radius = item.param2 if own_radius else host.p["NAV_ACC_RAD"]
            if nav.move_done(t_us) and self._target is not None:
                dist = float(np.linalg.norm(s[0:3] - self._target))
                late = (t_us - nav.move_end_us) * 1e-6 > REACH_TIMEOUT_S
                if dist <= radius or late:
                    if late:
                        host.text(t_us, f"Mission: item {self.seq} not reached ({dist:.1f} m), "
                               "going on", WARNING)
                    self._arrived(t_us)
        elif self._phase == "hold":
            if elapsed >= self._hold_s:
                self._next(t_us)
        elif self._phase == "orbit_entry":
            if nav.move_done(t_us):
                self._orbit_seg = nav.start_orbit(t_us)
                self._set_phase(t_us, "orbit")
        elif self._phase == "orbit":
            if self._orbit_seg is not None and abs(
                tj.orbit_angle(self._orbit_seg, t_us * 1e-6)
            ) >= 2.0 * math.pi * self._turns:
                nav.stop(t_us)
                self._next(t_us)
        elif self._phase == "fold":
            status, reason = host.fold_state()
            if status is FoldState.DONE:
                self._next(t_us)
            elif status is FoldState.FAILED:
                host.text(t_us, f"Mission: fold failed ({reason}), holding", WARNING)
                host.pause_mission_to_hold(t_us)
        elif self._phase == "land":
            if host.landed:
                self._reached(t_us)
                self.state = STATE_COMPLETE
        elif self._phase == "loiter_forever":
            pass

    # -- items ---------------------------------------------------------------------------------

    def _set_phase(self, t_us: int, phase: str) -> None:
        self._phase = phase
        self._t_phase_us = t_us

    def _begin(self, t_us: int) -> None:
        host, nav = self.host, self.nav
        if self.seq >= len(self.items):
            self._complete(t_us)
            return
        item = self.items[self.seq]
        cmd = item.command
        if cmd not in SUPPORTED_COMMANDS:
            host.text(t_us, f"Mission: item {self.seq} command {cmd} not supported, skipped",
                   WARNING)
            self._next(t_us, reached=False)
            return
        if host.landed and cmd == MissionCommand.NAV_LAND:
            # already down (a waypoint on the ground before it): the landing is done
            self._next(t_us)
            return
        if host.landed and cmd not in (MissionCommand.NAV_TAKEOFF, MissionCommand.FOLD,
                                       MissionCommand.DO_CHANGE_SPEED,
                                       MissionCommand.DO_SET_ACTUATOR, MissionCommand.DO_JUMP):
            # on the ground without a takeoff item: take off first, as PX4 does
            host.text(t_us, "Mission: taking off first", INFO)
            nav.climb_from_ground(t_us, host.home[2] + host.p["MIS_TAKEOFF_ALT"])
            self._set_phase(t_us, "implicit")
            return
        pos = host.item_position(item)
        yaw = item.yaw
        speed = self.cruise
        if cmd == MissionCommand.NAV_TAKEOFF:
            alt = pos[2] if math.isfinite(pos[2]) else host.home[2] + host.p["MIS_TAKEOFF_ALT"]
            if host.landed:
                nav.climb_from_ground(t_us, alt, yaw)
            else:
                here = nav.reference_state(t_us)
                nav.move_to(t_us, np.array([here[0, 0], here[1, 0], alt]), yaw, speed)
            self._set_phase(t_us, "takeoff")
        elif cmd in (MissionCommand.NAV_WAYPOINT, MissionCommand.NAV_LOITER_UNLIM,
                     MissionCommand.NAV_LOITER_TIME):
            self._target = nav.fill_position(t_us, pos)
            nav.move_to(t_us, self._target, yaw, speed)
            self._set_phase(t_us, "goto")
        elif cmd == MissionCommand.NAV_LOITER_TURNS:
            centre = nav.fill_position(t_us, pos)
            radius = abs(item.param3) if math.isfinite(item.param3) and item.param3 != 0 \
                else host.p["NAV_LOITER_RAD"]
            # MAVLink: positive radius = clockwise seen from above, i.e. negative about ENU z
            direction = -1.0 if not (math.isfinite(item.param3) and item.param3 < 0) else 1.0
            self._turns = max(item.param1, 0.0) if math.isfinite(item.param1) else 1.0
            nav.plan_orbit(t_us, centre, radius, direction * (speed or host.p["MPC_XY_CRUISE"]),
                         tj.YAW_FACE_CENTER)
            self._set_phase(t_us, "orbit_entry")
        elif cmd == MissionCommand.NAV_LAND:
            nav.begin_landing(t_us, nav.fill_position(t_us, pos)[0:2], yaw)
            self._set_phase(t_us, "land")
        elif cmd == MissionCommand.NAV_RETURN_TO_LAUNCH:
            self._reached(t_us)
            self.state = STATE_COMPLETE
            host.mission_return(t_us)
        elif cmd in (MissionCommand.NAV_DELAY, MissionCommand.CONDITION_DELAY):
            self._hold_s = max(item.param1, 0.0) if math.isfinite(item.param1) else 0.0
            if not host.landed:
                nav.stop(t_us)
            self._set_phase(t_us, "hold")
        elif cmd == MissionCommand.DO_CHANGE_SPEED:
            sp = item.param2
            if math.isfinite(sp) and sp > 0:
                self.cruise = min(sp, host.p["MPC_XY_VEL_MAX"])
            elif sp in (-1.0, -2.0) or not math.isfinite(sp):
                self.cruise = None if sp == -2.0 else self.cruise
            self._next(t_us)
        elif cmd == MissionCommand.FOLD:
            duration = item.param2 if math.isfinite(item.param2) and item.param2 > 0 else None
            refusal = host.fold(t_us, int(item.param1), duration)
            if refusal is not None:
                host.text(t_us, f"Mission: fold refused ({refusal.reason}), holding", WARNING)
                host.pause_mission_to_hold(t_us)
                return
            self._set_phase(t_us, "fold")
        elif cmd == MissionCommand.DO_SET_ACTUATOR:
            self._begin_actuator(t_us, item)
        elif cmd == MissionCommand.DO_JUMP:
            self._jump(t_us, item)

    def _begin_actuator(self, t_us: int, item: MissionItem) -> None:
        host = self.host
        values = [item.param1, item.param2, item.param3, item.param4]
        arms = [(i, v) for i, v in enumerate(values) if math.isfinite(v)]
        if len(arms) != 1 or not -1.0 <= arms[0][1] <= 1.0:
            host.text(t_us, f"Mission: item {self.seq} actuator values invalid, skipped", WARNING)
            self._next(t_us, reached=False)
            return
        arm, v = arms[0]
        refusal = host.set_arm_angle(t_us, arm, arm_angle(v))
        if refusal is not None:
            host.text(t_us, f"Mission: arm move refused ({refusal.reason}), holding", WARNING)
            host.pause_mission_to_hold(t_us)
            return
        self._set_phase(t_us, "fold")

    def _jump(self, t_us: int, item: MissionItem) -> None:
        target, repeats = int(item.param1), item.param2
        done = self._jumps.get(self.seq, 0)
        if 0 <= target < len(self.items) and (repeats < 0 or done < repeats):
            self._jumps[self.seq] = done + 1
            self.host.mission_reached(t_us, self.seq)
            self.seq = target
            self._begin(t_us)
        else:
            self._next(t_us)

    def _arrived(self, t_us: int) -> None:
        item = self.items[self.seq]
        if item.command == MissionCommand.NAV_LOITER_UNLIM:
            self._reached(t_us)
            self._set_phase(t_us, "loiter_forever")
            return
        hold = item.param1 if math.isfinite(item.param1) and item.param1 > 0 else 0.0
        if hold > 0:
            self._hold_s = hold
            self._set_phase(t_us, "hold")
        else:
            self._next(t_us)

    def _reached(self, t_us: int) -> None:
        self.host.mission_reached(t_us, self.seq)

    def _next(self, t_us: int, reached: bool = True) -> None:
        if reached:
            self._reached(t_us)
        if self.seq + 1 >= len(self.items):
            self._complete(t_us)
            return
        self.seq += 1
        self._begin(t_us)

    def _complete(self, t_us: int) -> None:
        self.state = STATE_COMPLETE
        self.seq = max(len(self.items) - 1, 0)
        self._phase = "complete"
        self.host.mission_complete(t_us)


__all__ = ["MissionItem", "MissionRunner"]
