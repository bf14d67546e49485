"""The simulated vehicle: Newton-Euler rigid body with the morphing frame, rotors, servos,
disturbances and the ground, integrated by fixed-step RK4 (model-spec §5.1, §6, §8).

The state vector has the autopilot's sensor layout (``autopilot.io``): position, velocity,
ZYX Euler angles, body rates, rotor speeds, arm angles and arm rates. The frame geometry is the
autopilot's own code (``autopilot.airframe``) evaluated with the plant's true parameters.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.airframe import (
    _CORNER,  # the servo joints in units of a: the airframe's own table
    ARM_ZERO,
    B_THRUST,
    GRAVITY,
    H_MOTOR,
    J_ROTOR,
    K_AF_X,
    K_AF_Y,
    K_AF_Z,
    K_DF_X,
    K_DF_Y,
    K_DF_Z,
    K_DRAG,
    M_ARM,
    M_MOTOR,
    OMEGA_MAX,
    OMEGA_MIN,
    SPIN,
    A,
    D,
    arm_direction,
    mass_properties_of,
    total_mass,
)
from autopilot.allocation import hover_speeds
from autopilot.io import STATE_LEN
from autopilot.kernel_views import matrix
from autopilot.wire import CONFIG_BY_NAME, SIGMA_MAX, SIGMA_MIN
from sitl.battery import Battery
from sitl.config import SimConfig, disturbance_terms
from sitl.wind import WindModel

# Plant settings vector.
P_MOTOR_TAU, P_SERVO_K, P_SERVO_TAU, P_SERVO_V = 0, 1, 2, 3
P_JDOT, P_ARM_MOMENTUM, P_ROTOR_REACTION, P_QUAD_FRICTION = 4, 5, 6, 7
P_MOTOR_TAU_DOWN, P_ESC_PERIOD, P_ESC_STEPS, P_VOLTAGE_LIMIT = 8, 9, 10, 11
P_LEN = 12

#: Touching the ground faster than this, or this tilted, is a crash.
CRASH_SPEED, CRASH_TILT = 3.0, math.radians(60.0)
#: Beyond these the state is diverging, not flying: a numerical failure (a multirotor falls at
#: 20-30 m/s and a racing one rolls at about 35 rad/s).
SPEED_LIMIT, RATE_LIMIT = 100.0, 200.0
#: Step of the finite difference for J'(sigma) [s].
_JDOT_H = 1e-4

STATUS_FLYING, STATUS_GROUND, STATUS_CRASHED, STATUS_DIVERGED = 0, 1, 2, 3

# The world's inputs to the kernel, read each tick (``Plant.ext``): the wind velocity (world
# ENU, m/s; the drag acts on the air-relative velocity v - v_wind) and the supply voltage as a
# share of the full pack's (1.0: full; it caps the rotor speed when actuators.voltage_limit).
EXT_WIND, EXT_SUPPLY = 0, 3
EXT_LEN = 4


@njit(cache=True)
def _solve3(ws: np.ndarray, at: int, b0: float, b1: float, b2: float) -> tuple[float, float, float]:
    """J^-1 b for the symmetric positive definite 3x3 J held row by row at ws[at:at + 9]
    (Cramer's rule). Scalars and an offset, not views: a view costs two reference-counting
    calls, and derivatives() solves at every RK4 stage."""
    a00, a01, a02 = ws[at], ws[at + 1], ws[at + 2]
    a11, a12, a22 = ws[at + 4], ws[at + 5], ws[at + 8]
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    return ((c00 * b0 + c01 * b1 + c02 * b2) / det, (c01 * b0 + c11 * b1 + c12 * b2) / det,
            (c02 * b0 + c12 * b1 + c22 * b2) / det)


@njit(cache=True)
def arm_inertia(af: np.ndarray) -> float:
    """Inertia of one arm (rod + motor) about its servo axis [kg m^2] (model-spec §3.6)."""
    return af[M_ARM] * af[D] ** 2 / 3.0 + af[M_MOTOR] * af[D] ** 2


@njit(cache=True)
def disturbance_at(t: float, terms: np.ndarray, out: np.ndarray) -> None:
    """out[0:3] = d1(t), out[3:6] = d2(t) from ``terms`` (3, 6, K): the amplitude, angular
    frequency and phase of K sinusoids per component (a constant is w = 0, phase = pi/2)."""
    for k in range(6):
        out[k] = 0.0
    for j in range(terms.shape[2]):
        # A column of six sinusoids of one frequency and phase (the paper's: all six share
        # sin(0.5 t)) takes one sine, not six: the same argument, the same bits. (Equal
        # zeros of opposite signs give sines of opposite signs, which add the same to a
        # sum that starts at +0.0.)
        w, phase = terms[1, 0, j], terms[2, 0, j]
        shared = True
        for k in range(1, 6):
            shared = shared and terms[1, k, j] == w and terms[2, k, j] == phase
        if shared:
            sine = math.sin(w * t + phase)
            for k in range(6):
                if terms[0, k, j] != 0.0:
                    out[k] += terms[0, k, j] * sine
        else:
            for k in range(6):
                if terms[0, k, j] != 0.0:
                    out[k] += terms[0, k, j] * math.sin(terms[1, k, j] * t + terms[2, k, j])


@njit(cache=True)
def _servo_volts(cmd: np.ndarray, pp: np.ndarray, i: int) -> float:
    return min(max(cmd[4 + i], -pp[P_SERVO_V]), pp[P_SERVO_V])


# A frame in a workspace: CoG, J, rotor positions, the arm angles they are of (_F_OF: 1.0
# once it holds them, then the four angles) and the arms' directions at those angles.
_F_COG, _F_J, _F_R, _F_OF, _F_ARMS, _F_LEN = 0, 3, 12, 24, 29, 37
# Workspace of derivatives(): the frame, the frame J' is taken from (_W_J2) and its arm angles,
# a 3-vector (a servo stop's impulse), the arms' angular momentum and its rate, four arm rates.
_W_COG, _W_J, _W_R, _W_J2 = _F_COG, _F_J, _F_R, _F_LEN
_W_SIGMA2 = _W_J2 + _F_LEN
_W_IMPULSE = _W_SIGMA2 + 4
_W_H, _W_HD, _W_RATES = _W_IMPULSE + 3, _W_IMPULSE + 6, _W_IMPULSE + 9
_W_LEN = _W_RATES + 4


@njit(cache=True)
def _frame(src: np.ndarray, i0: int, af: np.ndarray, ws: np.ndarray, at: int) -> None:
    """The frame at ws[at:at + _F_LEN] for the arm angles src[i0:i0 + 4]: mass_properties,
    unless it already holds those of these angles (the arms hold still between transitions,
    and the same inputs give the same bits). A workspace serves one airframe ``af``. (Offsets,
    not views: this runs at every RK4 stage, and each view costs two reference counts.)"""
    of, u = at + _F_OF, at + _F_ARMS
    held = ws[of] == 1.0
    if (held and src[i0] == ws[of + 1] and src[i0 + 1] == ws[of + 2]
            and src[i0 + 2] == ws[of + 3] and src[i0 + 3] == ws[of + 4]):
        return  # 0.0 == -0.0: the same cos and sin of ARM_ZERO + sigma
    # Most transitions turn one or two arms: the others keep their directions (their cosine
    # and sine are a third of the frame's cost).
    for i in range(4):
        if not (held and src[i0 + i] == ws[of + 1 + i]):
            ws[u + 2 * i], ws[u + 2 * i + 1] = arm_direction(src[i0 + i], i)
            ws[of + 1 + i] = src[i0 + i]
    mass_properties_of(((ws[u], ws[u + 1]), (ws[u + 2], ws[u + 3]), (ws[u + 4], ws[u + 5]),
                        (ws[u + 6], ws[u + 7])), af,
                       ws[at + _F_COG:at + _F_J], matrix(ws[at + _F_J:at + _F_R], 3, 3),
                       matrix(ws[at + _F_R:at + _F_OF], 4, 3))
    ws[of] = 1.0


@njit(cache=True)
def arm_momentum(sigma: np.ndarray, rate: np.ndarray, acc: np.ndarray, af: np.ndarray,
                 cog: np.ndarray, h: np.ndarray, hd: np.ndarray) -> None:
    """h = the arms' angular momentum relative to the body, about the CoG ``cog`` (body
    axes), and hd = its rate, for arm angles, rates and accelerations ``sigma``, ``rate``,
    ``acc``. Per arm (rod + motor turning about the servo axis at c_i, direction u_i):
    sigma_i' [(J_a + mu c_i.u_i) e_z - m_m h_m d u_i] with mu = m_a d / 2 + m_m d (the
    c_i x p_arm term: the arm's linear momentum p_i = mu sigma_i' u_i^perp about the
    structure's origin), less p_G x sum p_i (taken about the moving CoG)."""
    a, d, mm, hm = af[A], af[D], af[M_MOTOR], af[H_MOTOR]
    mu = 0.5 * af[M_ARM] * d + mm * d
    ja, k = arm_inertia(af), mm * hm * d
    hx = hy = hz = dx = dy = dz = px = py = qx = qy = 0.0
    for i in range(4):
        cx, cy = a * _CORNER[i, 0], a * _CORNER[i, 1]
        ang = ARM_ZERO[i] + sigma[i]
        ux, uy = math.cos(ang), math.sin(ang)
        vx, vy = -uy, ux
        cu, cv = cx * ux + cy * uy, cx * vx + cy * vy
        w, al = rate[i], acc[i]
        hz += w * (ja + mu * cu)
        dz += al * (ja + mu * cu) + w * w * mu * cv
        hx -= k * w * ux
        hy -= k * w * uy
        dx -= k * (al * ux + w * w * vx)
        dy -= k * (al * uy + w * w * vy)
        px += mu * w * vx
        py += mu * w * vy
        qx += mu * (al * vx - w * w * ux)
        qy += mu * (al * vy - w * w * uy)
    gx, gy, gz = cog[0], cog[1], cog[2]
    h[0], h[1], h[2] = hx + gz * py, hy - gz * px, hz - (gx * py - gy * px)
    hd[0], hd[1], hd[2] = dx + gz * qy, dy - gz * qx, dz - (gx * qy - gy * qx)


@njit(cache=True, inline="always")
def _row(ws: np.ndarray, at: int, k: int, x: float, y: float, z: float) -> float:
    """Row k of the 3x3 matrix held row by row at ws[at:at + 9] times (x, y, z)."""
    return ws[at + 3 * k] * x + ws[at + 3 * k + 1] * y + ws[at + 3 * k + 2] * z


@njit(cache=True, inline="always")
def derivatives(
    s: np.ndarray, cmd: np.ndarray, dist: np.ndarray, ext: np.ndarray, af: np.ndarray,
    pp: np.ndarray, ws: np.ndarray, ds: np.ndarray,
) -> None:
    """ds = ds/dt of the state ``s`` under actuator commands ``cmd``, disturbance ``dist`` and
    the world's inputs ``ext`` (EXT_*); ``ws``: scratch space of _W_LEN floats, so that
    nothing is allocated per call. The frame is read from ``ws`` by offset (J row by row at
    _W_J, the rotor positions at _W_R): views would cost reference counts at every stage."""
    m, g = total_mass(af), af[GRAVITY]
    _frame(s, 16, af, ws, 0)

    # Rotors: algebraic unless a lag is set; thrust and torques from the actual speeds.
    u1 = tx = ty = tz = 0.0
    omega_r = 0.0
    spin_up = 0.0
    for i in range(4):
        w = s[12 + i]
        f = af[B_THRUST] * w * w
        u1 += f
        tx += f * ws[_W_R + 3 * i + 1]
        ty -= f * ws[_W_R + 3 * i]
        tz -= af[K_DRAG] * SPIN[i] * w * w
        omega_r += SPIN[i] * w
        if pp[P_MOTOR_TAU] > 0.0:
            w_cmd = min(max(cmd[i], af[OMEGA_MIN]), af[OMEGA_MAX])
            if w_cmd < w and pp[P_MOTOR_TAU_DOWN] > 0.0:  # a propeller slows by drag alone
                ds[12 + i] = (w_cmd - w) / pp[P_MOTOR_TAU_DOWN]
            else:
                ds[12 + i] = (w_cmd - w) / pp[P_MOTOR_TAU]
            spin_up += SPIN[i] * ds[12 + i]
        else:
            ds[12 + i] = 0.0

    # Servos: sigma'' = (K_s V - sigma') / tau_s.
    for i in range(4):
        ds[16 + i] = s[20 + i]
        ds[20 + i] = (pp[P_SERVO_K] * _servo_volts(cmd, pp, i) - s[20 + i]) / pp[P_SERVO_TAU]

    # Translation: m v' = R e3 U1 - m g e3 - K_df (v - v_wind) + m d1 (v - 0.0 is v exactly,
    # so the paper world's still air leaves every float as it was).
    phi, theta, psi = s[6], s[7], s[8]
    sf, cf, st, ct, sp, cp = (math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta),
                              math.sin(psi), math.cos(psi))
    ds[0], ds[1], ds[2] = s[3], s[4], s[5]
    ds[3] = (u1 * (cf * st * cp + sf * sp) - af[K_DF_X] * (s[3] - ext[EXT_WIND])) / m + dist[0]
    ds[4] = (u1 * (cf * st * sp - sf * cp) - af[K_DF_Y] * (s[4] - ext[EXT_WIND + 1])) / m \
        + dist[1]
    ds[5] = (u1 * cf * ct - af[K_DF_Z] * (s[5] - ext[EXT_WIND + 2])) / m - g + dist[2]

    # Attitude kinematics: eta' = W(eta) Omega.
    p, q, rr = s[9], s[10], s[11]
    tt = st / ct
    ds[6] = p + sf * tt * q + cf * tt * rr
    ds[7] = cf * q - sf * rr
    ds[8] = (sf * q + cf * rr) / ct

    # Rotation: J Omega' = -Omega x (J Omega) - Omega x h_r + tau - K_af Omega|Omega| + J d2.
    Jw0, Jw1, Jw2 = _row(ws, _W_J, 0, p, q, rr), _row(ws, _W_J, 1, p, q, rr), \
        _row(ws, _W_J, 2, p, q, rr)
    hz = af[J_ROTOR] * omega_r
    arms = pp[P_ARM_MOMENTUM] > 0.0
    if arms:  # -h_arm' - Omega x h_arm (its z part joins the rotors')
        h_arm, hd_arm = ws[_W_H:_W_HD], ws[_W_HD:_W_RATES]
        arm_momentum(s[16:20], s[20:24], ds[20:24], af, ws[_W_COG:_W_J], h_arm, hd_arm)
        hz += h_arm[2]
        tz -= hd_arm[2]
    if pp[P_ROTOR_REACTION] > 0.0:
        tz -= af[J_ROTOR] * spin_up
    if pp[P_QUAD_FRICTION] > 0.0:
        fp, fq, fr = p * p, q * q, rr * rr
    else:
        fp, fq, fr = p * abs(p), q * abs(q), rr * abs(rr)
    rhs0 = -(q * Jw2 - rr * Jw1) - q * hz + tx - af[K_AF_X] * fp
    rhs1 = -(rr * Jw0 - p * Jw2) + p * hz + ty - af[K_AF_Y] * fq
    rhs2 = -(p * Jw1 - q * Jw0) + tz - af[K_AF_Z] * fr
    rhs0 += _row(ws, _W_J, 0, dist[3], dist[4], dist[5])
    rhs1 += _row(ws, _W_J, 1, dist[3], dist[4], dist[5])
    rhs2 += _row(ws, _W_J, 2, dist[3], dist[4], dist[5])
    if arms:  # the x, y parts (motors above or below the arms' plane)
        rhs0 += rr * ws[_W_H + 1] - ws[_W_HD]
        rhs1 -= rr * ws[_W_H] + ws[_W_HD + 1]
        rhs2 += q * ws[_W_H] - p * ws[_W_H + 1]
    if pp[P_JDOT] > 0.0:
        # -J'(sigma) Omega, J' by a forward difference along the arm rates.
        for i in range(4):
            ws[_W_SIGMA2 + i] = s[16 + i] + _JDOT_H * s[20 + i]
        _frame(ws, _W_SIGMA2, af, ws, _W_J2)
        j2, j1 = _W_J2 + _F_J, _W_J
        rhs0 -= ((ws[j2] - ws[j1]) * p + (ws[j2 + 1] - ws[j1 + 1]) * q
                 + (ws[j2 + 2] - ws[j1 + 2]) * rr) / _JDOT_H
        rhs1 -= ((ws[j2 + 3] - ws[j1 + 3]) * p + (ws[j2 + 4] - ws[j1 + 4]) * q
                 + (ws[j2 + 5] - ws[j1 + 5]) * rr) / _JDOT_H
        rhs2 -= ((ws[j2 + 6] - ws[j1 + 6]) * p + (ws[j2 + 7] - ws[j1 + 7]) * q
                 + (ws[j2 + 8] - ws[j1 + 8]) * rr) / _JDOT_H
    ds[9], ds[10], ds[11] = _solve3(ws, _W_J, rhs0, rhs1, rhs2)


#: Workspace of rk4_step(): derivatives' scratch, the four slopes, the stage state, d(t),
#: the state before the step, the commands the actuators act on; then what persists from one
#: step to the next: the ESC's held rotor commands and the time to its next update.
_WS_BEFORE = _W_LEN + 5 * STATE_LEN + 6
_WS_CMD = _WS_BEFORE + STATE_LEN
_WS_ESC_HELD = _WS_CMD + 8
_WS_ESC_CLOCK = _WS_ESC_HELD + 4
RK4_WS_LEN = _WS_ESC_CLOCK + 1


@njit(cache=True)
def esc_output(dt: float, cmd: np.ndarray, af: np.ndarray, pp: np.ndarray, ext: np.ndarray,
               ws: np.ndarray, out: np.ndarray) -> None:
    """out[0:4] = the rotor speed commands the motors act on over the next ``dt``: ``cmd``
    sampled at the ESC's rate and held between updates (P_ESC_PERIOD), quantised to its
    resolution over [0, omega_max] (P_ESC_STEPS), capped by the speed the supply voltage can
    reach (P_VOLTAGE_LIMIT: a motor's speed is proportional to its voltage, Kv)."""
    held = ws[_WS_ESC_HELD:_WS_ESC_HELD + 4]
    period, steps, w_max = pp[P_ESC_PERIOD], pp[P_ESC_STEPS], af[OMEGA_MAX]
    if period <= 0.0 or ws[_WS_ESC_CLOCK] <= 1e-9:  # an update falls in this step
        if period > 0.0:
            ws[_WS_ESC_CLOCK] += period
        for i in range(4):
            w = cmd[i]
            if steps > 0.0:
                w = round(min(max(w, 0.0), w_max) / w_max * steps) * w_max / steps
            held[i] = w
    if period > 0.0:
        ws[_WS_ESC_CLOCK] -= dt
    ceiling = w_max * min(ext[EXT_SUPPLY], 1.0) if pp[P_VOLTAGE_LIMIT] > 0.0 else w_max
    for i in range(4):
        out[i] = min(held[i], ceiling)


@njit(cache=True)
def _diverged(s: np.ndarray) -> bool:
    """A non-finite number anywhere, or a speed or body rate beyond the physical limits."""
    for k in range(s.shape[0]):
        if not math.isfinite(s[k]):
            return True
    return (s[3] * s[3] + s[4] * s[4] + s[5] * s[5] > SPEED_LIMIT * SPEED_LIMIT
            or s[9] * s[9] + s[10] * s[10] + s[11] * s[11] > RATE_LIMIT * RATE_LIMIT)


@njit(cache=True, inline="always")
def rk4_step(
    t: float, dt: float, s: np.ndarray, cmd: np.ndarray, af: np.ndarray, pp: np.ndarray,
    terms: np.ndarray, ext: np.ndarray, ws: np.ndarray,
) -> int:
    """Advance ``s`` in place by one step of ``dt``; returns STATUS_* (STATUS_DIVERGED: the
    step left a non-finite or diverging state, the state before it is kept in ``ws``).
    ``terms``: the disturbance (see disturbance_at); ``ext``: the world's inputs over this
    step (EXT_*, held constant through it); ``ws``: RK4_WS_LEN floats of scratch space."""
    n = s.shape[0]
    ws[_WS_BEFORE:_WS_BEFORE + n] = s
    u = ws[_WS_CMD:_WS_CMD + 8]  # the commands the actuators act on
    for k in range(8):
        u[k] = cmd[k]
    if pp[P_ESC_PERIOD] > 0.0 or pp[P_ESC_STEPS] > 0.0 or pp[P_VOLTAGE_LIMIT] > 0.0:
        esc_output(dt, cmd, af, pp, ext, ws, u)
    if pp[P_MOTOR_TAU] <= 0.0:
        for i in range(4):
            s[12 + i] = min(max(u[i], af[OMEGA_MIN]), af[OMEGA_MAX])
    x0, y0, yaw0 = s[0], s[1], s[8]
    # The four slopes at ws[_W_LEN + j n], then the stage's state and d(t): one call site of
    # derivatives (inlined once, not four times; by offset, not through views).
    tmp = ws[_W_LEN + 4 * n:_W_LEN + 5 * n]
    dist = ws[_W_LEN + 5 * n:_W_LEN + 5 * n + 6]
    for j in range(4):
        if j == 0:
            tmp[:] = s
            disturbance_at(t, terms, dist)
        else:
            h, prev = (dt if j == 3 else 0.5 * dt), _W_LEN + (j - 1) * n
            for k in range(n):
                tmp[k] = s[k] + h * ws[prev + k]
            if j == 1:
                disturbance_at(t + 0.5 * dt, terms, dist)
            elif j == 3:
                disturbance_at(t + dt, terms, dist)
        derivatives(tmp, u, dist, ext, af, pp, ws, ws[_W_LEN + j * n:_W_LEN + (j + 1) * n])
    k1, k2, k3, k4 = _W_LEN, _W_LEN + n, _W_LEN + 2 * n, _W_LEN + 3 * n
    for k in range(n):
        s[k] += dt / 6.0 * (ws[k1 + k] + 2.0 * ws[k2 + k] + 2.0 * ws[k3 + k] + ws[k4 + k])

    if _diverged(s):
        return STATUS_DIVERGED
    # Servo hard stops: an arm that reaches one stops dead.
    stopped = False
    for i in range(4):
        ws[_W_RATES + i] = s[20 + i]
        if s[16 + i] < SIGMA_MIN:
            s[16 + i] = SIGMA_MIN
            stopped = stopped or s[20 + i] < 0.0
            s[20 + i] = max(s[20 + i], 0.0)
        elif s[16 + i] > SIGMA_MAX:
            s[16 + i] = SIGMA_MAX
            stopped = stopped or s[20 + i] > 0.0
            s[20 + i] = min(s[20 + i], 0.0)
    if stopped and pp[P_ARM_MOMENTUM] > 0.0:
        # The stop's impulse hands the momentum the arms lose to the body: J dOmega = dh.
        _frame(s, 16, af, ws, 0)
        cog, rates = ws[_W_COG:_W_J], ws[_W_RATES:_W_RATES + 4]
        impulse, h_after = ws[_W_IMPULSE:_W_H], ws[_W_HD:_W_RATES]
        arm_momentum(s[16:20], rates, rates, af, cog, impulse, h_after)
        arm_momentum(s[16:20], s[20:24], rates, af, cog, h_after, ws[_W_H:_W_HD])
        dw = _solve3(ws, _W_J, impulse[0] - h_after[0], impulse[1] - h_after[1],
                     impulse[2] - h_after[2])
        s[9], s[10], s[11] = s[9] + dw[0], s[10] + dw[1], s[11] + dw[2]
    # Ground: no passing through; resting when the thrust cannot lift the vehicle.
    if s[2] > 0.0:
        return STATUS_FLYING
    tilt = math.acos(min(1.0, math.cos(s[6]) * math.cos(s[7])))
    if s[5] < -CRASH_SPEED or tilt > CRASH_TILT:
        return STATUS_CRASHED
    s[2] = 0.0
    if s[5] < 0.0:
        s[5] = 0.0
    if ws[_W_LEN + 3 * n + 5] <= 0.0:  # k4's vz': the thrust cannot lift it: it rests,
        # held by static friction
        s[0], s[1], s[8] = x0, y0, yaw0
        s[3] = s[4] = s[5] = 0.0
        s[6] = s[7] = 0.0
        s[9] = s[10] = s[11] = 0.0
        return STATUS_GROUND
    return STATUS_FLYING


_QUANTITIES = (("x", "m"), ("y", "m"), ("z", "m"), ("vx", "m/s"), ("vy", "m/s"), ("vz", "m/s"),
               ("roll", "rad"), ("pitch", "rad"), ("yaw", "rad"), ("p", "rad/s"),
               ("q", "rad/s"), ("r", "rad/s"),
               *((f"rotor {i} speed", "rad/s") for i in range(1, 5)),
               *((f"arm {i} angle", "rad") for i in range(1, 5)),
               *((f"arm {i} rate", "rad/s") for i in range(1, 5)))


#: Where to look first for the cause: the actuators (a command reaches them directly), then
#: the derivatives before what integrates them.
_CAUSE_ORDER = (*range(12, 16), *range(20, 24), *range(16, 20), 9, 10, 11, 3, 4, 5, 6, 7, 8,
                0, 1, 2)


def numerical_failure(before: np.ndarray, s: np.ndarray, t_s: float) -> str:
    """What made the step from ``before`` to ``s`` a numerical failure at ``t_s``: the
    quantity and its value (short: it travels in a 64-character event record)."""
    speed = math.sqrt(s[3] ** 2 + s[4] ** 2 + s[5] ** 2)
    rate = math.sqrt(s[9] ** 2 + s[10] ** 2 + s[11] ** 2)
    bad = [k for state in (before, s) for k in _CAUSE_ORDER if not math.isfinite(state[k])]
    if bad:
        k = bad[0]
        name, unit = _QUANTITIES[k]
        value = before[k] if not math.isfinite(before[k]) else s[k]
        what = f"{name} = {value} {unit}"
    elif speed > SPEED_LIMIT:
        what = f"|v| = {speed:.3g} > {SPEED_LIMIT:g} m/s"
    else:
        what = f"|omega| = {rate:.3g} > {RATE_LIMIT:g} rad/s"
    return f"Numerical failure t={t_s:.3f} s: {what}"


class Plant:
    """The true vehicle. ``state`` follows the autopilot.io layout."""

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config = config or SimConfig()
        self.af = config.airframe.packed()
        act, fid = config.actuators, config.fidelity
        self.pp = np.zeros(P_LEN)
        self.pp[P_MOTOR_TAU] = act.motor_tau
        self.pp[P_SERVO_K], self.pp[P_SERVO_TAU] = act.servo_gain, act.servo_tau
        self.pp[P_SERVO_V] = act.servo_v_max
        self.pp[P_MOTOR_TAU_DOWN] = act.motor_tau_down
        self.pp[P_ESC_PERIOD] = 1.0 / act.esc_rate if act.esc_rate > 0.0 else 0.0
        self.pp[P_ESC_STEPS] = act.esc_steps
        self.pp[P_VOLTAGE_LIMIT] = act.voltage_limit
        #: The pack that feeds the rotors (and the battery monitor, ``sitl.sensors``).
        self.battery = Battery()
        self.pp[P_JDOT] = fid.inertia_rate
        self.pp[P_ARM_MOMENTUM] = fid.arm_momentum
        self.pp[P_ROTOR_REACTION] = fid.rotor_reaction
        self.pp[P_QUAD_FRICTION] = fid.quadratic_friction
        rng = np.random.default_rng(config.seed)
        d1, d2 = disturbance_terms(config.d1, rng), disturbance_terms(config.d2, rng)
        self._terms = np.zeros((3, 6, max(d1.shape[2], d2.shape[2])))
        self._terms[:, 0:3, : d1.shape[2]] = d1
        self._terms[:, 3:6, : d2.shape[2]] = d2
        #: The disturbance clock: d(t - origin); the loop restarts it at the first arming.
        self.disturbance_origin_us = 0
        self.disturbance_restarted = False
        self._ws = np.zeros(RK4_WS_LEN)
        #: The world's inputs over the next step (EXT_*): still air, a full pack.
        self.ext = np.zeros(EXT_LEN)
        self.ext[EXT_SUPPLY] = 1.0
        self.battery_changed()
        #: The air: still in the paper world (inactive: never sampled, ext stays 0).
        self.wind = WindModel(config.wind, config.seed)
        self.state = np.zeros(STATE_LEN)
        self.status = STATUS_FLYING
        self.crash_reason = ""
        #: The numerical failure that wrecked the vehicle ("" if none): quantity, value, time.
        self.failure = ""
        self.reset()

    def reset(self) -> None:
        """Back to the configured initial state: at rest on the ground, or flying if the
        initial position is above it (rotors then start at their hover speeds)."""
        ini = self.config.initial
        self._ws[_WS_ESC_HELD:] = 0.0  # the ESC updates at the first step
        self._ws[_F_OF] = self._ws[_W_J2 + _F_OF] = 0.0  # the frames: evaluated at the first step
        s = self.state
        s[:] = 0.0
        s[0:3] = ini.position
        s[3:6] = ini.velocity
        s[8] = ini.yaw
        s[16:20] = CONFIG_BY_NAME[ini.configuration].sigma
        if ini.position[2] > 0.0:
            w2 = np.zeros(4)
            hover_speeds(s[16:20].copy(), self.af, w2)
            s[12:16] = np.sqrt(np.maximum(w2, 0.0))
            self.status = STATUS_FLYING
        else:
            self.status = STATUS_GROUND
        self.crash_reason = self.failure = ""

    @property
    def on_ground(self) -> bool:
        return self.status == STATUS_GROUND

    @property
    def crashed(self) -> bool:
        return self.status == STATUS_CRASHED

    def step(self, t_us: int, dt_us: int, cmd: np.ndarray) -> int:
        """Advance by ``dt_us`` from time ``t_us`` under ``cmd``; a crashed plant stays put."""
        if self.status == STATUS_CRASHED:
            return self.status
        if self.wind.active or self.wind.velocity_set:
            self.wind.update(t_us, self.ext)
        status = rk4_step((t_us - self.disturbance_origin_us) * 1e-6, dt_us * 1e-6, self.state,
                          cmd, self.af, self.pp, self._terms, self.ext, self._ws)
        return self.settle(t_us, dt_us, status)

    def battery_changed(self) -> None:
        """The battery drained (at its monitor's samples, ``sitl.sensors``): with
        actuators.voltage_limit the rotors' speed cap follows its voltage until the next."""
        if self.pp[P_VOLTAGE_LIMIT] > 0.0:
            self.ext[EXT_SUPPLY] = self.battery.voltage / self.battery.full_voltage

    def per_tick_inputs(self) -> list[str]:
        """What ``step`` computes in Python for the kernel each tick, in words (empty in the
        paper world): a compiled driver that steps the kernel alone cannot fly these."""
        inputs = []
        if self.pp[P_VOLTAGE_LIMIT] > 0.0:
            # the battery drains at its monitor's samples, which the compiled driver hands
            # over only after its batch: the cap would lag by up to a batch
            inputs.append("the supply voltage follows the battery")
        if self.wind.active:
            inputs.append("the wind model moves the air")
        return inputs

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """What ``rk4_step`` is given besides the time, the step and the commands, in its
        order (state, airframe, settings, disturbance terms, the world's inputs, workspace):
        a compiled driver that runs many steps in one call (``sitl.flight_kernel``)."""
        return self.state, self.af, self.pp, self._terms, self.ext, self._ws

    def settle(self, t_us: int, dt_us: int, status: int) -> int:
        """Take the STATUS_* of the ``rk4_step`` from ``t_us`` over ``dt_us``: a divergence or
        a crash becomes the wreck and its reason; returns the plant's status."""
        if status == STATUS_DIVERGED:
            self.failure = numerical_failure(self._ws[_WS_BEFORE:_WS_CMD], self.state,
                                             (t_us + dt_us) * 1e-6)
            self.crash_reason = self.failure
            self._wreck(self._ws[_WS_BEFORE:_WS_CMD])
            status = STATUS_CRASHED
        elif status == STATUS_CRASHED:
            s = self.state
            self.crash_reason = (
                f"hit the ground at {-s[5]:.1f} m/s, tilt "
                f"{math.degrees(math.acos(min(1.0, math.cos(s[6]) * math.cos(s[7])))):.0f} deg"
            )
            self._wreck(s)
        self.status = status
        return status

    def _wreck(self, last: np.ndarray) -> None:
        """The crashed vehicle at rest on the ground where ``last`` (the last state, or the
        last finite one) put it: no speed, no rates, rotors stopped, arms where they were."""
        s = self.state
        pose = np.where(np.isfinite(last), last, 0.0)
        s[:] = 0.0
        s[0:2] = pose[0:2]
        s[6:9] = np.remainder(pose[6:9] + math.pi, 2.0 * math.pi) - math.pi
        s[16:20] = np.clip(pose[16:20], SIGMA_MIN, SIGMA_MAX)

    def restart_disturbances(self, t_us: int) -> None:
        """Restart the disturbance clock at ``t_us``, once: the loop does it when the vehicle
        first arms, so that a flight feels the same d(t) whenever it starts (an offline run
        arms at t = 0, a SITL flight after its boot, upload and checks)."""
        if not self.disturbance_restarted:
            self.disturbance_origin_us = t_us
            self.disturbance_restarted = True

    def disturbance(self, t_us: int) -> np.ndarray:
        """[d1, d2] at ``t_us`` (for logging and tests)."""
        out = np.zeros(6)
        disturbance_at((t_us - self.disturbance_origin_us) * 1e-6, self._terms, out)
        return out
