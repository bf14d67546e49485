"""The commander: PX4's flight modes, arming, landing detection and failsafes, as the
autopilot's Guidance (what produces the reference the controller tracks).

Modes (PX4 custom-mode numbers from ``autopilot.wire``): Takeoff, Hold, Position, Offboard,
Mission, Return, Land, and Orbit (Position's sub-mode that MAV_CMD_DO_ORBIT flies). Every
mode drives the reference through smooth segments (``trajectory``), re-planned from the current
reference so that position, velocity and acceleration stay continuous.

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
from dataclasses import dataclass

import numpy as np

from autopilot import frames
from autopilot.allocation import hover_feasible
from autopilot.io import POS, SIGMA
from autopilot.mavlink.dialect import mavlink as mav
from autopilot.modes import settings
from autopilot.modes import trajectory as tj
from autopilot.modes.events import CRITICAL, DEBUG, INFO, NOTICE, WARNING, Event, EventHub
from autopilot.modes.mission import (
    GLOBAL_FRAMES,
    LOCAL_FRAMES,
    RELATIVE_FRAMES,
    STATE_ACTIVE,
    TERRAIN_FRAMES,
    MissionItem,
    MissionRunner,
)
from autopilot.modes.offboard import Setpoint, plan_setpoint
from autopilot.params import ParamTable
from autopilot.wire import (
    CONFIG_BY_ID,
    EVENT_ARMING,
    EVENT_CRASH,
    EVENT_FAILSAFE,
    EVENT_FOLD_DONE,
    EVENT_FOLD_FAILED,
    EVENT_FOLD_START,
    EVENT_LANDED,
    EVENT_MISSION_ITEM,
    EVENT_MODE,
    EVENT_TEXT,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_RTL,
    PX4_AUTO_TAKEOFF,
    PX4_MAIN_AUTO,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_POSCTL_ORBIT,
    px4_custom_mode,
)

DECIDE_US = 20_000  #: period of the mode logic [us of simulation time]

# MAV_LANDED_STATE
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = range(5)

#: The vehicle rests on the ground below these (landing detector) ...
LAND_HEIGHT, LAND_SPEED = 0.12, 0.25
#: ... for this long [s].
LAND_TIME_S = 0.5
#: While idling on the ground the reference sits this far below the vehicle, so that the
#: controller asks for little thrust [m].
GROUND_PUSH = 0.3
#: Arming needs the vehicle this level [rad]; beyond FLIP_ANGLE in flight it is a crash.
ARM_TILT, FLIP_ANGLE = math.radians(20.0), math.radians(75.0)
#: A takeoff is complete within this height of its target [m].
CLIMB_TOLERANCE = 0.25
#: A stick input older than this (x speed factor) counts as centred [s].
STICK_TIMEOUT_S = 0.5
#: Stick deflections below this are centred.
STICK_DEADBAND = 0.05

MODE_NAMES = {
    (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF): "Takeoff",
    (PX4_MAIN_AUTO, PX4_AUTO_LOITER): "Hold",
    (PX4_MAIN_AUTO, PX4_AUTO_MISSION): "Mission",
    (PX4_MAIN_AUTO, PX4_AUTO_RTL): "Return",
    (PX4_MAIN_AUTO, PX4_AUTO_LAND): "Land",
    (PX4_MAIN_POSCTL, 0): "Position",
    (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT): "Orbit",
    (PX4_MAIN_OFFBOARD, 0): "Offboard",
}


@dataclass(frozen=True)
class Refusal:
    """Why a request was not carried out; ``temporary`` when retrying later may work."""

    reason: str
    temporary: bool = False


@dataclass
class _Failsafe:
    kind: str  #: "link" | "offboard" | "fold"
    action: str  #: "hold" | "return" | "land"
    act_at_us: int  #: when the hold ends and the action starts
    resume: tuple[int, int]  #: the mode to return to if the cause clears during the hold


class Commander:
    """PX4-style flight modes producing the reference of an ``Autopilot``."""

    def __init__(
        self,
        autopilot,  # autopilot.vehicle.Autopilot (not imported: it would import us back)
        params: ParamTable | None = None,
        origin: frames.TangentPlane | None = None,
    ) -> None:
        self.ap = autopilot
        self.p = params if params is not None else settings.nav_params()
        self.origin = origin or frames.TangentPlane(47.397742, 8.545594, 488.0)
        self.events = EventHub()
        self.link_time_scale = 1.0
        self.mission = MissionRunner(self)
        self.mass = float(autopilot.airframe.mass)
        self.g = float(autopilot.airframe.g)
        # state
        self.main, self.sub = PX4_MAIN_AUTO, PX4_AUTO_LOITER
        self.home = np.zeros(3)  #: home position, world ENU [m]
        self.home_yaw = 0.0
        self.home_version = 0  #: incremented when home moves (telemetry re-sends it)
        self.ground_z = 0.0
        self.landed = True
        self.taking_off = False
        self.landing = False
        self.has_flown = False
        self.crashed = False
        self.failsafe: _Failsafe | None = None
        self.critical = False  #: a failsafe acted; cleared by the next mode change
        self.cruise: float | None = None  #: DO_CHANGE_SPEED outside missions [m/s]
        self.sensors: np.ndarray | None = None
        self.seg = tj.hold_segment(0.0, np.zeros(3), 0.0)
        self.move_end_us = 0
        self._next_decide_us = 0
        self._initialised = False
        self._land_since_us: int | None = None
        self._landed_at_us = 0
        self._armed_at_us = 0
        self._idle = False
        self._climb_target = 0.0
        self._landing_xy = np.zeros(2)
        self._landing_yaw: float | None = None
        self._landing_phase = ""
        self._takeoff_alt: float | None = None  # Takeoff mode target, absolute z
        self._takeoff_xy: np.ndarray | None = None
        self._takeoff_yaw: float | None = None
        self._rtl_phase = ""
        self._rtl_t_us = 0
        self._orbit: dict | None = None
        self._orbit_seg: np.ndarray | None = None
        self._gcs_seen_us: int | None = None
        self._sp: Setpoint | None = None
        self._sp_prev: Setpoint | None = None
        self._sp_prev2: Setpoint | None = None
        self._sticks = (0.0, 0.0, 0.0, 0.0)
        self._sticks_us: int | None = None
        self._stick_active = False
        self._fold_watch = ""  # morphing status last seen while a fold runs
        self._fold_t0_us = 0
        self._landing_request: tuple[np.ndarray | None, float | None] = (None, None)
        self._orbit_plan: tuple = ()
        autopilot.guidance = self
        autopilot.mode = (self.main, self.sub)
        self.events.subscribe(self._to_autopilot_events)

    # =========================================================================================
    # the Guidance interface (every tick)

    def reference(self, t_us: int, sensors: np.ndarray, ref: np.ndarray) -> None:
        self.sensors = sensors
        if t_us >= self._next_decide_us:
            self._next_decide_us = t_us + DECIDE_US
            self._decide(t_us, sensors)
        tj.evaluate(self.seg, t_us * 1e-6, ref)

    # =========================================================================================
    # state the ground sees

    @property
    def armed(self) -> bool:
        return bool(self.ap.armed)

    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self.main, self.sub)

    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get((self.main, self.sub), f"{self.main}/{self.sub}")

    @property
    def flying(self) -> bool:
        return self.armed and not self.landed

    @property
    def landed_state(self) -> int:
        if self.taking_off and self.armed:
            return LANDED_TAKEOFF
        if self.landed or not self.armed:
            return LANDED_ON_GROUND
        if self.landing:
            return LANDED_LANDING
        return LANDED_IN_AIR

    @property
    def in_failsafe(self) -> bool:
        return self.failsafe is not None or self.critical

    def prearm_problem(self) -> str | None:
        """Why arming would be refused now, regardless of the mode; None if it would not."""
        if self.crashed:
            return "vehicle crashed"
        s = self.sensors
        if s is None:
            return "no sensor data yet"
        if not self.landed:
            return "not landed"
        if abs(s[6]) > ARM_TILT or abs(s[7]) > ARM_TILT:
            return "vehicle not level"
        morph = self.ap.morphing
        if morph.status == "moving":
            return "arms are moving"
        ok, why = hover_feasible(np.asarray(s[SIGMA]), self.ap.airframe,
                                 self.ap.params["MORPH_HOV_MRG"])
        if not ok:
            return f"cannot hover with the arms where they are ({why})"
        return None

    def home_global(self) -> tuple[float, float, float]:
        """Home as (lat deg, lon deg, alt m AMSL)."""
        return self.origin.to_global(*self.home)

    # =========================================================================================
    # requests from the ground

    def set_mode(self, t_us: int, main: int, sub: int) -> Refusal | None:
        key = (main, sub)
        if key == (PX4_MAIN_AUTO, 0):
            key = (PX4_MAIN_AUTO, PX4_AUTO_LOITER)
        if key not in MODE_NAMES or key == (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT):
            what = "Orbit: use MAV_CMD_DO_ORBIT" if key == (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT) \
                else f"mode {main}/{sub} is not available on this vehicle"
            return Refusal(what)
        if key == (self.main, self.sub):
            return None
        if key == (PX4_MAIN_OFFBOARD, 0) and not self._setpoint_recent(t_us):
            return Refusal("Offboard: no recent setpoint (stream setpoints first)", True)
        if key == (PX4_MAIN_AUTO, PX4_AUTO_MISSION) and not self.mission.items:
            return Refusal("Mission: no mission uploaded")
        if key in ((PX4_MAIN_AUTO, PX4_AUTO_RTL), (PX4_MAIN_AUTO, PX4_AUTO_LAND)) \
                and not self.armed:
            return Refusal(f"{MODE_NAMES[key]}: not armed")
        self._user_mode_change(t_us)
        self._switch(t_us, key)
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
            if (self.main, self.sub) in ((PX4_MAIN_AUTO, PX4_AUTO_RTL),
                                         (PX4_MAIN_AUTO, PX4_AUTO_LAND)):
                return Refusal(f"Arming denied: not in {self.mode_name} mode")
            if self.main == PX4_MAIN_OFFBOARD and not self._setpoint_recent(t_us):
                return Refusal("Arming denied: Offboard without setpoints")
        s = self.sensors
        self.ap.arm()
        self._armed_at_us = t_us
        self.has_flown = False
        self.critical = False
        if s is not None and self.landed:
            self.ground_z = float(s[2])
            self._set_home(t_us, np.array(s[POS], dtype=float), float(s[8]), announce=False)
        self._emit(t_us, EVENT_ARMING, 1.0, "Armed" + (" (forced)" if force else ""), INFO)
        self._idle = False
        if s is not None:
            self._on_armed(t_us, s)
        return None

    def disarm(self, t_us: int, force: bool = False, why: str = "") -> Refusal | None:
        if not self.armed:
            return None
        if not force and not self.landed:
            return Refusal("Disarming denied: not landed")
        self.ap.disarm()
        self.taking_off = self.landing = False
        self.failsafe = None
        self._emit(t_us, EVENT_ARMING, 0.0, "Disarmed" + (f" ({why})" if why else ""), INFO)
        if (self.main, self.sub) not in ((PX4_MAIN_AUTO, PX4_AUTO_MISSION), (PX4_MAIN_POSCTL, 0)):
            self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER), quiet=True)
        if self.mission.state == STATE_ACTIVE:
            self.mission.pause()
        return None

    def takeoff(
        self, t_us: int, alt_z: float | None, xy: np.ndarray | None = None,
        yaw: float | None = None,
    ) -> Refusal | None:
        """Take off to absolute height ``alt_z`` (world z; None: MIS_TAKEOFF_ALT above home);
        accepted while disarmed (the climb starts on arming, as QGC expects)."""
        if self.crashed:
            return Refusal("Takeoff denied: vehicle crashed")
        z = self.home[2] + self.p["MIS_TAKEOFF_ALT"] if alt_z is None else float(alt_z)
        if z < self.ground_z + 0.5:
            return Refusal(f"Takeoff denied: altitude {z - self.home[2]:.1f} m above home is "
                           "below 0.5 m")
        if z > self.home[2] + 500.0:
            return Refusal("Takeoff denied: altitude more than 500 m above home")
        self._takeoff_alt, self._takeoff_xy, self._takeoff_yaw = z, xy, yaw
        self._user_mode_change(t_us)
        if (self.main, self.sub) == (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF):
            self._takeoff_enter(t_us)
        else:
            self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF))
        return None

    def land(self, t_us: int, xy: np.ndarray | None = None, yaw: float | None = None
             ) -> Refusal | None:
        if not self.armed:
            return Refusal("Land: not armed")
        self._landing_request = (xy, yaw)
        self._user_mode_change(t_us)
        self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LAND), force_enter=True)
        return None

    def return_to_launch(self, t_us: int) -> Refusal | None:
        if not self.armed:
            return Refusal("Return: not armed")
        self._user_mode_change(t_us)
        self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_RTL), force_enter=True)
        return None

    def reposition(
        self, t_us: int, target: np.ndarray, yaw: float | None, speed: float | None
    ) -> Refusal | None:
        """Fly to ``target`` (world ENU, NaN components: keep the current one) and hold there;
        all NaN is a pause (Hold where the vehicle is)."""
        if not self.flying:
            return Refusal("Reposition: not flying")
        self._user_mode_change(t_us)
        self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER), quiet_enter=True)
        if np.all(np.isnan(target)) and yaw is None:
            self.stop(t_us)
        else:
            self.move_to(t_us, self.fill_position(t_us, target), yaw, speed)
        return None

    def orbit(
        self, t_us: int, radius: float, speed: float, yaw_mode: int, turns: float,
        centre: np.ndarray,
    ) -> Refusal | None:
        """Circle ``centre`` (ENU; NaN: current position / altitude). ``radius`` > 0 clockwise
        seen from above (MAVLink convention); ``turns`` 0 = forever."""
        if not self.flying:
            return Refusal("Orbit: not flying")
        if not 0.5 <= abs(radius) <= 1000.0:
            return Refusal(f"Orbit: radius {radius:g} m outside [0.5, 1000]")
        v_max = self.p["MPC_XY_VEL_MAX"]
        if not 0.0 < speed <= v_max:
            return Refusal(f"Orbit: speed {speed:g} m/s outside (0, {v_max:g}]")
        self._user_mode_change(t_us)
        c = self.fill_position(t_us, centre)
        direction = -1.0 if radius > 0 else 1.0
        self._orbit = {"turns": turns}
        self._switch(t_us, (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT), quiet_enter=True)
        self.plan_orbit(t_us, c, abs(radius), direction * speed, yaw_mode)
        self._orbit_seg = None
        return None

    def change_speed(self, t_us: int, speed: float | None) -> Refusal | None:
        """Cruise speed of the following moves (None: back to MPC_XY_CRUISE)."""
        if speed is not None and not 0.0 < speed <= self.p["MPC_XY_VEL_MAX"]:
            return Refusal(f"Change speed: {speed:g} m/s outside (0, "
                           f"{self.p['MPC_XY_VEL_MAX']:g}]")
        self.cruise = speed
        if self.main == PX4_MAIN_AUTO and self.sub == PX4_AUTO_MISSION:
            self.mission.cruise = speed
        return None

    def set_home(self, t_us: int, pos: np.ndarray | None, yaw: float | None = None
                 ) -> Refusal | None:
        """Home at ``pos`` (world ENU) or, None, where the vehicle is."""
        s = self.sensors
        if pos is None:
            if s is None:
                return Refusal("Set home: no position yet")
            pos, yaw = np.array(s[POS], dtype=float), float(s[8])
        if not np.all(np.isfinite(pos)):
            return Refusal("Set home: position not finite")
        if np.linalg.norm(pos[0:2]) > 50_000.0:
            return Refusal("Set home: more than 50 km from the origin")
        self._set_home(t_us, pos, self.home_yaw if yaw is None else yaw)
        return None

    def fold(self, t_us: int, config_id: int, duration_s: float | None) -> Refusal | None:
        morph = self.ap.morphing
        if morph.status == "moving":
            return Refusal("a transition is already running", True)
        reason = morph.request(t_us, config_id, duration_s)
        if reason is not None:
            self.text(t_us, f"Fold refused: {reason}", WARNING)
            return Refusal(reason)
        name = CONFIG_BY_ID[config_id].name
        self._fold_watch, self._fold_t0_us = "moving", t_us
        self._emit(t_us, EVENT_FOLD_START, float(config_id), f"Arms: moving to {name}", INFO)
        return None

    def set_arm_angle(self, t_us: int, arm: int, angle: float) -> Refusal | None:
        morph = self.ap.morphing
        if morph.status == "moving":
            return Refusal("a transition is already running", True)
        reason = morph.request_arm(t_us, arm, angle)
        if reason is not None:
            return Refusal(reason)
        self._fold_watch, self._fold_t0_us = "moving", t_us
        self._emit(t_us, EVENT_FOLD_START, 0.0,
                   f"Arm {arm + 1}: moving to {math.degrees(angle):.0f} deg", INFO)
        return None

    def cancel_fold(self, t_us: int) -> bool:
        return bool(self.ap.morphing.cancel(t_us))

    def offboard_setpoint(self, t_us: int, sp: Setpoint) -> None:
        """A new offboard setpoint (world ENU, already converted from the wire)."""
        self._sp_prev2, self._sp_prev, self._sp = self._sp_prev, self._sp, sp
        if self.failsafe is not None and self.failsafe.kind == "offboard":
            self._clear_failsafe(t_us, "offboard setpoints back")  # back to Offboard
        elif self.main == PX4_MAIN_OFFBOARD:
            self._apply_setpoint(t_us)

    def manual_control(self, t_us: int, x: float, y: float, z: float, r: float) -> None:
        """Sticks (MANUAL_CONTROL, normalised: x forward, y right, z throttle 0..1, r yaw)."""
        self._sticks = (x, y, z, r)
        self._sticks_us = t_us

    def gcs_heartbeat(self, t_us: int) -> None:
        self._gcs_seen_us = t_us
        if self.failsafe is not None and self.failsafe.kind == "link":
            self._clear_failsafe(t_us, "Ground station link regained")

    # -- missions -----------------------------------------------------------------------------

    def set_mission(self, t_us: int, items: list[MissionItem]) -> None:
        running = (self.main, self.sub) == (PX4_MAIN_AUTO, PX4_AUTO_MISSION)
        self.mission.load(items)
        if running:
            if items and self.armed:
                self.mission.start(t_us)
            else:
                self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER))

    def mission_start(self, t_us: int, first: int | None = None) -> Refusal | None:
        if not self.mission.items:
            return Refusal("Mission: no mission uploaded")
        if first is not None:
            if not 0 <= first < len(self.mission.items):
                return Refusal(f"Mission: item {first} does not exist")
            self.mission.set_current(first)
        return self.set_mode(t_us, PX4_MAIN_AUTO, PX4_AUTO_MISSION) if \
            (self.main, self.sub) != (PX4_MAIN_AUTO, PX4_AUTO_MISSION) else None

    def mission_set_current(self, t_us: int, seq: int) -> Refusal | None:
        if not 0 <= seq < len(self.mission.items):
            return Refusal(f"Mission: item {seq} does not exist")
        self.mission.set_current(seq)
        if (self.main, self.sub) == (PX4_MAIN_AUTO, PX4_AUTO_MISSION) and self.armed:
            self.mission.start(t_us)
        return None

    # =========================================================================================
    # moves (used by the modes and the mission runner)

    def cur(self, t_us: int) -> np.ndarray:
        """(4, 3) reference state now."""
        return tj.state_of(self.seg, t_us * 1e-6)

    def limits(self, speed: float | None = None, climb: float | None = None) -> tj.Limits:
        p = self.p
        v_xy = speed or self.cruise or p["MPC_XY_CRUISE"]
        return tj.Limits(
            v_xy=min(v_xy, p["MPC_XY_VEL_MAX"]), v_up=climb or p["MPC_Z_VEL_MAX_UP"],
            v_down=p["MPC_Z_VEL_MAX_DN"], a_xy=p["MPC_ACC_HOR"], a_z=p["MPC_ACC_VERT"],
            yaw_rate=math.radians(p["MPC_YAWRAUTO_MAX"]),
            yaw_acc=2.0 * math.radians(p["MPC_YAWRAUTO_MAX"]),
        )

    def _set_seg(self, t_us: int, seg: np.ndarray) -> None:
        self.seg = seg
        self.move_end_us = int(t_us + seg[tj.S_T] * 1e6) if seg[tj.S_KIND] == tj.KIND_QUINTIC \
            else t_us
        self._idle = False

    def move_to(self, t_us: int, pos: np.ndarray, yaw: float | None = None,
                speed: float | None = None) -> None:
        start = self.cur(t_us)
        y = start[3, 0] if yaw is None else yaw
        self._set_seg(t_us, tj.plan_to_rest(t_us * 1e-6, start, pos, y, self.limits(speed)))

    def move_done(self, t_us: int) -> bool:
        return t_us >= self.move_end_us

    def stop(self, t_us: int) -> None:
        self._set_seg(t_us, tj.plan_stop(t_us * 1e-6, self.cur(t_us), self.limits()))

    def fill_position(self, t_us: int, pos: np.ndarray) -> np.ndarray:
        """``pos`` with its NaN components replaced by the current reference position."""
        cur = self.cur(t_us)[0:3, 0]
        return np.where(np.isnan(pos), cur, pos)

    def climb_from_ground(self, t_us: int, z: float, yaw: float | None = None) -> None:
        """Start a vertical takeoff from where the vehicle stands to height ``z``."""
        s = self.sensors
        start = np.zeros((4, 3))
        start[0:3, 0] = s[POS]
        start[3, 0] = s[8]
        goal = np.array([s[0], s[1], z])
        lim = self.limits(climb=self.p["MPC_TKO_SPEED"])
        self.ap.reset_controller()
        self._set_seg(t_us, tj.plan_to_rest(t_us * 1e-6, start, goal,
                                            float(s[8]) if yaw is None else yaw, lim))
        self._climb_target = z
        self.taking_off = True
        self.landed = False
        self._land_since_us = None
        self.has_flown = True

    def climb_done(self, t_us: int, s: np.ndarray) -> bool:
        done = self.move_done(t_us) and abs(s[2] - self._climb_target) < CLIMB_TOLERANCE
        if done:
            self.taking_off = False
        return done

    def plan_orbit(self, t_us: int, centre: np.ndarray, radius: float, v_signed: float,
                   yaw_mode: int) -> None:
        """Entry move to the circle (nearest point) at the centre's height; the orbit itself
        starts with ``start_orbit_segment`` once the entry move is done."""
        cur = self.cur(t_us)
        dx, dy = cur[0, 0] - centre[0], cur[1, 0] - centre[1]
        phi0 = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-3 else 0.0
        yaw_mode = yaw_mode if yaw_mode in (tj.YAW_FACE_CENTER, tj.YAW_HOLD, tj.YAW_TANGENT) \
            else tj.YAW_FACE_CENTER
        # within the centripetal acceleration, and (heading turning with the orbit) the yaw rate
        v = min(abs(v_signed), math.sqrt(0.8 * self.p["MPC_ACC_HOR"] * radius))
        if yaw_mode != tj.YAW_HOLD:
            v = min(v, math.radians(self.p["MPC_YAWRAUTO_MAX"]) * radius)
        omega = math.copysign(v / radius, v_signed)
        yaw0 = tj.orbit_yaw_at_start(phi0, omega, yaw_mode, cur[3, 0])
        entry = np.array([centre[0] + radius * math.cos(phi0),
                          centre[1] + radius * math.sin(phi0), centre[2]])
        self.move_to(t_us, entry, yaw0)
        self._orbit_plan = (centre, radius, phi0, omega, yaw_mode)

    def start_orbit_segment(self, t_us: int) -> np.ndarray:
        centre, radius, phi0, omega, yaw_mode = self._orbit_plan
        yaw_now = self.cur(t_us)[3, 0]
        ramp = max(1.0, 2.0 * abs(omega) * radius / self.p["MPC_ACC_HOR"])
        seg = tj.orbit_segment(t_us * 1e-6, (centre[0], centre[1]), centre[2], radius, phi0,
                               omega, ramp, yaw_mode, yaw_now)
        self._set_seg(t_us, seg)
        return seg

    def begin_landing(self, t_us: int, xy: np.ndarray | None, yaw: float | None) -> None:
        """Fly to ``xy`` (None: here) at the current height, then descend and land."""
        cur = self.cur(t_us)
        self._landing_xy = cur[0:2, 0].copy() if xy is None else np.asarray(xy, float)[0:2]
        self._landing_yaw = yaw
        self.landing = True
        if self.landed:
            self._landing_phase = "down"
            return
        far = math.hypot(*(self._landing_xy - cur[0:2, 0])) > self.p["NAV_ACC_RAD"]
        if far:
            self.move_to(t_us, np.array([*self._landing_xy, cur[2, 0]]), yaw)
            self._landing_phase = "approach"
        else:
            self._landing_phase = ""
            self._descend(t_us)

    def _descend(self, t_us: int) -> None:
        s = self.sensors
        height = float(s[2]) - self.ground_z
        fast = height > self.p["MPC_LAND_ALT2"]
        phase = "fast" if fast else "slow"
        if phase == self._landing_phase:
            return
        speed = self.p["MPC_Z_VEL_MAX_DN"] if fast else self.p["MPC_LAND_SPEED"]
        start = self.cur(t_us)
        self._set_seg(t_us, tj.plan_velocity(t_us * 1e-6, start, np.array([0.0, 0.0, -speed]),
                                             None, self.limits(), yaw=self._landing_yaw))
        self._landing_phase = phase

    def _update_landing(self, t_us: int, s: np.ndarray) -> None:
        if self.landed or not self.landing:
            return
        if self._landing_phase == "approach":
            if self.move_done(t_us):
                self._landing_phase = ""
                self._descend(t_us)
        else:
            self._descend(t_us)

    def ground_idle(self, t_us: int) -> None:
        s = self.sensors
        self.seg = tj.hold_segment(t_us * 1e-6, np.array([s[0], s[1], s[2] - GROUND_PUSH]),
                                   float(s[8]))
        self.move_end_us = t_us
        self._idle = True

    def item_position(self, item: MissionItem) -> np.ndarray:
        """World ENU position of a mission item; NaN where it gives none (lat/lon 0/0: the
        current position; altitude NaN: the current height)."""
        out = np.full(3, np.nan)
        f = item.frame
        if f in GLOBAL_FRAMES | RELATIVE_FRAMES | TERRAIN_FRAMES:
            if item.x != 0 or item.y != 0:
                e, n, _ = self.origin.to_local(item.x * 1e-7, item.y * 1e-7, self.origin.alt0)
                out[0], out[1] = e, n
            if math.isfinite(item.z):
                if f in GLOBAL_FRAMES:
                    out[2] = item.z - self.origin.alt0
                elif f in RELATIVE_FRAMES:
                    out[2] = self.home[2] + item.z
                else:
                    out[2] = self.ground_z + item.z
        elif f in LOCAL_FRAMES:
            a, b = item.x * 1e-4, item.y * 1e-4
            if f == mav.MAV_FRAME_LOCAL_NED:
                out[:] = frames.ned_to_enu([a, b, item.z])
            else:
                out[:] = (a, b, item.z)
        return out

    @staticmethod
    def item_yaw(item: MissionItem) -> float | None:
        """Heading (ENU yaw) an item asks for, None to keep the current one."""
        if item.command in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM,
                            mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND) \
                and math.isfinite(item.param4):
            return frames.yaw_ned_to_enu(math.radians(item.param4))
        return None

    # -- mission runner callbacks --------------------------------------------------------------

    def mission_reached(self, t_us: int, seq: int) -> None:
        self._emit(t_us, EVENT_MISSION_ITEM, float(seq), f"Mission: item {seq} reached", INFO)

    def mission_complete(self, t_us: int) -> None:
        self.text(t_us, "Mission finished, holding", INFO)
        if not self.landed:
            self.stop(t_us)

    def mission_return(self, t_us: int) -> None:
        self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_RTL))

    def pause_mission_to_hold(self, t_us: int) -> None:
        self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER))

    def report_crash(self, t_us: int, reason: str) -> None:
        """The host saw the vehicle crash (the plant's contact model): motors off, latched."""
        if self.crashed and not self.armed:
            return
        self.crashed = True
        self._emit(t_us, EVENT_CRASH, 0.0, f"Crash: {reason}", CRITICAL)
        self.disarm(t_us, force=True, why="crash")

    # -- messages ------------------------------------------------------------------------------

    #: Event kinds the autopilot records itself (arming, folds); the others are forwarded to
    #: its queue so that the state bus publishes them.
    _AUTOPILOT_OWN = (EVENT_ARMING, EVENT_FOLD_START, EVENT_FOLD_DONE, EVENT_FOLD_FAILED)

    def _to_autopilot_events(self, ev: Event) -> None:
        emit = getattr(self.ap, "emit", None)
        if emit is not None and ev.kind not in self._AUTOPILOT_OWN:
            emit(ev.kind, ev.value, ev.text)

    def text(self, t_us: int, text: str, severity: int = INFO) -> None:
        self.events.emit(Event(t_us, EVENT_TEXT, float(severity), text, severity))

    def _emit(self, t_us: int, kind: int, value: float, text: str, severity: int) -> None:
        self.events.emit(Event(t_us, kind, value, text, severity))

    # =========================================================================================
    # mode switching

    def _user_mode_change(self, t_us: int) -> None:
        """The operator took a decision: a pending failsafe and the critical flag end."""
        self.failsafe = None
        self.critical = False

    def _switch(self, t_us: int, key: tuple[int, int], quiet: bool = False,
                quiet_enter: bool = False, force_enter: bool = False) -> None:
        old = (self.main, self.sub)
        if old == key and not force_enter:
            return
        if old == (PX4_MAIN_AUTO, PX4_AUTO_MISSION) and key != old:
            self.mission.pause()
        if old == (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT) and key != old:
            self._orbit = None
        self.main, self.sub = key
        self.ap.mode = key
        if key != (PX4_MAIN_AUTO, PX4_AUTO_LAND) and key != (PX4_MAIN_AUTO, PX4_AUTO_RTL):
            self.landing = False
        if old != key:
            self._emit(t_us, EVENT_MODE, float(self.custom_mode),
                       f"Mode: {MODE_NAMES.get(key, key)}", INFO if not quiet else DEBUG)
        if not quiet_enter:
            self._enter(t_us)

    def _enter(self, t_us: int) -> None:
        """Start the behaviour of the current mode."""
        key = (self.main, self.sub)
        s = self.sensors
        if s is None:
            return
        if key == (PX4_MAIN_AUTO, PX4_AUTO_LOITER) or key == (PX4_MAIN_POSCTL, 0):
            if self.flying:
                self.stop(t_us)
            self._stick_active = False
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF):
            self._takeoff_enter(t_us)
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_LAND):
            xy, yaw = self._landing_request
            self._landing_request = (None, None)
            if self.armed:
                self.begin_landing(t_us, xy, yaw)
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_RTL):
            self._rtl_enter(t_us)
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_MISSION):
            if self.armed:
                self.mission.start(t_us)
        elif key == (PX4_MAIN_OFFBOARD, 0):
            self._apply_setpoint(t_us, entering=True)

    def _on_armed(self, t_us: int, s: np.ndarray) -> None:
        key = (self.main, self.sub)
        if key == (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF):
            self._takeoff_enter(t_us)
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_MISSION):
            self.mission.start(t_us)
        elif key == (PX4_MAIN_OFFBOARD, 0):
            self._apply_setpoint(t_us, entering=True)

    # -- Takeoff -------------------------------------------------------------------------------

    def _takeoff_enter(self, t_us: int) -> None:
        z = self._takeoff_alt if self._takeoff_alt is not None \
            else self.home[2] + self.p["MIS_TAKEOFF_ALT"]
        self._climb_target = z
        if not self.armed:
            return  # waits for arming
        if self.landed:
            self.climb_from_ground(t_us, z, self._takeoff_yaw)
        else:
            cur = self.cur(t_us)
            self.move_to(t_us, np.array([cur[0, 0], cur[1, 0], z]), self._takeoff_yaw)
            self.taking_off = True

    def _takeoff_update(self, t_us: int, s: np.ndarray) -> None:
        if self.armed and self.taking_off and self.climb_done(t_us, s):
            self._takeoff_alt = None
            self.text(t_us, "Takeoff complete", INFO)
            xy = self._takeoff_xy
            self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER), quiet_enter=True)
            if xy is not None:
                self.move_to(t_us, np.array([xy[0], xy[1], s[2]]), self._takeoff_yaw)
            self._takeoff_xy = None

    # -- Return --------------------------------------------------------------------------------

    def _rtl_enter(self, t_us: int) -> None:
        if not self.armed:
            return
        if self.landed:
            self.begin_landing(t_us, None, None)
            self._rtl_phase = "land"
            return
        cur = self.cur(t_us)
        dist = math.hypot(cur[0, 0] - self.home[0], cur[1, 0] - self.home[1])
        z_return = self.home[2] + self.p["RTL_RETURN_ALT"]
        if dist > 2.0 * self.p["NAV_ACC_RAD"] and cur[2, 0] < z_return:
            self.move_to(t_us, np.array([cur[0, 0], cur[1, 0], z_return]))
            self._rtl_phase = "climb"
        else:
            self._rtl_transit(t_us)

    def _rtl_transit(self, t_us: int) -> None:
        cur = self.cur(t_us)
        self.move_to(t_us, np.array([self.home[0], self.home[1], cur[2, 0]]))
        self._rtl_phase = "transit"

    def _rtl_update(self, t_us: int, s: np.ndarray) -> None:
        if not self.armed or self.landed:
            return
        if self._rtl_phase == "climb" and self.move_done(t_us):
            self._rtl_transit(t_us)
        elif self._rtl_phase == "transit" and self.move_done(t_us):
            self._rtl_phase, self._rtl_t_us = "delay", t_us
        elif self._rtl_phase == "delay" and (t_us - self._rtl_t_us) * 1e-6 >= \
                self.p["RTL_LAND_DELAY"]:
            self.begin_landing(t_us, self.home[0:2], None)
            self._rtl_phase = "land"

    # -- Offboard ------------------------------------------------------------------------------

    def _setpoint_recent(self, t_us: int) -> bool:
        sp = self._sp
        timeout = self.p["COM_OF_LOSS_T"] * self.link_time_scale * 1e6
        return sp is not None and t_us - sp.t_us <= timeout

    def _apply_setpoint(self, t_us: int, entering: bool = False) -> None:
        sp, s = self._sp, self.sensors
        if sp is None or s is None or not self.armed:
            return
        if self.landed:
            goes_up = (math.isfinite(sp.pos[2]) and sp.pos[2] > self.ground_z + 0.3) or (
                math.isfinite(sp.vel[2]) and sp.vel[2] > 0.1)
            if not goes_up:
                return
            self.landed = False
            self.taking_off = False
            self.has_flown = True
            self._land_since_us = None
            self.ap.reset_controller()
            start = np.zeros((4, 3))
            start[0:3, 0], start[3, 0] = s[POS], s[8]
        else:
            start = self.cur(t_us)
        prev = self._sp_prev if self._sp_prev is not None and self._sp_prev.t_us < sp.t_us \
            else None
        seg = plan_setpoint(t_us * 1e-6, start, sp, prev, self._sp_prev2, self.limits(
            speed=self.p["MPC_XY_VEL_MAX"]), self.p["COM_OF_LOSS_T"] * self.link_time_scale,
            same_as_previous=not entering and prev is not None and prev.same_target(sp)
            and not self._idle)
        if seg is not None:
            self._set_seg(t_us, seg)

    # -- Position (sticks) ---------------------------------------------------------------------

    def _position_update(self, t_us: int, s: np.ndarray) -> None:
        sticks = self._sticks
        stale = self._sticks_us is None or (t_us - self._sticks_us) * 1e-6 > \
            STICK_TIMEOUT_S * self.link_time_scale
        x, y, z, r = (0.0, 0.0, 0.5, 0.0) if stale else sticks
        x, y, r = (v if abs(v) > STICK_DEADBAND else 0.0 for v in (x, y, r))
        climb = (z - 0.5) * 2.0
        climb = climb if abs(climb) > 2 * STICK_DEADBAND else 0.0
        active = any((x, y, r, climb))
        if not self.armed:
            return
        if self.landed:
            if climb > 0.3:
                self.climb_from_ground(t_us, s[2] + 1.0)
                self.taking_off = False
            return
        if not active:
            if self._stick_active:
                self.stop(t_us)
                self._stick_active = False
            return
        p = self.p
        v_man, yaw = p["MPC_VEL_MANUAL"], float(s[8])
        # FRD sticks: x forward, y right -> world ENU through the heading
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        right = np.array([math.sin(yaw), -math.cos(yaw)])
        v_xy = v_man * (x * fwd + y * right)
        v_z = climb * (p["MPC_Z_VEL_MAX_UP"] if climb > 0 else p["MPC_Z_VEL_MAX_DN"])
        rate = -r * math.radians(p["MPC_MAN_Y_MAX"])  # stick right = clockwise = -ENU yaw
        self._set_seg(t_us, tj.plan_velocity(t_us * 1e-6, self.cur(t_us),
                                             np.array([v_xy[0], v_xy[1], v_z]), rate,
                                             self.limits(speed=v_man)))
        self._stick_active = True

    # -- Orbit ---------------------------------------------------------------------------------

    def _orbit_update(self, t_us: int, s: np.ndarray) -> None:
        if self._orbit is None:
            return
        if self._orbit_seg is None:
            if self.move_done(t_us):
                self._orbit_seg = self.start_orbit_segment(t_us)
            return
        turns = self._orbit["turns"]
        if turns > 0 and abs(tj.orbit_angle(self._orbit_seg, t_us * 1e-6)) >= \
                2.0 * math.pi * turns:
            self.text(t_us, "Orbit complete, holding", INFO)
            self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER))

    # =========================================================================================
    # the decision step

    def _decide(self, t_us: int, s: np.ndarray) -> None:
        if not self._initialised:
            self._initialised = True
            self.ground_z = float(s[2])
            self._set_home(t_us, np.array(s[POS], dtype=float), float(s[8]), announce=False)
            self.seg = tj.hold_segment(t_us * 1e-6, np.array(s[POS], float), float(s[8]))
        self._update_landed(t_us, s)
        self._watch_fold(t_us)
        if not self.armed:
            # the reference follows the vehicle while it is disarmed (refreshed once a second,
            # it may be carried or pushed), so that arming starts from where it stands
            if not self._idle or t_us % 1_000_000 < DECIDE_US:
                self.seg = tj.hold_segment(t_us * 1e-6, np.array(s[POS], float), float(s[8]))
                self._idle = True
            return
        if abs(s[6]) > FLIP_ANGLE or abs(s[7]) > FLIP_ANGLE:
            self.crashed = True
            self._emit(t_us, EVENT_CRASH, 0.0, "Flip detected: motors off", CRITICAL)
            self.disarm(t_us, force=True, why="flip")
            return
        self._auto_disarm(t_us)
        if not self.armed:
            return
        if self.landed and not self.taking_off:
            if not self._idle:
                self.ground_idle(t_us)
            self.ap.reset_controller()
        self._failsafes(t_us)
        key = (self.main, self.sub)
        if key == (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF):
            self._takeoff_update(t_us, s)
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_RTL):
            self._rtl_update(t_us, s)
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_MISSION):
            self.mission.update(t_us, s)
        elif key == (PX4_MAIN_POSCTL, 0):
            self._position_update(t_us, s)
        elif key == (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT):
            self._orbit_update(t_us, s)
        elif key == (PX4_MAIN_AUTO, PX4_AUTO_LOITER):
            if self.taking_off:
                self.climb_done(t_us, s)
        if self.landing:  # Land, the end of Return, a mission's land item
            self._update_landing(t_us, s)
        if self.taking_off and key not in ((PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
                                           (PX4_MAIN_AUTO, PX4_AUTO_MISSION)) \
                and s[2] - self.ground_z > 0.5:
            self.taking_off = False

    def _update_landed(self, t_us: int, s: np.ndarray) -> None:
        height = float(s[2]) - self.ground_z
        speed = math.sqrt(float(s[3]) ** 2 + float(s[4]) ** 2 + float(s[5]) ** 2)
        resting = height < LAND_HEIGHT and speed < LAND_SPEED and not self.taking_off
        if self.armed and resting:
            # armed: landed only if the controller is not asking to climb
            ref_z = self.ap.last.ref[2]
            resting = ref_z <= s[2] + 0.05
        if not resting:
            self._land_since_us = None
            if self.landed and (height > 2 * LAND_HEIGHT or self.taking_off):
                self.landed = False
            return
        if self._land_since_us is None:
            self._land_since_us = t_us
        if not self.landed and (t_us - self._land_since_us) * 1e-6 >= LAND_TIME_S:
            self.landed = True
            self.landing = False
            self._landed_at_us = t_us
            self.ground_z = float(s[2])
            if self.armed:
                self._emit(t_us, EVENT_LANDED, 1.0, "Landing detected", INFO)
                self.ground_idle(t_us)

    def _auto_disarm(self, t_us: int) -> None:
        if not (self.armed and self.landed and not self.taking_off):
            return
        since = (t_us - max(self._landed_at_us, self._armed_at_us)) * 1e-6
        if self.has_flown:
            limit = self.p["COM_DISARM_LAND"]
            why = "landed"
        else:
            limit = self.p["COM_DISARM_PRFLT"]
            why = "no takeoff"
        waiting = (self.main, self.sub) == (PX4_MAIN_AUTO, PX4_AUTO_MISSION) and \
            self.mission.state == STATE_ACTIVE and not self.has_flown
        if limit > 0 and since >= limit and not waiting:
            self.disarm(t_us, why=f"auto-disarm: {why}")

    # -- failsafes -----------------------------------------------------------------------------

    def _failsafes(self, t_us: int) -> None:
        p, scale = self.p, self.link_time_scale
        fs = self.failsafe
        if fs is not None:
            if t_us >= fs.act_at_us:
                self.failsafe = None
                self.critical = True
                self._failsafe_act(t_us, fs)
            return
        if not self.flying:
            return
        if self._gcs_seen_us is not None and int(p["NAV_DLL_ACT"]) != settings.DLL_DISABLED:
            if (t_us - self._gcs_seen_us) * 1e-6 > p["COM_DL_LOSS_T"] * scale and \
                    (self.main, self.sub) not in ((PX4_MAIN_AUTO, PX4_AUTO_RTL),
                                                  (PX4_MAIN_AUTO, PX4_AUTO_LAND)):
                action = {settings.DLL_HOLD: "hold", settings.DLL_RETURN: "return",
                          settings.DLL_LAND: "land"}[int(p["NAV_DLL_ACT"])]
                self._trigger(t_us, "link", action, "ground station link lost")
                return
        if self.main == PX4_MAIN_OFFBOARD and not self._setpoint_recent(t_us):
            action = {settings.OBL_RETURN: "return", settings.OBL_LAND: "land",
                      settings.OBL_HOLD: "hold"}[int(p["COM_OBL_RC_ACT"])]
            self._trigger(t_us, "offboard", action, "offboard setpoints lost")

    def _trigger(self, t_us: int, kind: str, action: str, why: str) -> None:
        hold_s = self.p["COM_FAIL_ACT_T"] * self.link_time_scale
        self.failsafe = _Failsafe(kind, action, t_us + int(hold_s * 1e6), (self.main, self.sub))
        then = "" if action == "hold" else f", {action} in {self.p['COM_FAIL_ACT_T']:g} s"
        self._emit(t_us, EVENT_FAILSAFE, 1.0, f"Failsafe: {why}, holding{then}", CRITICAL)
        self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER), quiet=True)

    def _failsafe_act(self, t_us: int, fs: _Failsafe) -> None:
        if fs.action == "return":
            self._emit(t_us, EVENT_FAILSAFE, 2.0, "Failsafe: returning", CRITICAL)
            self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_RTL), force_enter=True)
        elif fs.action == "land":
            self._emit(t_us, EVENT_FAILSAFE, 3.0, "Failsafe: landing", CRITICAL)
            self._landing_request = (None, None)
            self._switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LAND), force_enter=True)
        else:
            self.critical = True

    def _clear_failsafe(self, t_us: int, why: str) -> None:
        fs = self.failsafe
        if fs is None:
            return
        self.failsafe = None
        self._emit(t_us, EVENT_FAILSAFE, 0.0, f"Failsafe cleared: {why}", NOTICE)
        self._switch(t_us, fs.resume)

    # -- arm transitions ---------------------------------------------------------------------

    def _watch_fold(self, t_us: int) -> None:
        if self._fold_watch != "moving":
            return
        morph = self.ap.morphing
        if morph.status == "done":
            self._fold_watch = "done"
            cfg = morph.current_config
            name = CONFIG_BY_ID[cfg].name if cfg in CONFIG_BY_ID else "custom"
            dt = (t_us - self._fold_t0_us) * 1e-6
            self._emit(t_us, EVENT_FOLD_DONE, float(cfg), f"Arms: {name} reached ({dt:.2f} s)",
                       INFO)
        elif morph.status == "failed":
            self._fold_watch = "failed"
            self._emit(t_us, EVENT_FOLD_FAILED, float(morph.target_config),
                       f"Arms: transition failed ({morph.reason})", WARNING)
            if self.flying and morph.reason != "cancelled" and \
                    (self.main, self.sub) != (PX4_MAIN_AUTO, PX4_AUTO_MISSION):
                self._trigger(t_us, "fold", "land", "arm transition failed")

    # -- home ----------------------------------------------------------------------------------

    def _set_home(self, t_us: int, pos: np.ndarray, yaw: float, announce: bool = True) -> None:
        self.home = np.array(pos, dtype=float)
        self.home_yaw = float(yaw)
        self.home_version += 1
        if announce:
            lat, lon, alt = self.home_global()
            self.text(t_us, f"Home set: {lat:.6f}, {lon:.6f}, {alt:.1f} m", INFO)


__all__ = ["Commander", "Refusal", "MODE_NAMES"]
