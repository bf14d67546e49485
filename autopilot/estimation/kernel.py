"""The compiled error-state EKF: strapdown, covariance prediction, sequential scalar fusion.

Nominal state (``X_*``, world ENU, body FLU as ``autopilot.io``): position, velocity, the
body-to-world quaternion (w, x, y, z), gyro bias [rad/s], accelerometer bias [m/s^2]. Error
state (``E_*``, 15): position, velocity, attitude error in the body frame (q_true = q * exp(dth)),
gyro bias, accelerometer bias. Error dynamics (Sola, "Quaternion kinematics for the error-state
Kalman filter", 2017, eqs. 237 and 269, local attitude error):

    dp' = dv,  dv' = -R [f - ba]x dth - R dba,  dth' = -[w - bg]x dth - dbg,  dbg' = 0,  dba' = 0

The nominal state follows every IMU sample (1 kHz); the covariance follows at the period of
EKF2_PREDICT_US on the accumulated delta angle and velocity, with PX4's noise forms
(``ekf2/EKF/covariance.cpp``: variance (sigma dt)^2 per prediction, for the sensor noises and
the bias random walks). Measurements are fused as scalars one after the other into an error
vector that is injected at the end of the batch.

Latency: each tick's nominal position, velocity and attitude go into a ring of HIST_LEN ticks;
a delayed measurement is compared with the state of its own time, and its correction is applied
to the present state and to the whole ring (the covariance used is the present one: the
approximation of a state-history filter without re-prediction; PX4 instead runs its filter on
a delayed horizon and predicts the output forward, ``ekf2/EKF/output_predictor.cpp``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.io import SIGMA, SIGMA_RATE
from autopilot.io import STATE_LEN as OUT_LEN  # the output: the state the controllers fly on

X_P, X_V, X_Q, X_BG, X_BA, X_LEN = 0, 3, 6, 10, 13, 16
E_P, E_V, E_TH, E_BG, E_BA, E_LEN = 0, 3, 6, 9, 12, 15
#: History ring: 256 ticks of 1 ms cover EKF2_DELAY_MAX (200 ms).
HIST_LEN = 256
H_P, H_V, H_Q, H_W = 0, 3, 6, 10  # columns of a history row: p, v, q
# Accumulator: delta angle, delta velocity (body, bias-corrected), seconds accumulated.
A_DANG, A_DVEL, A_DT, A_LEN = 0, 3, 6, 7
# Noise vector: the EKF2_* standard deviations the prediction uses.
N_GYR, N_ACC, N_GYR_B, N_ACC_B, N_PREDICT_S, N_GRAVITY, N_LEN = 0, 1, 2, 3, 4, 5, 6
# Meta: head of the history ring, entries in it.
M_HEAD, M_COUNT, M_LEN = 0, 1, 2
#: Smallest variance a fusion may leave on the diagonal (keeps P positive).
VAR_MIN = 1e-12
# The filter's block: everything it keeps in one float64 array, so that a compiled call takes
# one argument for it (unboxing costs about a microsecond per argument): nominal state,
# covariance, error estimate, accumulator, noise settings, meta (head and count of the
# history), output, history rows and their times [us].
B_X, B_P, B_DX, B_ACC = 0, X_LEN, X_LEN + E_LEN * E_LEN, X_LEN + E_LEN * E_LEN + E_LEN
B_NOISE = B_ACC + A_LEN
B_META = B_NOISE + N_LEN
B_OUT = B_META + M_LEN
B_HIST = B_OUT + OUT_LEN
B_HIST_T = B_HIST + HIST_LEN * H_W
B_LEN = B_HIST_T + HIST_LEN


@njit(cache=True)
def quat_to_rot(q: np.ndarray, r: np.ndarray) -> None:
    w, x, y, z = q[0], q[1], q[2], q[3]
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True)
def quat_rotate_local(q: np.ndarray, ax: float, ay: float, az: float) -> None:
    """q <- q * exp(a / 2) for the rotation vector a (body frame), normalised."""
    angle = math.sqrt(ax * ax + ay * ay + az * az)
    if angle > 1e-12:
        s = math.sin(0.5 * angle) / angle
        dw, dx, dy, dz = math.cos(0.5 * angle), ax * s, ay * s, az * s
    else:
        dw, dx, dy, dz = 1.0, 0.5 * ax, 0.5 * ay, 0.5 * az
    w, x, y, z = q[0], q[1], q[2], q[3]
    nw = w * dw - x * dx - y * dy - z * dz
    nx = w * dx + x * dw + y * dz - z * dy
    ny = w * dy - x * dz + y * dw + z * dx
    nz = w * dz + x * dy - y * dx + z * dw
    n = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    q[0], q[1], q[2], q[3] = nw / n, nx / n, ny / n, nz / n


@njit(cache=True)
def quat_from_euler(roll: float, pitch: float, yaw: float, q: np.ndarray) -> None:
    """ZYX Euler angles (R = Rz Ry Rx) to the body-to-world quaternion."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy


@njit(cache=True)
def imu_step(t_us: int, dt: float, gyro: np.ndarray, accel: np.ndarray, x: np.ndarray,
             P: np.ndarray, acc: np.ndarray, noise: np.ndarray, hist: np.ndarray,
             hist_t: np.ndarray, meta: np.ndarray) -> bool:
    """One IMU sample: strapdown integration of the nominal state, the covariance prediction
    when EKF2_PREDICT_US has accumulated (returns True then), the history ring."""
    r = np.empty((3, 3))
    quat_to_rot(x[X_Q:X_BG], r)
    wx, wy, wz = gyro[0] - x[X_BG], gyro[1] - x[X_BG + 1], gyro[2] - x[X_BG + 2]
    fx, fy, fz = accel[0] - x[X_BA], accel[1] - x[X_BA + 1], accel[2] - x[X_BA + 2]
    g = noise[N_GRAVITY]
    for i in range(3):
        a = r[i, 0] * fx + r[i, 1] * fy + r[i, 2] * fz - (g if i == 2 else 0.0)
        x[X_P + i] += x[X_V + i] * dt + 0.5 * a * dt * dt
        x[X_V + i] += a * dt
    quat_rotate_local(x[X_Q:X_BG], wx * dt, wy * dt, wz * dt)
    acc[A_DANG] += wx * dt
    acc[A_DANG + 1] += wy * dt
    acc[A_DANG + 2] += wz * dt
    acc[A_DVEL] += fx * dt
    acc[A_DVEL + 1] += fy * dt
    acc[A_DVEL + 2] += fz * dt
    acc[A_DT] += dt
    predicted = False
    if acc[A_DT] >= noise[N_PREDICT_S] - 1e-9:
        predict_covariance(x, P, acc, noise)
        predicted = True
    head = (int(meta[M_HEAD]) + 1) % HIST_LEN
    meta[M_HEAD] = head
    if meta[M_COUNT] < HIST_LEN:
        meta[M_COUNT] += 1
    for i in range(H_W):
        hist[head, i] = x[i]
    hist_t[head] = t_us
    return predicted


@njit(cache=True)
def predict_covariance(x: np.ndarray, P: np.ndarray, acc: np.ndarray,
                       noise: np.ndarray) -> None:
    """P <- F P F^T + Q over the accumulated interval; clears the accumulator."""
    T = acc[A_DT]
    r = np.empty((3, 3))
    quat_to_rot(x[X_Q:X_BG], r)
    F = np.eye(E_LEN)
    dax, day, daz = acc[A_DANG], acc[A_DANG + 1], acc[A_DANG + 2]
    dvx, dvy, dvz = acc[A_DVEL], acc[A_DVEL + 1], acc[A_DVEL + 2]
    for i in range(3):
        F[E_P + i, E_V + i] = T
        F[E_TH + i, E_BG + i] = -T
        for j in range(3):
            F[E_V + i, E_BA + j] = -r[i, j] * T
    # -R [dv]x and I - [dang]x (first order; dang is a few mrad per prediction)
    sk = np.array([[0.0, -dvz, dvy], [dvz, 0.0, -dvx], [-dvy, dvx, 0.0]])
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += r[i, k] * sk[k, j]
            F[E_V + i, E_TH + j] = -s
    F[E_TH, E_TH + 1], F[E_TH, E_TH + 2] = daz, -day
    F[E_TH + 1, E_TH], F[E_TH + 1, E_TH + 2] = -daz, dax
    F[E_TH + 2, E_TH], F[E_TH + 2, E_TH + 1] = day, -dax
    P[:, :] = F @ P @ F.T
    qa, qg = (noise[N_ACC] * T) ** 2, (noise[N_GYR] * T) ** 2
    qbg, qba = (noise[N_GYR_B] * T) ** 2, (noise[N_ACC_B] * T) ** 2
    for i in range(3):
        P[E_V + i, E_V + i] += qa
        P[E_TH + i, E_TH + i] += qg
        P[E_BG + i, E_BG + i] += qbg
        P[E_BA + i, E_BA + i] += qba
    for i in range(E_LEN):
        for j in range(i + 1, E_LEN):
            m = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = m
            P[j, i] = m
    for i in range(A_LEN):
        acc[i] = 0.0


@njit(cache=True)
def history_row(t_meas_us: int, hist: np.ndarray, hist_t: np.ndarray, meta: np.ndarray) -> int:
    """Row of the history ring at or just before ``t_meas_us`` (the oldest if older)."""
    head, count = int(meta[M_HEAD]), int(meta[M_COUNT])
    row = head
    for k in range(count):
        row = (head - k) % HIST_LEN
        if hist_t[row] <= t_meas_us:
            return row
    return row


@njit(cache=True)
def fuse_scalar(P: np.ndarray, dx: np.ndarray, h: np.ndarray, innov: float, var: float,
                gate: float) -> float:
    """One scalar measurement with innovation ``innov`` (measured minus predicted by the
    nominal state) and row ``h``: its test ratio innov^2 / (gate^2 S) (PX4's form); fused
    into ``dx`` and ``P`` only when the ratio is at most 1."""
    ph = P @ h
    s = var
    resid = innov
    for i in range(E_LEN):
        s += h[i] * ph[i]
        resid -= h[i] * dx[i]
    ratio = resid * resid / (gate * gate * s)
    if ratio > 1.0:
        return ratio
    for i in range(E_LEN):
        k = ph[i] / s
        dx[i] += k * resid
        for j in range(E_LEN):
            P[i, j] -= k * ph[j]
    for i in range(E_LEN):
        if P[i, i] < VAR_MIN:
            P[i, i] = VAR_MIN
    return ratio


@njit(cache=True)
def fuse_vector(t_meas_us: int, first: int, z: np.ndarray, var: np.ndarray, use: np.ndarray,
                gate: float, x: np.ndarray, P: np.ndarray, dx: np.ndarray, hist: np.ndarray,
                hist_t: np.ndarray, meta: np.ndarray, ratios: np.ndarray) -> None:
    """Position (``first`` = E_P) or velocity (E_V) components measured at ``t_meas_us``,
    those with ``use`` set, against the history's state of that time; the test ratio of
    each component into ``ratios`` (0 when not used). Horizontal components are accepted or
    rejected together, as PX4 does."""
    row = history_row(t_meas_us, hist, hist_t, meta)
    h = np.zeros(E_LEN)
    innov = np.empty(3)
    s = np.empty(3)
    for i in range(3):
        innov[i] = z[i] - hist[row, first + i]
        s[i] = P[first + i, first + i] + var[i]
    horizontal_ok = True
    for i in range(2):
        ratios[i] = innov[i] * innov[i] / (gate * gate * s[i]) if use[i] else 0.0
        if ratios[i] > 1.0:
            horizontal_ok = False
    ratios[2] = 0.0
    for i in range(3):
        if not use[i] or (i < 2 and not horizontal_ok):
            continue
        h[:] = 0.0
        h[first + i] = 1.0
        r = fuse_scalar(P, dx, h, innov[i], var[i], gate)
        if i == 2:
            ratios[2] = r


@njit(cache=True)
def yaw_row(r: np.ndarray, h: np.ndarray) -> float:
    """Yaw of R (ZYX) and its derivative with respect to the body attitude error into ``h``:
    yaw = atan2(R10, R00) and d(R e0) = R [0, dth_z, -dth_y]."""
    h[:] = 0.0
    n = r[0, 0] * r[0, 0] + r[1, 0] * r[1, 0]
    h[E_TH + 1] = (r[1, 0] * r[0, 2] - r[0, 0] * r[1, 2]) / n
    h[E_TH + 2] = (r[0, 0] * r[1, 1] - r[1, 0] * r[0, 1]) / n
    return math.atan2(r[1, 0], r[0, 0])


@njit(cache=True)
def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def fuse_yaw(t_meas_us: int, yaw: float, var: float, gate: float, x: np.ndarray,
             P: np.ndarray, dx: np.ndarray, hist: np.ndarray, hist_t: np.ndarray,
             meta: np.ndarray) -> float:
    """A yaw measurement (ENU, rad) of time ``t_meas_us``; returns its test ratio."""
    row = history_row(t_meas_us, hist, hist_t, meta)
    r = np.empty((3, 3))
    quat_to_rot(hist[row, H_Q:H_W], r)
    h = np.empty(E_LEN)
    predicted = yaw_row(r, h)
    return fuse_scalar(P, dx, h, wrap(yaw - predicted), var, gate)


@njit(cache=True)
def mag_yaw(mag: np.ndarray, x: np.ndarray, declination: float) -> float:
    """Heading from the body field with the estimated tilt taken out: the horizontal field
    points at world angle pi/2 - declination (ENU, from east), seen from the body at
    that angle minus yaw."""
    r = np.empty((3, 3))
    quat_to_rot(x[X_Q:X_BG], r)
    yaw = math.atan2(r[1, 0], r[0, 0])
    cy, sy = math.cos(yaw), math.sin(yaw)
    # Rz(yaw)^T R m_body: the field in the yaw-free (heading) frame
    wx = r[0, 0] * mag[0] + r[0, 1] * mag[1] + r[0, 2] * mag[2]
    wy = r[1, 0] * mag[0] + r[1, 1] * mag[1] + r[1, 2] * mag[2]
    hx, hy = cy * wx + sy * wy, -sy * wx + cy * wy
    return wrap(0.5 * math.pi - declination - math.atan2(hy, hx))


@njit(cache=True)
def inject(x: np.ndarray, dx: np.ndarray, hist: np.ndarray, meta: np.ndarray) -> None:
    """Apply the error estimate to the nominal state and to the history ring; clear it."""
    for i in range(3):
        x[X_P + i] += dx[E_P + i]
        x[X_V + i] += dx[E_V + i]
        x[X_BG + i] += dx[E_BG + i]
        x[X_BA + i] += dx[E_BA + i]
    quat_rotate_local(x[X_Q:X_BG], dx[E_TH], dx[E_TH + 1], dx[E_TH + 2])
    head, count = int(meta[M_HEAD]), int(meta[M_COUNT])
    for k in range(count):
        row = (head - k) % HIST_LEN
        for i in range(3):
            hist[row, H_P + i] += dx[E_P + i]
            hist[row, H_V + i] += dx[E_V + i]
        quat_rotate_local(hist[row, H_Q:H_W], dx[E_TH], dx[E_TH + 1], dx[E_TH + 2])
    dx[:] = 0.0


_SIGMA0, _SIGMA_RATE0 = SIGMA.start, SIGMA_RATE.start


@njit(cache=True)
def arm_output(out: np.ndarray, arms: np.ndarray, dt: float, alpha: float) -> None:
    """The arm angles of the potentiometers into ``out`` and their rates, the difference since
    the last reading (``dt`` before; none when dt <= 0) low-passed with ``alpha``."""
    for i in range(4):
        if dt > 0.0:
            rate = out[_SIGMA_RATE0 + i]
            out[_SIGMA_RATE0 + i] = rate + alpha * ((arms[i] - out[_SIGMA0 + i]) / dt - rate)
        out[_SIGMA0 + i] = arms[i]


@njit(cache=True)
def write_output(x: np.ndarray, gyro: np.ndarray, alpha: float, out: np.ndarray) -> None:
    """Position, velocity, ZYX Euler angles and the bias-corrected body rates, first-order
    low-passed with ``alpha`` (state layout, autopilot.io)."""
    r = np.empty((3, 3))
    quat_to_rot(x[X_Q:X_BG], r)
    for i in range(3):
        out[i] = x[X_P + i]
        out[3 + i] = x[X_V + i]
        out[9 + i] += alpha * (gyro[i] - x[X_BG + i] - out[9 + i])
    out[6] = math.atan2(r[2, 1], r[2, 2])
    out[7] = -math.asin(min(1.0, max(-1.0, r[2, 0])))
    out[8] = math.atan2(r[1, 0], r[0, 0])


# -- the entry points: one block argument ---------------------------------------------------


@njit(cache=True)
def _parts(b: np.ndarray):  # noqa: ANN202 (a tuple of views)
    return (b[B_X:B_P], b[B_P:B_DX].reshape((E_LEN, E_LEN)), b[B_DX:B_ACC], b[B_ACC:B_NOISE],
            b[B_NOISE:B_META], b[B_META:B_OUT], b[B_OUT:B_HIST],
            b[B_HIST:B_HIST_T].reshape((HIST_LEN, H_W)), b[B_HIST_T:B_LEN])


@njit(cache=True)
def tick(b: np.ndarray, imu: np.ndarray, t_us: int, dt: float, alpha: float) -> None:
    """One IMU sample (gyro, accel: autopilot.io IMU layout) and the output."""
    x, P, _, acc, noise, meta, out, hist, hist_t = _parts(b)
    imu_step(t_us, dt, imu[0:3], imu[3:6], x, P, acc, noise, hist, hist_t, meta)
    write_output(x, imu[0:3], alpha, out)


@njit(cache=True)
def fuse_vector_block(b: np.ndarray, t_meas_us: int, first: int, zvu: np.ndarray, gate: float,
                      ratios: np.ndarray) -> None:
    """``fuse_vector`` of measurement z, variance and use flags (``zvu``, 3 each), injected."""
    x, P, dx, _, _, meta, _, hist, hist_t = _parts(b)
    fuse_vector(t_meas_us, first, zvu[0:3], zvu[3:6], zvu[6:9] != 0.0, gate, x, P, dx, hist,
                hist_t, meta, ratios)
    inject(x, dx, hist, meta)


@njit(cache=True)
def fuse_yaw_block(b: np.ndarray, t_meas_us: int, yaw: float, var: float,
                   gate: float) -> float:
    """``fuse_yaw``, injected; returns the test ratio."""
    x, P, dx, _, _, meta, _, hist, hist_t = _parts(b)
    ratio = fuse_yaw(t_meas_us, yaw, var, gate, x, P, dx, hist, hist_t, meta)
    inject(x, dx, hist, meta)
    return ratio
