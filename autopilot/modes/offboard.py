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

from autopilot.modes import trajectory as tj
from autopilot.modes.base import FlightMode, Refusal, register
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
) -> np.ndarray | None:
    """The segment that follows setpoint ``sp`` from reference state ``start`` ((4, 3)); None
    when ``sp`` repeats the previous one (keep the running move)."""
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

    # A velocity change takes as long as the acceleration limits need (a smoothstep of the
    # velocity peaks at 1.5 dv / T), as PX4's velocity control, not the planned moves' pace:
    # a climb told vz = 0 stops within v^2 / (1.3 a) instead of drifting on.
    dv_xy = math.hypot(*(vel[i] - start[i, 1] if not math.isnan(vel[i]) else 0.0
                         for i in range(2)))
    if not math.isnan(vel[2]):
        t_floor = max(t_floor, 1.5 * abs(vel[2] - start[2, 1]) / limits.a_z)
    t_floor = max(t_floor, 1.5 * dv_xy / limits.a_xy)
    # the commanded velocity itself (already clamped) is allowed even above the cruise limit
    fast = math.hypot(*(np.nan_to_num(vel[0:2]) + est[0:2]))
    loose = tj.Limits(**{**limits.__dict__, "v_xy": max(limits.v_xy, 1.1 * fast),
                         "yaw_rate": max(limits.yaw_rate, 1.1 * abs(sp.yaw_rate or 0.0))})
    if np.all(np.isnan(sp.pos)) and sp.yaw is None:
        # velocities (or accelerations) only: the velocity change is the whole move, the
        # acceleration limits fix its duration (a planned move would stretch it as for a
        # rest-to-rest distance, and a stop would coast on)
        big_t = max(t_floor, limits.t_min)
        return tj.quintic_segment(t0, start, goal_at(big_t), big_t)
    return tj.plan_move(t0, start, goal_at, loose, t_floor)


@register
class Offboard(FlightMode):
    """PX4 OFFBOARD: follow the setpoints a companion or ground script streams; entering and
    arming need a recent one, and their loss is a failsafe."""

    key = (PX4_MAIN_OFFBOARD, 0)
    name = "Offboard"

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        self._sp: Setpoint | None = None
        self._sp_prev: Setpoint | None = None
        self._sp_prev2: Setpoint | None = None

    def receive(self, sp: Setpoint) -> None:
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

    def follow(self, t_us: int, entering: bool = False) -> None:
        """The move towards the newest setpoint (none if it repeats the previous one)."""
        host, nav, flight = self.host, self.nav, self.host.flight
        sp, s = self._sp, host.sensors
        if sp is None or s is None or not host.armed:
            return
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
        prev = self._sp_prev if self._sp_prev is not None and self._sp_prev.t_us < sp.t_us \
            else None
        gap_s = host.p["COM_OF_LOSS_T"] * host.link_time_scale
        p = host.p
        limits = tj.Limits(**{**nav.limits(speed=p["MPC_XY_VEL_MAX"]).__dict__,
                              "a_xy": p["MPC_ACC_HOR_MAX"], "a_z": p["MPC_ACC_UP_MAX"]})
        segment = plan_setpoint(t_us * 1e-6, start, sp, prev, self._sp_prev2, limits, gap_s,
                                same_as_previous=not entering and prev is not None
                                and prev.same_target(sp) and not nav.idle)
        if segment is not None:
            nav.set_segment(t_us, segment)
