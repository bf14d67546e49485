"""Offboard (PX4 OFFBOARD) and its setpoints: what a SET_POSITION_TARGET_* carries once
converted to the world ENU frame, and the reference move each new setpoint starts.

Per axis, as the type_mask says: a position (with its velocity and acceleration as
feed-forward when given), a velocity, an acceleration, or nothing (hold). A stream of moving
positions without velocities gets its velocity estimated from consecutive setpoints (only when
the last three agree, so a step is not mistaken for motion). The move to the next setpoint
aims at where the target will be when the move ends, arriving with the target's velocity:
between setpoints the reference is interpolated smoothly, with velocity and acceleration fed
forward, instead of stepping at the setpoint rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.io import POS, VEL
from autopilot.modes import trajectory as tj
from autopilot.modes.base import FlightMode, Refusal, register
from autopilot.reference import (
    REF_ACC,
    REF_ATTITUDE,
    REF_PITCH,
    REF_POS,
    REF_ROLL,
    REF_THRUST,
    REF_VEL,
    REF_YAW,
    REF_YAW_ACC,
    REF_YAW_RATE,
)
from autopilot.wire import PX4_MAIN_OFFBOARD

#: Consecutive position differences agreeing within this share count as a moving target.
_STREAM_AGREEMENT = 0.3


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint in the world ENU frame; NaN / None = not given (type_mask)."""

    t_us: int
    pos: np.ndarray  #: (3,) [m]
    vel: np.ndarray  #: (3,) [m/s]
    acc: np.ndarray  #: (3,) [m/s^2]
    yaw: float | None = None  #: ENU yaw [rad]
    yaw_rate: float | None = None  #: about world up [rad/s]

    def same_target(self, other: Setpoint) -> bool:
        """Whether ``other`` asks for exactly the same thing (a repeated setpoint)."""
        for a, b in ((self.pos, other.pos), (self.vel, other.vel), (self.acc, other.acc)):
            if not np.array_equal(np.isnan(a), np.isnan(b)):
                return False
            m = ~np.isnan(a)
            if np.any(np.abs(a[m] - b[m]) > 1e-6):
                return False
        return self.yaw == other.yaw and self.yaw_rate == other.yaw_rate


@dataclass(frozen=True)
class AttitudeSetpoint:
    """An offboard attitude setpoint (SET_ATTITUDE_TARGET) in the paper's frames: the attitude
    (ZYX roll, pitch, yaw of body FLU in world ENU) or the body rates (p, q, r, FLU), and the
    collective thrust as a share of the largest (0..1)."""

    t_us: int
    thrust: float
    attitude: tuple[float, float, float] | None = None  #: [rad]
    rates: tuple[float, float, float] | None = None  #: [rad/s]


class AttitudeTarget:
    """The reference of attitude setpoints, every tick: the given attitude, or the attitude
    the given body rates turn (integrated from where the vehicle was), roll and pitch within
    the tilt limit; the position reference follows the vehicle."""

    def __init__(self) -> None:
        self.sp: AttitudeSetpoint | None = None
        self.angles = np.zeros(3)  #: the attitude flown now (roll, pitch, yaw) [rad]
        self.tilt = math.radians(30.0)
        self._t_us: int | None = None

    def start(self, s: np.ndarray) -> None:
        """Begin from the vehicle's attitude ``s`` (state layout)."""
        self.angles[:] = s[6:9]
        self._t_us = None

    def write(self, t_us: int, s: np.ndarray, ref: np.ndarray) -> None:
        sp = self.sp
        if sp is None:
            return
        a = self.angles
        yaw_rate = 0.0
        if sp.attitude is not None:
            a[0], a[1], a[2] = sp.attitude
        elif sp.rates is not None and self._t_us is not None:
            dt = (t_us - self._t_us) * 1e-6
            p, q, r = sp.rates
            sf, cf, ct = math.sin(a[0]), math.cos(a[0]), math.cos(a[1])
            yaw_rate = (sf * q + cf * r) / ct  # eta' = W(eta) Omega
            a[0] += dt * (p + (sf * q + cf * r) * math.tan(a[1]))
            a[1] += dt * (cf * q - sf * r)
            a[2] = tj._wrap(a[2] + dt * yaw_rate)
        self._t_us = t_us
        a[0] = min(max(a[0], -self.tilt), self.tilt)
        a[1] = min(max(a[1], -self.tilt), self.tilt)
        ref[REF_POS] = s[POS]
        ref[REF_VEL] = s[VEL]
        ref[REF_ACC] = 0.0
        ref[REF_YAW], ref[REF_YAW_RATE], ref[REF_YAW_ACC] = a[2], yaw_rate, 0.0
        ref[REF_ATTITUDE] = 1.0
        ref[REF_ROLL], ref[REF_PITCH] = a[0], a[1]
        ref[REF_THRUST] = sp.thrust


def estimated_velocity(sp: Setpoint, prev: Setpoint | None, prev2: Setpoint | None,
                       max_gap_s: float) -> np.ndarray:
    """Velocity of a stream of positions (zeros unless the last three setpoints agree)."""
    est = np.zeros(3)
    if prev is None or prev2 is None:
        return est
    dt1, dt0 = (sp.t_us - prev.t_us) * 1e-6, (prev.t_us - prev2.t_us) * 1e-6
    if not (0.0 < dt1 <= max_gap_s and 0.0 < dt0 <= max_gap_s):
        return est
    for i in range(3):
        if math.isnan(sp.pos[i]) or math.isnan(prev.pos[i]) or math.isnan(prev2.pos[i]):
            continue
        d1 = (sp.pos[i] - prev.pos[i]) / dt1
        d0 = (prev.pos[i] - prev2.pos[i]) / dt0
        if abs(d1 - d0) <= _STREAM_AGREEMENT * abs(d1) + 1e-3:
            est[i] = d1
    return est


def clamp_velocity(vel: np.ndarray, v_xy: float, v_up: float, v_down: float) -> np.ndarray:
    out = np.array(vel, dtype=float)
    h = math.hypot(out[0], out[1]) if not (math.isnan(out[0]) or math.isnan(out[1])) else 0.0
    if h > v_xy:
        out[0:2] *= v_xy / h
    if not math.isnan(out[2]):
        out[2] = min(max(out[2], -v_down), v_up)
    return out


def plan_setpoint(
    t0: float,
    start: np.ndarray,
    sp: Setpoint,
    prev: Setpoint | None,
    prev2: Setpoint | None,
    limits: tj.Limits,
    max_gap_s: float,
    same_as_previous: bool = False,
    velocity_acc: tuple[float, float] | None = None,
) -> np.ndarray | None:
    """The segment that follows setpoint ``sp`` from reference state ``start`` ((4, 3)); None
    when ``sp`` repeats the previous one (keep the running move). ``velocity_acc``: the
    horizontal and vertical accelerations of a velocity-only setpoint's velocity change
    (None: planned as a move within ``limits``)."""
    if same_as_previous:
        return None
    est = estimated_velocity(sp, prev, prev2, max_gap_s)
    vel = clamp_velocity(sp.vel, limits.v_xy, limits.v_up, limits.v_down)
    t_floor = 0.0
    if prev is not None and np.any(est != 0.0):
        t_floor = min((sp.t_us - prev.t_us) * 1e-6, max_gap_s)

    def goal_at(big_t: float) -> np.ndarray:
        g = np.zeros((4, 3))
        for i in range(3):
            p0, v0, _a0 = start[i]
            a_ff = 0.0 if math.isnan(sp.acc[i]) else float(sp.acc[i])
            if not math.isnan(sp.pos[i]):
                v_ff = est[i] if math.isnan(vel[i]) else float(vel[i])
                g[i] = (sp.pos[i] + v_ff * big_t + 0.5 * a_ff * big_t**2, v_ff + a_ff * big_t,
                        a_ff)
            elif not math.isnan(vel[i]):
                g[i] = (p0 + 0.5 * (v0 + vel[i]) * big_t, vel[i], a_ff)
            elif not math.isnan(sp.acc[i]):
                g[i] = (p0 + v0 * big_t + 0.5 * a_ff * big_t**2, v0 + a_ff * big_t, a_ff)
            else:
                g[i] = (p0 + 0.5 * v0 * big_t, 0.0, 0.0)
        y0, r0 = start[3, 0], start[3, 1]
        rate = sp.yaw_rate if sp.yaw_rate is not None else 0.0
        if sp.yaw is not None:
            g[3] = (y0 + tj._wrap(sp.yaw - y0) + rate * big_t, rate, 0.0)
        elif sp.yaw_rate is not None:
            g[3] = (y0 + 0.5 * (r0 + rate) * big_t, rate, 0.0)
        else:
            g[3] = (y0 + 0.5 * r0 * big_t, 0.0, 0.0)
        return g

    # the commanded velocity itself (already clamped) is allowed even above the cruise limit
    fast = math.hypot(*(np.nan_to_num(vel[0:2]) + est[0:2]))
    loose = tj.Limits(**{**limits.__dict__, "v_xy": max(limits.v_xy, 1.1 * fast),
                         "yaw_rate": max(limits.yaw_rate, 1.1 * abs(sp.yaw_rate or 0.0))})
    if np.all(np.isnan(sp.pos)) and velocity_acc is not None:
        # Velocities (or accelerations) only: the velocity change is the whole move and lasts
        # what the acceleration limits need (a smoothstep of the velocity peaks at 1.5 dv / T),
        # as PX4's velocity control; a planned move would stretch it as for a rest-to-rest
        # distance, and a climb told vz = 0 would coast on. A heading to turn to takes what
        # the yaw limits need.
        a_xy, a_z = velocity_acc
        dv_xy = math.hypot(*(vel[i] - start[i, 1] if not math.isnan(vel[i]) else 0.0
                             for i in range(2)))
        big_t = max(t_floor, limits.t_min, 1.5 * dv_xy / a_xy)
        if not math.isnan(vel[2]):
            big_t = max(big_t, 1.5 * abs(vel[2] - start[2, 1]) / a_z)
        if sp.yaw is not None:
            turn = abs(tj._wrap(sp.yaw - start[3, 0]))
            big_t = max(big_t, 1.875 * turn / loose.yaw_rate,
                        math.sqrt(5.7735 * turn / loose.yaw_acc))
        return tj.quintic_segment(t0, start, goal_at(big_t), big_t)
    dv = [vel[i] - start[i, 1] for i in range(3) if not math.isnan(vel[i])]
    if dv:
        t_floor = max(t_floor, 1.875 * math.sqrt(sum(d * d for d in dv)) / limits.a_xy)
    return tj.plan_move(t0, start, goal_at, loose, t_floor)


@register
class Offboard(FlightMode):
    """PX4 OFFBOARD: follow the setpoints a companion or ground script streams; entering and
    arming need a recent one, and their loss is a failsafe."""

    key = (PX4_MAIN_OFFBOARD, 0)
    name = "Offboard"

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        self._sp: Setpoint | AttitudeSetpoint | None = None
        self._sp_prev: Setpoint | AttitudeSetpoint | None = None
        self._sp_prev2: Setpoint | AttitudeSetpoint | None = None
        self.attitude = AttitudeTarget()

    def receive(self, sp: Setpoint | AttitudeSetpoint) -> None:
        """A new setpoint (world ENU, converted from the wire), whatever the mode."""
        self._sp_prev2, self._sp_prev, self._sp = self._sp_prev, self._sp, sp

    def recent(self, t_us: int) -> bool:
        sp = self._sp
        timeout = self.host.p["COM_OF_LOSS_T"] * self.host.link_time_scale * 1e6
        return sp is not None and t_us - sp.t_us <= timeout

    def can_enter(self, t_us: int) -> Refusal | None:
        if not self.recent(t_us):
            return Refusal("Offboard: no recent setpoint (stream setpoints first)", True)
        return None

    def arm_problem(self, t_us: int) -> str | None:
        return None if self.recent(t_us) else "Offboard without setpoints"

    def input_lost(self, t_us: int) -> str | None:
        return None if self.recent(t_us) else "offboard setpoints lost"

    def enter(self, t_us: int) -> None:
        self.follow(t_us, entering=True)

    def on_armed(self, t_us: int) -> None:
        self.follow(t_us, entering=True)

    def exit(self, t_us: int) -> None:
        self._end_attitude(t_us)

    def _end_attitude(self, t_us: int) -> None:
        """Back to the position reference: a stop planned from where the vehicle is."""
        host = self.host
        if host.attitude_target is None:
            return
        host.attitude_target = None
        s = host.sensors
        if s is not None:
            start = np.zeros((4, 3))
            start[0:3, 0], start[0:3, 1], start[3, 0] = s[0:3], s[3:6], s[8]
            self.nav.set_segment(t_us, tj.plan_stop(t_us * 1e-6, start, self.nav.limits()))

    def _follow_attitude(self, t_us: int, sp: AttitudeSetpoint, s: np.ndarray) -> None:
        host, flight = self.host, self.host.flight
        hover, tilt = host.attitude_envelope()
        if flight.landed:
            if sp.thrust <= hover:
                return
            flight.landed = False
            flight.taking_off = False
            flight.has_flown = True
            flight.land_since_us = None
            self.nav.reset_controller()
        target = self.attitude
        if host.attitude_target is None:
            target.start(s)
            host.attitude_target = target
        target.sp, target.tilt = sp, tilt
        # the position reference the vehicle returns to when attitude setpoints end
        self.nav.hold_here(t_us)

    def follow(self, t_us: int, entering: bool = False) -> None:
        """The move towards the newest setpoint (none if it repeats the previous one)."""
        host, nav, flight = self.host, self.nav, self.host.flight
        sp, s = self._sp, host.sensors
        if sp is None or s is None or not host.armed:
            return
        if isinstance(sp, AttitudeSetpoint):
            self._follow_attitude(t_us, sp, s)
            return
        self._end_attitude(t_us)
        if flight.landed:
            goes_up = (math.isfinite(sp.pos[2]) and sp.pos[2] > flight.ground_z + 0.3) or (
                math.isfinite(sp.vel[2]) and sp.vel[2] > 0.1)
            if not goes_up:
                return
            flight.landed = False
            flight.taking_off = False
            flight.has_flown = True
            flight.land_since_us = None
            nav.reset_controller()
            start = np.zeros((4, 3))
            start[0:3, 0], start[3, 0] = s[0:3], s[8]
        else:
            start = nav.reference_state(t_us)
        prev = self._sp_prev if isinstance(self._sp_prev, Setpoint) \
            and self._sp_prev.t_us < sp.t_us else None
        prev2 = self._sp_prev2 if isinstance(self._sp_prev2, Setpoint) else None
        gap_s = host.p["COM_OF_LOSS_T"] * host.link_time_scale
        p = host.p
        segment = plan_setpoint(t_us * 1e-6, start, sp, prev, prev2,
                                nav.limits(speed=p["MPC_XY_VEL_MAX"]), gap_s,
                                same_as_previous=not entering and prev is not None
                                and prev.same_target(sp) and not nav.idle,
                                velocity_acc=(p["MPC_ACC_HOR_MAX"], p["MPC_ACC_UP_MAX"]))
        if segment is not None:
            nav.set_segment(t_us, segment)
