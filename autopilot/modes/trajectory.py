"""Smooth reference generation for the flight modes: one segment at a time, evaluated per tick.

A segment is a small float64 array (``SEG_LEN``) that a compiled kernel evaluates every tick
into the controller's reference vector (position, velocity, acceleration, yaw and its two
derivatives). Two kinds:

- a **quintic move**: per channel (x, y, z, yaw) a fifth-degree polynomial from a start state
  (p, v, a) to a goal state over a duration T, the minimum-jerk curve; after T the goal state is
  extrapolated at constant velocity, so a goal at rest is a hold and a goal with a velocity is a
  steady climb, descent or cruise;
- an **orbit**: a circle around a centre whose angular speed ramps up smoothly (quintic
  smoothstep), yaw facing the centre, along the tangent, or fixed.

Every new segment starts from the current reference state (position, velocity, acceleration),
so the reference the controller sees is continuous in position, velocity and acceleration
however often the modes re-plan. Planning (choosing T within the speed and acceleration
limits) is Python and happens only on transitions; the per-tick work is one kernel call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from autopilot.reference import REF_LEN

SEG_LEN = 32
S_KIND, S_T0, S_T = 0, 1, 2  #: kind, start time [s], duration [s]
S_COEF = 3  #: quintic: 4 channels x 6 coefficients (x, y, z, yaw), lowest order first
# Orbit layout (after S_KIND, S_T0):
O_CX, O_CY, O_Z, O_R, O_PHI0, O_W, O_TR, O_YAW_MODE, O_YAW0 = 3, 4, 5, 6, 7, 8, 9, 10, 11
KIND_QUINTIC, KIND_ORBIT = 0.0, 1.0
#: Orbit yaw behaviours (as MAV_CMD_DO_ORBIT param3).
YAW_FACE_CENTER, YAW_HOLD, YAW_TANGENT = 0, 1, 3

CHANNELS = 4  #: x, y, z, yaw
#: Longest planned move [s] (a 10 km leg at 3 m/s takes about an hour).
MAX_MOVE_S = 7200.0
#: Reference vector indices of position, velocity, acceleration per channel.
_REF_IDX = np.array([[0, 3, 6], [1, 4, 7], [2, 5, 8], [9, 10, 11]], dtype=np.int64)


@njit(cache=True)
def evaluate(seg: np.ndarray, t: float, ref: np.ndarray) -> None:
    """Write the reference of segment ``seg`` at time ``t`` [s] into ``ref`` (REF layout)."""
    tau = t - seg[1]
    if tau < 0.0:
        tau = 0.0
    if seg[0] == 0.0:
        big_t = seg[2]
        te = tau if tau < big_t else big_t
        extra = tau - te
        for ch in range(4):
            o = 3 + 6 * ch
            c0, c1, c2 = seg[o], seg[o + 1], seg[o + 2]
            c3, c4, c5 = seg[o + 3], seg[o + 4], seg[o + 5]
            p = c0 + te * (c1 + te * (c2 + te * (c3 + te * (c4 + te * c5))))
            v = c1 + te * (2.0 * c2 + te * (3.0 * c3 + te * (4.0 * c4 + te * 5.0 * c5)))
            a = 2.0 * c2 + te * (6.0 * c3 + te * (12.0 * c4 + te * 20.0 * c5))
            if extra > 0.0:
                p += v * extra
                a = 0.0
            if ch < 3:
                ref[ch] = p
                ref[3 + ch] = v
                ref[6 + ch] = a
            else:
                ref[9] = p
                ref[10] = v
                ref[11] = a
    else:
        cx, cy, z, r = seg[3], seg[4], seg[5], seg[6]
        phi0, w, tr, yaw_mode, yaw0 = seg[7], seg[8], seg[9], seg[10], seg[11]
        if tau < tr:
            u = tau / tr
            phi = phi0 + w * tr * (u**4 * (2.5 - 3.0 * u + u * u))
            dphi = w * u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
            ddphi = w / tr * u * u * (30.0 - 60.0 * u + 30.0 * u * u)
        else:
            phi = phi0 + w * (0.5 * tr + (tau - tr))
            dphi = w
            ddphi = 0.0
        c, s = math.cos(phi), math.sin(phi)
        ref[0] = cx + r * c
        ref[1] = cy + r * s
        ref[2] = z
        ref[3] = -r * dphi * s
        ref[4] = r * dphi * c
        ref[5] = 0.0
        ref[6] = -r * ddphi * s - r * dphi * dphi * c
        ref[7] = r * ddphi * c - r * dphi * dphi * s
        ref[8] = 0.0
        if yaw_mode == 1.0:
            ref[9], ref[10], ref[11] = yaw0, 0.0, 0.0
        else:
            # yaw0 is a whole number of turns here, so the heading continues the entry move's
            offset = math.pi if yaw_mode == 0.0 else (0.5 * math.pi if w >= 0.0 else -0.5 * math.pi)
            ref[9], ref[10], ref[11] = phi + offset + yaw0, dphi, ddphi


def quintic_coefficients(
    p0: float, v0: float, a0: float, p1: float, v1: float, a1: float, big_t: float
) -> tuple[float, float, float, float, float, float]:
    """Coefficients (lowest order first) of the quintic meeting both boundary states."""
    t = big_t
    # residuals the cubic-and-higher terms must make up at t = T
    h = p1 - p0 - v0 * t - 0.5 * a0 * t * t
    vh = v1 - v0 - a0 * t
    ah = a1 - a0
    c3 = (10.0 * h - 4.0 * vh * t + 0.5 * ah * t * t) / t**3
    c4 = (-15.0 * h + 7.0 * vh * t - ah * t * t) / t**4
    c5 = (6.0 * h - 3.0 * vh * t + 0.5 * ah * t * t) / t**5
    return p0, v0, 0.5 * a0, c3, c4, c5


@dataclass
class Limits:
    """Kinematic limits of planned moves (from the PX4-named MPC_* parameters)."""

    v_xy: float = 3.0  #: horizontal speed [m/s]
    v_up: float = 2.0  #: climb rate [m/s]
    v_down: float = 1.0  #: descent rate [m/s]
    a_xy: float = 2.0  #: horizontal acceleration [m/s^2]
    a_z: float = 2.0  #: vertical acceleration [m/s^2]
    yaw_rate: float = math.radians(45.0)  #: [rad/s]
    yaw_acc: float = math.radians(90.0)  #: [rad/s^2]
    t_min: float = 0.3  #: shortest move [s]


def state_of(seg: np.ndarray, t: float) -> np.ndarray:
    """(4, 3) array of (p, v, a) per channel x, y, z, yaw of a segment at time ``t``."""
    ref = np.zeros(REF_LEN)
    evaluate(seg, t, ref)
    return ref[_REF_IDX]


def hold_segment(t0: float, pos: np.ndarray, yaw: float) -> np.ndarray:
    """A segment that stays at ``pos`` with heading ``yaw``."""
    seg = np.zeros(SEG_LEN)
    seg[S_KIND], seg[S_T0], seg[S_T] = KIND_QUINTIC, t0, 1.0
    for ch, p in enumerate((pos[0], pos[1], pos[2], yaw)):
        seg[S_COEF + 6 * ch] = p
    return seg


def quintic_segment(t0: float, start: np.ndarray, goal: np.ndarray, big_t: float) -> np.ndarray:
    """A quintic move from ``start`` to ``goal`` ((4, 3) channel states) over ``big_t`` s."""
    seg = np.zeros(SEG_LEN)
    seg[S_KIND], seg[S_T0], seg[S_T] = KIND_QUINTIC, t0, big_t
    for ch in range(CHANNELS):
        p0, v0, a0 = start[ch]
        p1, v1, a1 = goal[ch]
        seg[S_COEF + 6 * ch : S_COEF + 6 * ch + 6] = quintic_coefficients(
            p0, v0, a0, p1, v1, a1, big_t
        )
    return seg


def _peaks(seg: np.ndarray, samples: int = 48) -> tuple[float, float, float, float, float, float]:
    """Largest horizontal speed, climb, descent, horizontal and vertical acceleration, and yaw
    rate along a quintic segment (sampled)."""
    big_t = seg[S_T]
    tau = np.linspace(0.0, big_t, samples)
    vel, acc = np.zeros((CHANNELS, samples)), np.zeros((CHANNELS, samples))
    for ch in range(CHANNELS):
        c = seg[S_COEF + 6 * ch : S_COEF + 6 * ch + 6]
        vel[ch] = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        acc[ch] = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
    v_xy = float(np.max(np.hypot(vel[0], vel[1])))
    a_xy = float(np.max(np.hypot(acc[0], acc[1])))
    return (v_xy, float(np.max(vel[2])), float(-np.min(vel[2])), a_xy,
            float(np.max(np.abs(acc[2]))), float(np.max(np.abs(vel[3]))))


def plan_move(
    t0: float,
    start: np.ndarray,
    goal_at,
    limits: Limits,
    t_floor: float = 0.0,
) -> np.ndarray:
    """Plan a quintic move from ``start`` ((4, 3)) to ``goal_at(T)`` ((4, 3), the goal may
    depend on the duration, e.g. a moving target) with the shortest duration >= ``t_floor``
    that keeps within ``limits``.

    The first guess is the rest-to-rest minimum-jerk duration (peak speed 1.875 d/T, peak
    acceleration 5.77 d/T^2); it is stretched until the sampled peaks are within limits.
    """
    guess = goal_at(1.0)
    d_xy = math.hypot(guess[0, 0] - start[0, 0], guess[1, 0] - start[1, 0])
    d_z = abs(guess[2, 0] - start[2, 0])
    d_yaw = abs(guess[3, 0] - start[3, 0])
    v_z = limits.v_up if guess[2, 0] >= start[2, 0] else limits.v_down
    big_t = max(
        limits.t_min,
        t_floor,
        1.875 * d_xy / limits.v_xy,
        1.875 * d_z / v_z,
        1.875 * d_yaw / limits.yaw_rate,
        math.sqrt(5.7735 * d_xy / limits.a_xy),
        math.sqrt(5.7735 * d_z / limits.a_z),
        math.sqrt(5.7735 * d_yaw / limits.yaw_acc),
    )
    seg = quintic_segment(t0, start, goal_at(big_t), big_t)
    # what the start state already exceeds cannot be helped: allow it, else no T would do
    v_xy0, v_up0, v_dn0, a_xy0, a_z0, w0 = _peaks(quintic_segment(t0, start, start, 1e-3), 2)
    lim_v_xy = max(limits.v_xy, v_xy0)
    lim_v_up, lim_v_dn = max(limits.v_up, v_up0), max(limits.v_down, v_dn0)
    lim_a_xy, lim_a_z = max(limits.a_xy, a_xy0), max(limits.a_z, a_z0)
    lim_w = max(limits.yaw_rate, w0)
    for _ in range(40):
        v_xy, v_up, v_dn, a_xy, a_z, w = _peaks(seg)
        ratio = max(
            v_xy / (1.05 * lim_v_xy),
            v_up / (1.05 * lim_v_up),
            v_dn / (1.05 * lim_v_dn),
            a_xy / (1.1 * lim_a_xy),
            a_z / (1.1 * lim_a_z),
            w / (1.05 * lim_w),
        )
        if ratio <= 1.0 or big_t >= MAX_MOVE_S:
            break
        big_t = min(big_t * min(max(ratio, 1.05), 1.5), MAX_MOVE_S)
        seg = quintic_segment(t0, start, goal_at(big_t), big_t)
    return seg


def plan_to_rest(
    t0: float, start: np.ndarray, pos: np.ndarray, yaw: float, limits: Limits, t_floor: float = 0.0
) -> np.ndarray:
    """A move from ``start`` to rest at ``pos`` (3) with heading ``yaw`` (unwrapped near the
    start's yaw, so the turn takes the short way)."""
    yaw_goal = start[3, 0] + _wrap(yaw - start[3, 0])
    goal = np.array([[pos[0], 0, 0], [pos[1], 0, 0], [pos[2], 0, 0], [yaw_goal, 0, 0]], float)
    return plan_move(t0, start, lambda _t: goal, limits, t_floor)


def plan_stop(t0: float, start: np.ndarray, limits: Limits) -> np.ndarray:
    """Brake from ``start`` to rest where the braking naturally ends (Hold)."""

    def goal_at(big_t: float) -> np.ndarray:
        g = np.zeros((CHANNELS, 3))
        # a min-jerk stop from speed v covers about v T / 2
        g[:, 0] = start[:, 0] + 0.5 * start[:, 1] * big_t
        return g

    speed = math.hypot(start[0, 1], start[1, 1])
    t_floor = max(speed / limits.a_xy, abs(start[2, 1]) / limits.a_z,
                  abs(start[3, 1]) / limits.yaw_acc) * 1.875
    return plan_move(t0, start, goal_at, limits, t_floor)


def plan_velocity(
    t0: float, start: np.ndarray, vel: np.ndarray, yaw_rate: float | None, limits: Limits,
    yaw: float | None = None,
) -> np.ndarray:
    """Blend from ``start`` into a constant velocity ``vel`` (3) (kept after the blend); the yaw
    follows ``yaw_rate`` if given, else turns to ``yaw`` if given, else stops turning."""
    dv = math.sqrt(sum((vel[i] - start[i, 1]) ** 2 for i in range(3)))
    t_floor = 1.875 * dv / min(limits.a_xy, limits.a_z)

    def goal_at(big_t: float) -> np.ndarray:
        g = np.zeros((CHANNELS, 3))
        for i in range(3):
            g[i, 0] = start[i, 0] + 0.5 * (start[i, 1] + vel[i]) * big_t
            g[i, 1] = vel[i]
        if yaw_rate is not None:
            g[3, 0] = start[3, 0] + 0.5 * (start[3, 1] + yaw_rate) * big_t
            g[3, 1] = yaw_rate
        elif yaw is not None:
            g[3, 0] = start[3, 0] + _wrap(yaw - start[3, 0])
        else:
            g[3, 0] = start[3, 0] + 0.5 * start[3, 1] * big_t
        return g

    # limits on the speed itself are the caller's business (it clamps the commanded velocity)
    loose = Limits(**{**limits.__dict__, "v_xy": max(limits.v_xy, 1.1 * math.hypot(*vel[:2])),
                      "v_up": max(limits.v_up, 1.1 * vel[2]),
                      "v_down": max(limits.v_down, -1.1 * vel[2]),
                      "yaw_rate": max(limits.yaw_rate, 1.1 * abs(yaw_rate or 0.0))})
    return plan_move(t0, start, goal_at, loose, t_floor)


def orbit_segment(
    t0: float,
    centre: tuple[float, float],
    z: float,
    radius: float,
    phi0: float,
    omega: float,
    ramp_s: float,
    yaw_mode: int,
    yaw_start: float,
) -> np.ndarray:
    """An orbit starting at rest at angle ``phi0`` on the circle; ``omega`` > 0 is
    counter-clockwise seen from above (ENU). ``yaw_start`` is the (unwrapped) heading the entry
    move ended with, :func:`orbit_yaw_at_start` up to whole turns."""
    seg = np.zeros(SEG_LEN)
    seg[S_KIND], seg[S_T0] = KIND_ORBIT, t0
    seg[O_CX], seg[O_CY], seg[O_Z], seg[O_R] = centre[0], centre[1], z, radius
    seg[O_PHI0], seg[O_W], seg[O_TR] = phi0, omega, max(ramp_s, 1e-3)
    seg[O_YAW_MODE] = float(yaw_mode)
    if yaw_mode == YAW_HOLD:
        seg[O_YAW0] = yaw_start
    else:
        natural = orbit_yaw_at_start(phi0, omega, yaw_mode, 0.0)
        seg[O_YAW0] = 2.0 * math.pi * round((yaw_start - natural) / (2.0 * math.pi))
    return seg


def orbit_yaw_at_start(phi0: float, omega: float, yaw_mode: int, yaw0: float) -> float:
    """Heading an orbit segment has at its start (the entry move must end with it)."""
    if yaw_mode == YAW_HOLD:
        return yaw0
    if yaw_mode == YAW_TANGENT:
        return phi0 + (0.5 * math.pi if omega >= 0 else -0.5 * math.pi)
    return phi0 + math.pi


def orbit_angle(seg: np.ndarray, t: float) -> float:
    """Angle travelled around the centre since the orbit started [rad] (signed)."""
    tau = max(0.0, t - seg[S_T0])
    w, tr = seg[O_W], seg[O_TR]
    if tau < tr:
        u = tau / tr
        return w * tr * (u**4 * (2.5 - 3.0 * u + u * u))
    return w * (0.5 * tr + (tau - tr))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi
