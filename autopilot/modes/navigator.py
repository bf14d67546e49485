"""The navigation API of the flight modes: the reference segment the controller tracks and the
moves the modes plan on it (move, hold, climb, land, orbit), within the MPC_* limits.

Every move is re-planned from the current reference state (``trajectory``), so position,
velocity and acceleration stay continuous however often the modes change their minds. The
flight phase (landed, taking off, landing) that the moves start and end lives in
``FlightState``, shared with the commander and its land detector.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autopilot.io import POS
from autopilot.modes import trajectory as tj
from autopilot.params import ParamTable

#: While idling on the ground the reference sits this far below the vehicle, so that the
#: controller asks for little thrust [m].
GROUND_PUSH = 0.3
#: A takeoff is complete within this height of its target [m].
CLIMB_TOLERANCE = 0.25


@dataclass
class FlightState:
    """Where the vehicle is in its flight: the land detector's verdict and the phases the
    moves start and end."""

    landed: bool = True
    taking_off: bool = False
    landing: bool = False
    has_flown: bool = False
    ground_z: float = 0.0  #: height of the ground it last stood on, world z [m]
    land_since_us: int | None = None  #: resting since (the land detector's timer)

    def lift_off(self) -> None:
        """A climb from the ground starts: airborne from now on, for the land detector too."""
        self.taking_off = True
        self.landed = False
        self.land_since_us = None
        self.has_flown = True


class Navigator:
    """The reference segment and the moves on it; ``state`` is the autopilot's view of the
    vehicle (autopilot.io layout), ``reset_controller`` forgets the controller's integrals
    when a climb from the ground starts."""

    def __init__(self, params: ParamTable, flight: FlightState,
                 reset_controller: Callable[[], None]) -> None:
        self.p = params
        self.flight = flight
        self.state: np.ndarray = np.zeros(24)
        self.reset_controller = reset_controller
        self.segment = tj.hold_segment(0.0, np.zeros(3), 0.0)
        self.move_end_us = 0  #: when the running move reaches its goal
        self.idle = False  #: the segment is a ground idle or a disarmed follow, not a move
        self.cruise: float | None = None  #: DO_CHANGE_SPEED outside missions [m/s]
        self.climb_target = 0.0
        self._landing_xy = np.zeros(2)
        self._landing_yaw: float | None = None
        self._landing_phase = ""
        self._orbit_plan: tuple = ()

    # -- the reference --------------------------------------------------------------------

    def evaluate(self, t_us: int, ref: np.ndarray) -> None:
        """The reference at ``t_us`` into ``ref`` (one compiled call)."""
        tj.evaluate(self.segment, t_us * 1e-6, ref)

    def reference_state(self, t_us: int) -> np.ndarray:
        """(4, 3) reference state now: (p, v, a) of x, y, z, yaw."""
        return tj.state_of(self.segment, t_us * 1e-6)

    def limits(self, speed: float | None = None, climb: float | None = None) -> tj.Limits:
        p = self.p
        v_xy = speed or self.cruise or p["MPC_XY_CRUISE"]
        return tj.Limits(
            v_xy=min(v_xy, p["MPC_XY_VEL_MAX"]), v_up=climb or p["MPC_Z_VEL_MAX_UP"],
            v_down=p["MPC_Z_VEL_MAX_DN"], a_xy=p["MPC_ACC_HOR"], a_z=p["MPC_ACC_VERT"],
            yaw_rate=math.radians(p["MPC_YAWRAUTO_MAX"]),
            yaw_acc=2.0 * math.radians(p["MPC_YAWRAUTO_MAX"]),
        )

    def set_segment(self, t_us: int, segment: np.ndarray) -> None:
        self.segment = segment
        self.move_end_us = int(t_us + segment[tj.S_T] * 1e6) \
            if segment[tj.S_KIND] == tj.KIND_QUINTIC else t_us
        self.idle = False

    def hold_here(self, t_us: int) -> None:
        """Stay where the vehicle is, as it is (no move): the start, and the disarmed follow."""
        s = self.state
        self.segment = tj.hold_segment(t_us * 1e-6, np.array(s[POS], float), float(s[8]))

    def fill_position(self, t_us: int, pos: np.ndarray) -> np.ndarray:
        """``pos`` with its NaN components replaced by the current reference position."""
        here = self.reference_state(t_us)[0:3, 0]
        return np.where(np.isnan(pos), here, pos)

    # -- moves ----------------------------------------------------------------------------

    def move_to(self, t_us: int, pos: np.ndarray, yaw: float | None = None,
                speed: float | None = None) -> None:
        start = self.reference_state(t_us)
        y = start[3, 0] if yaw is None else yaw
        self.set_segment(t_us, tj.plan_to_rest(t_us * 1e-6, start, pos, y, self.limits(speed)))

    def move_done(self, t_us: int) -> bool:
        return t_us >= self.move_end_us

    def stop(self, t_us: int) -> None:
        """Brake to rest where the braking ends (Hold)."""
        self.set_segment(t_us, tj.plan_stop(t_us * 1e-6, self.reference_state(t_us),
                                            self.limits()))

    def fly_velocity(self, t_us: int, vel: np.ndarray, yaw_rate: float, speed: float) -> None:
        """Blend into a constant velocity (sticks)."""
        self.set_segment(t_us, tj.plan_velocity(t_us * 1e-6, self.reference_state(t_us), vel,
                                                yaw_rate, self.limits(speed=speed)))

    def climb_from_ground(self, t_us: int, z: float, yaw: float | None = None) -> None:
        """Start a vertical takeoff from where the vehicle stands to height ``z``."""
        s = self.state
        start = np.zeros((4, 3))
        start[0:3, 0] = s[POS]
        start[3, 0] = s[8]
        goal = np.array([s[0], s[1], z])
        lim = self.limits(climb=self.p["MPC_TKO_SPEED"])
        self.reset_controller()
        self.set_segment(t_us, tj.plan_to_rest(t_us * 1e-6, start, goal,
                                               float(s[8]) if yaw is None else yaw, lim))
        self.climb_target = z
        self.flight.lift_off()

    def climb_towards(self, z: float) -> None:
        """The height a takeoff climbs to (``climb_done`` compares with it)."""
        self.climb_target = z

    def climb_done(self, t_us: int, s: np.ndarray) -> bool:
        done = self.move_done(t_us) and abs(s[2] - self.climb_target) < CLIMB_TOLERANCE
        if done:
            self.flight.taking_off = False
        return done

    def ground_idle(self, t_us: int) -> None:
        """On the ground, armed: the reference a little below the vehicle (little thrust)."""
        s = self.state
        self.segment = tj.hold_segment(t_us * 1e-6, np.array([s[0], s[1], s[2] - GROUND_PUSH]),
                                       float(s[8]))
        self.move_end_us = t_us
        self.idle = True

    # -- orbits ---------------------------------------------------------------------------

    def plan_orbit(self, t_us: int, centre: np.ndarray, radius: float, v_signed: float,
                   yaw_mode: int) -> None:
        """Entry move to the circle (nearest point) at the centre's height; the orbit itself
        starts with ``start_orbit`` once the entry move is done."""
        here = self.reference_state(t_us)
        dx, dy = here[0, 0] - centre[0], here[1, 0] - centre[1]
        phi0 = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-3 else 0.0
        yaw_mode = yaw_mode if yaw_mode in (tj.YAW_FACE_CENTER, tj.YAW_HOLD, tj.YAW_TANGENT) \
            else tj.YAW_FACE_CENTER
        # within the centripetal acceleration, and (heading turning with the orbit) the yaw rate
        v = min(abs(v_signed), math.sqrt(0.8 * self.p["MPC_ACC_HOR"] * radius))
        if yaw_mode != tj.YAW_HOLD:
            v = min(v, math.radians(self.p["MPC_YAWRAUTO_MAX"]) * radius)
        omega = math.copysign(v / radius, v_signed)
        yaw0 = tj.orbit_yaw_at_start(phi0, omega, yaw_mode, here[3, 0])
        entry = np.array([centre[0] + radius * math.cos(phi0),
                          centre[1] + radius * math.sin(phi0), centre[2]])
        self.move_to(t_us, entry, yaw0)
        self._orbit_plan = (centre, radius, phi0, omega, yaw_mode)

    def start_orbit(self, t_us: int) -> np.ndarray:
        """The orbit segment of the last ``plan_orbit``, from now; returned for
        ``trajectory.orbit_angle``."""
        centre, radius, phi0, omega, yaw_mode = self._orbit_plan
        yaw_now = self.reference_state(t_us)[3, 0]
        ramp = max(1.0, 2.0 * abs(omega) * radius / self.p["MPC_ACC_HOR"])
        segment = tj.orbit_segment(t_us * 1e-6, (centre[0], centre[1]), centre[2], radius,
                                   phi0, omega, ramp, yaw_mode, yaw_now)
        self.set_segment(t_us, segment)
        return segment

    # -- landing --------------------------------------------------------------------------

    def begin_landing(self, t_us: int, xy: np.ndarray | None, yaw: float | None) -> None:
        """Fly to ``xy`` (None: here) at the current height, then descend and land."""
        here = self.reference_state(t_us)
        self._landing_xy = here[0:2, 0].copy() if xy is None else np.asarray(xy, float)[0:2]
        self._landing_yaw = yaw
        self.flight.landing = True
        if self.flight.landed:
            self._landing_phase = "down"
            return
        far = math.hypot(*(self._landing_xy - here[0:2, 0])) > self.p["NAV_ACC_RAD"]
        if far:
            self.move_to(t_us, np.array([*self._landing_xy, here[2, 0]]), yaw)
            self._landing_phase = "approach"
        else:
            self._landing_phase = ""
            self._descend(t_us)

    def continue_landing(self, t_us: int) -> None:
        """The next phase of a landing in progress (approach, fast then slow descent)."""
        if self.flight.landed or not self.flight.landing:
            return
        if self._landing_phase == "approach":
            if self.move_done(t_us):
                self._landing_phase = ""
                self._descend(t_us)
        else:
            self._descend(t_us)

    def _descend(self, t_us: int) -> None:
        height = float(self.state[2]) - self.flight.ground_z
        fast = height > self.p["MPC_LAND_ALT2"]
        phase = "fast" if fast else "slow"
        if phase == self._landing_phase:
            return
        speed = self.p["MPC_Z_VEL_MAX_DN"] if fast else self.p["MPC_LAND_SPEED"]
        start = self.reference_state(t_us)
        self.set_segment(t_us, tj.plan_velocity(t_us * 1e-6, start, np.array([0.0, 0.0, -speed]),
                                                None, self.limits(), yaw=self._landing_yaw))
        self._landing_phase = phase
