"""The commander: arming, mode switching and the order of one decision step, as the
autopilot's Guidance (what produces the reference the controller tracks).

The flight modes are one module each in this package (``base.FlightMode``, registered:
Takeoff, Hold, Position, Offboard, Mission, Return, Land, and Orbit, Position's sub-mode that
MAV_CMD_DO_ORBIT flies); beside the core: the navigator (the reference segment and the moves
on it), the land detector, the pre-arm checks and the failsafes. Every mode drives the
reference through smooth segments (``trajectory``), re-planned from the current reference so
that position, velocity and acceleration stay continuous.

Per tick the commander costs one compiled segment evaluation; its decisions (mode logic,
landing detection, failsafes) run every ``DECIDE_US`` of simulation time. Requests from the
ground (``set_mode``, ``arm``, ``takeoff``, ...) return None when accepted or a ``Refusal``
with the reason; the MAVLink layer turns that into COMMAND_ACK and STATUSTEXT.

Link-loss timeouts (ground-station heartbeats, offboard setpoints) and the failsafe hold are
multiplied by ``link_time_scale``, which the host sets to the speed factor of the simulation,
so that a faster-than-real-time run does not trip them.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot import frames
from autopilot.events import CRITICAL, DEBUG, INFO, Event
from autopilot.io import POS
from autopilot.modes import settings
from autopilot.modes.base import FlightMode, ModeKey, Refusal, registered_modes
from autopilot.modes.failsafe import Failsafe, Pending
from autopilot.modes.hold import Hold
from autopilot.modes.land import Land
from autopilot.modes.land_detector import LandDetector
from autopilot.modes.mission import Mission
from autopilot.modes.mission_runner import STATE_ACTIVE
from autopilot.modes.navigator import FlightState, Navigator
from autopilot.modes.offboard import AttitudeTarget, Offboard
from autopilot.modes.orbit import Orbit
from autopilot.modes.position import Position
from autopilot.modes.prearm import prearm_problem
from autopilot.modes.requests import FlightRequests
from autopilot.modes.rtl import Return
from autopilot.modes.takeoff import Takeoff
from autopilot.params import ParamTable
from autopilot.reference import REF_ATTITUDE
from autopilot.wire import (
    DEFAULT_HOME,
    EVENT_CRASH,
    EVENT_FAILSAFE,
    EVENT_FOLD_FAILED,
    EVENT_LANDED,
    EVENT_MODE,
    EVENT_NUMERICAL,
    EVENT_TEXT,
    NUMERICAL_PLANT,
    px4_custom_mode,
)

DECIDE_US = 20_000  #: period of the mode logic [us of simulation time]

# MAV_LANDED_STATE
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = range(5)

#: Beyond this roll or pitch in flight it is a crash [rad].
FLIP_ANGLE = math.radians(75.0)


class Commander(FlightRequests):
    """PX4-style flight modes producing the reference of an ``Autopilot``."""

    def __init__(
        self,
        autopilot,  # autopilot.vehicle.Autopilot (not imported: it would import us back)
        params: ParamTable | None = None,
        origin: frames.TangentPlane | None = None,
    ) -> None:
        self.ap = autopilot
        self.p = params if params is not None else settings.nav_params()
        self.origin = origin or frames.TangentPlane(*DEFAULT_HOME)
        if autopilot.ekf is not None:  # GNSS positions go into the commander's local frame
            autopilot.ekf.origin = self.origin
        self.link_time_scale = 1.0
        self.flight = FlightState()
        self.nav = Navigator(self.p, self.flight, autopilot.reset_controller)
        self.failsafes = Failsafe(self.p, lambda: self.link_time_scale, self._failsafe_event,
                                  self.switch)
        self.land_detector = LandDetector(self.flight)
        self.mass = float(autopilot.airframe.mass)
        self.g = float(autopilot.airframe.g)
        self.home = np.zeros(3)  #: home position, world ENU [m]
        self.home_yaw = 0.0
        self.home_version = 0  #: incremented when home moves (telemetry re-sends it)
        self.crashed = False
        self.sensors: np.ndarray | None = None  #: the vehicle state, from the first update on
        self._next_decide_us = 0
        self._armed_at_us = 0
        self._fold_failure: str | None = None  #: why an arm transition failed, not yet acted on
        self.modes: dict[ModeKey, FlightMode] = {
            key: cls(self) for key, cls in registered_modes().items()}
        self._hold, self._land = self._mode(Hold), self._mode(Land)
        self._takeoff, self._return = self._mode(Takeoff), self._mode(Return)
        self._orbit, self._offboard = self._mode(Orbit), self._mode(Offboard)
        self._position, self._mission = self._mode(Position), self._mode(Mission)
        self.mission = self._mission.runner
        self.mode: FlightMode = self._hold
        #: Offboard attitude setpoints being flown (their reference is written every tick).
        self.attitude_target: AttitudeTarget | None = None
        self._attitude_in_ref = False
        autopilot.mode = self.mode.key
        autopilot.events.subscribe(self._on_event)

    def _mode(self, cls: type[FlightMode]) -> FlightMode:
        return self.modes[cls.key]

    # =========================================================================================
    # the Guidance interface (every tick): decide (every DECIDE_US), then the reference

    def update(self, t_us: int, state: np.ndarray, ref: np.ndarray) -> None:
        self.decide(t_us, state)
        self.nav.evaluate(t_us, ref)
        target = self.attitude_target
        if target is not None:
            target.write(t_us, state, ref)
            self._attitude_in_ref = True
        elif self._attitude_in_ref:  # once, when attitude setpoints end
            ref[REF_ATTITUDE] = 0.0
            self._attitude_in_ref = False

    def decide(self, t_us: int, state: np.ndarray) -> None:
        """The decision step, if it is due at ``t_us`` (``update`` takes it first; a driver
        that runs the rest of the tick compiled takes it alone)."""
        if t_us >= self._next_decide_us:
            self._next_decide_us = t_us + DECIDE_US
            self._decide(t_us, state)

    @property
    def next_decision_us(self) -> int:
        """When the next decision step runs (the first ``update`` at or after it)."""
        return self._next_decide_us

    def plain_segment(self) -> np.ndarray | None:
        """The navigator's segment when it alone makes the reference until the next decision
        (a driver may then evaluate it in compiled code, ``trajectory.evaluate``); None while
        attitude setpoints write into the reference."""
        if self.attitude_target is not None or self._attitude_in_ref:
            return None
        return self.nav.segment

    def attitude_envelope(self) -> tuple[float, float]:
        """(hover thrust as a share of the largest, tilt limit [rad]) of attitude setpoints."""
        af = self.ap.airframe
        hover = af.mass * af.g / (4.0 * af.b * af.omega_max ** 2)
        tilt = self.ap.params["CTL_TILT_MAX"] if "CTL_TILT_MAX" in self.ap.params else 30.0
        return hover, math.radians(tilt)

    @property
    def landed(self) -> bool:
        return self.flight.landed

    @property
    def ground_z(self) -> float:
        return self.flight.ground_z

    # =========================================================================================
    # state the ground sees

    @property
    def armed(self) -> bool:
        return bool(self.ap.armed)

    @property
    def main(self) -> int:
        """PX4 main mode."""
        return self.mode.key[0]

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(*self.mode.key)

    @property
    def mode_name(self) -> str:
        return self.mode.name

    @property
    def flying(self) -> bool:
        return self.armed and not self.flight.landed

    @property
    def landed_state(self) -> int:
        if self.flight.taking_off and self.armed:
            return LANDED_TAKEOFF
        if self.flight.landed or not self.armed:
            return LANDED_ON_GROUND
        if self.flight.landing:
            return LANDED_LANDING
        return LANDED_IN_AIR

    @property
    def mission_active(self) -> bool:
        """Flying the mission (Mission mode, not paused or finished)."""
        return self.mode is self._mission and self.mission.state == STATE_ACTIVE

    @property
    def failsafe(self) -> Pending | None:
        """A failsafe holding before its action."""
        return self.failsafes.pending

    @property
    def in_failsafe(self) -> bool:
        return self.failsafes.pending is not None or self.failsafes.critical

    def prearm_problem(self) -> str | None:
        """Why arming would be refused now, regardless of the mode; None if it would not."""
        ap = self.ap
        return prearm_problem(self.sensors, self.crashed, self.flight.landed, ap.morphing,
                              ap.airframe, ap.params["MORPH_HOV_MRG"],
                              None if ap.ekf is None else ap.ekf.prearm_problem())

    def home_global(self) -> tuple[float, float, float]:
        """Home as (lat deg, lon deg, alt m AMSL)."""
        return self.origin.to_global(*self.home)

    # =========================================================================================
    # requests from the ground

    def set_mode(self, t_us: int, main: int, sub: int) -> Refusal | None:
        mode = self.modes.get((main, sub) if (main, sub) != (self._hold.key[0], 0)
                              else self._hold.key)  # AUTO without a sub mode: Hold
        if mode is None:
            return Refusal(f"mode {main}/{sub} is not available on this vehicle")
        if mode.not_selectable:
            return Refusal(mode.not_selectable)
        if mode is self.mode:
            return None
        refusal = mode.can_enter(t_us)
        if refusal is not None:
            return refusal
        if mode.requires_armed and not self.armed:
            return Refusal(f"{mode.name}: not armed")
        self.failsafes.user_decision()
        self.switch(t_us, mode.key)
        return None

    def arm(self, t_us: int, force: bool = False) -> Refusal | None:
        if self.armed:
            return None
        if self.crashed:
            return Refusal("Arming denied: vehicle crashed")
        if not force:
            problem = self.prearm_problem()
            if problem is not None:
                return Refusal(f"Arming denied: {problem}")
            if not self.mode.armable:
                return Refusal(f"Arming denied: not in {self.mode_name} mode")
            problem = self.mode.arm_problem(t_us)
            if problem is not None:
                return Refusal(f"Arming denied: {problem}")
        s = self.sensors
        self.ap.arm(t_us, "forced" if force else "")
        self._armed_at_us = t_us
        self.flight.has_flown = False
        self.failsafes.critical = False
        if s is not None and self.flight.landed:
            self.flight.ground_z = float(s[2])
            self._set_home(t_us, np.array(s[POS], dtype=float), float(s[8]), announce=False)
        self.nav.idle = False
        if s is not None:
            self.mode.on_armed(t_us)
        return None

    def disarm(self, t_us: int, force: bool = False, why: str = "") -> Refusal | None:
        if not self.armed:
            return None
        if not force and not self.flight.landed:
            return Refusal("Disarming denied: not landed")
        self.ap.disarm(t_us, why)
        self.flight.taking_off = self.flight.landing = False
        self.failsafes.pending = None
        if not self.mode.kept_on_disarm:
            self.switch(t_us, self._hold.key, quiet=True)
        self.mode.on_disarmed(t_us)
        return None

    def emit(self, t_us: int, kind: int, value: float, text: str, severity: int) -> None:
        """An event (wire EVENT_* kind) on the autopilot's hub."""
        self.ap.events.emit(Event(t_us, kind, value, text, severity))

    def report_crash(self, t_us: int, reason: str, numerical: bool = False) -> None:
        """The host saw the vehicle crash (the plant's contact model, or a ``numerical``
        failure of its state): reported even after a flip, motors off, latched."""
        self.crashed = True
        if numerical:
            self.emit(t_us, EVENT_NUMERICAL, NUMERICAL_PLANT, reason, CRITICAL)
        else:
            self.emit(t_us, EVENT_CRASH, 0.0, f"Crash: {reason}", CRITICAL)
        self.disarm(t_us, force=True, why="crash")

    # -- messages ------------------------------------------------------------------------------

    def text(self, t_us: int, text: str, severity: int = INFO) -> None:
        self.ap.events.emit(Event(t_us, EVENT_TEXT, float(severity), text, severity))


    # =========================================================================================
    # mode switching

    def switch(self, t_us: int, key: ModeKey, quiet: bool = False, quiet_enter: bool = False,
               force_enter: bool = False) -> None:
        """Make ``key`` the mode: the old one exits, the new one enters (unless
        ``quiet_enter``: the caller plans the move); ``quiet``: no operator message."""
        old, new = self.mode, self.modes[key]
        if new is old and not force_enter:
            return
        if new is not old:
            old.exit(t_us)
        self.mode = new
        self.ap.mode = key
        if not new.keeps_landing:
            self.flight.landing = False
        if new is not old:
            self.emit(t_us, EVENT_MODE, float(self.custom_mode), f"Mode: {new.name}",
                       INFO if not quiet else DEBUG)
        if not quiet_enter and self.sensors is not None:
            new.enter(t_us)

    # =========================================================================================
    # the decision step

    def _decide(self, t_us: int, s: np.ndarray) -> None:
        if self.sensors is None:
            ekf = self.ap.ekf
            if ekf is not None and not ekf.initialised:
                # its output is zeros until its first solution: the ground and home taken
                # from them would be off by that solution's error (GNSS height: metres)
                return
            self.sensors = self.nav.state = s
            self.flight.ground_z = float(s[2])
            self._set_home(t_us, np.array(s[POS], dtype=float), float(s[8]), announce=False)
            self.nav.hold_here(t_us)
        if self.land_detector.update(t_us, s, self.armed, float(self.ap.last.ref[2])) and \
                self.armed:
            self.emit(t_us, EVENT_LANDED, 1.0, "Landing detected", INFO)
            self.nav.ground_idle(t_us)
        self._fold_failed(t_us)
        if not self.armed:
            # the reference follows the vehicle while it is disarmed (refreshed once a second,
            # it may be carried or pushed), so that arming starts from where it stands
            if not self.nav.idle or t_us % 1_000_000 < DECIDE_US:
                self.nav.hold_here(t_us)
                self.nav.idle = True
            return
        if abs(s[6]) > FLIP_ANGLE or abs(s[7]) > FLIP_ANGLE:
            self.crashed = True
            self.emit(t_us, EVENT_CRASH, 0.0, "Flip detected: motors off", CRITICAL)
            self.disarm(t_us, force=True, why="flip")
            return
        self._auto_disarm(t_us)
        if not self.armed:
            return
        if self.flight.landed and not self.flight.taking_off:
            if not self.nav.idle:
                self.nav.ground_idle(t_us)
            self.ap.reset_controller()
        self.failsafes.check(t_us, self.mode, self.flying)
        mode = self.mode
        mode.update(t_us, s)
        if self.flight.landing:  # Land, the end of Return, a mission's land item
            self.nav.continue_landing(t_us)
        if self.flight.taking_off and not mode.ends_takeoff_itself \
                and s[2] - self.flight.ground_z > 0.5:
            self.flight.taking_off = False

    def _auto_disarm(self, t_us: int) -> None:
        if not (self.armed and self.flight.landed and not self.flight.taking_off):
            return
        since = (t_us - max(self.land_detector.landed_at_us, self._armed_at_us)) * 1e-6
        if self.flight.has_flown:
            limit = self.p["COM_DISARM_LAND"]
            why = "landed"
        else:
            limit = self.p["COM_DISARM_PRFLT"]
            why = "no takeoff"
        waiting = self.mode.delays_auto_disarm() and not self.flight.has_flown
        if limit > 0 and since >= limit and not waiting:
            self.disarm(t_us, why=f"auto-disarm: {why}")

    def _failsafe_event(self, t_us: int, value: float, text: str, severity: int) -> None:
        self.emit(t_us, EVENT_FAILSAFE, value, text, severity)

    # -- arm transitions ---------------------------------------------------------------------

    def _on_event(self, ev: Event) -> None:
        if ev.kind == EVENT_FOLD_FAILED:
            self._fold_failure = self.ap.morphing.reason  # acted on at the next decision

    def _fold_failed(self, t_us: int) -> None:
        reason, self._fold_failure = self._fold_failure, None
        if reason is not None and self.flying and reason != "cancelled" and \
                not self.mode.handles_fold_failure:
            self.failsafes.trigger(t_us, "fold", "land", self.mode.key, "arm transition failed")

    # -- home ----------------------------------------------------------------------------------

    def _set_home(self, t_us: int, pos: np.ndarray, yaw: float, announce: bool = True) -> None:
        self.home = np.array(pos, dtype=float)
        self.home_yaw = float(yaw)
        self.home_version += 1
        if announce:
            lat, lon, alt = self.home_global()
            self.text(t_us, f"Home set: {lat:.6f}, {lon:.6f}, {alt:.1f} m", INFO)


__all__ = ["Commander", "Refusal"]
