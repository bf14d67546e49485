"""PX4's multicopter cascade as a controller of this vehicle: position P -> velocity PID ->
attitude P on the quaternion error (tilt first) -> body-rate PID. The worked example of a
controller in one file: its name, its parameters (PX4's names and defaults), its compiled tick.

The structure and the defaults are PX4's (files of the PX4-Autopilot repository):

- position and velocity: ``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``
  (``_positionControl``, ``_velocityControl``, ``_accelerationControl``) with
  ``ControlMath.cpp`` (``limitTilt``, ``bodyzToAttitude``); defaults from
  ``multicopter_position_control_gain_params.yaml``, ``..._limits_params.yaml`` and
  ``multicopter_position_control_params.yaml``. v_sp = v_ref + K_p (p_ref - p);
  a_sp = a_ref + K_vp e_v + int(K_vi e_v) - K_vd dv/dt (the derivative on the measured,
  low-passed acceleration); the tilt from (a_x, a_y, g), limited; the collective thrust
  m (g + a_z) / cos(tilt); vertical thrust first with a horizontal margin, vertical
  anti-windup by freezing, horizontal tracking anti-windup with gain 2 / K_vp; the vertical
  integral limited to g.
- attitude: ``src/modules/mc_att_control/AttitudeControl/AttitudeControl.cpp`` (Brescianini,
  Hehn and D'Andrea, 2013): the reduced (tilt) error first, the yaw error scaled by
  MC_YAW_WEIGHT (and MC_YAW_P divided by it), w_sp = K 2 sign(q_e,w) q_e,xyz plus the yaw
  rate feed-forward, limited to MC_*RATE_MAX; defaults from ``mc_att_control_params.c``.
  (A recent version adds a reference model in front, MC_REF_W_N; not here.)
- rates: ``src/lib/rate_control/rate_control.cpp`` with ``mc_rate_control_params.yaml``:
  tau = K (P e + I int(e) - D dw/dt) + FF w_sp, the integral shrunk at large errors (400 deg/s)
  and limited, not integrated on the ground; D on the angular acceleration low-passed at
  IMU_DGYRO_CUTOFF (PX4: a second-order Butterworth; here first order), the yaw torque
  low-passed at MC_YAW_TQ_CUTOFF.

Adapted to this airframe:

- Thrust in newtons: PX4's "hover thrust produces g" is the believed mass times g, so the
  collective thrust is m (g + a_z) / cos(tilt); MPC_THR_MIN/MAX and MPC_THR_XY_MARG are
  shares of the four rotors' full thrust, 4 b w_max^2.
- Torque: PX4's rate loop outputs normalised torque, which its control allocator turns into
  rotor commands through the normalised pseudo-inverse of the effectiveness matrix
  (``ControlAllocationPseudoInverse.cpp``: the roll/pitch columns scaled to an RMS of
  1/sqrt(2) per rotor, the yaw column to a largest entry of 1). Applied to this airframe in
  its X configuration, a unit of normalised torque is 3.93 N m in roll and pitch and 0.32 N m
  in yaw, an angular acceleration alpha = 328, 328, 13.6 rad/s^2 with J(X). PX4's gains are
  tuned for fixed dynamics, so the torque asked is U_2..4 = J(sigma) (alpha o tau): the
  believed inertia at the measured arm angles, the one the autopilot evaluates every tick,
  times the angular acceleration a unit gives in X. Each configuration then has the rate loop
  PX4 tuned for (the same w' per unit), from X (J_xx 0.012 kg m^2) to H (0.0011). Scaling by
  each configuration's own torque authority instead would multiply the loop gain by
  authority / J, which differs by a factor of five between T's roll and H's roll; where a
  configuration lacks the authority the mixer saturates (yaw first) as for any controller.
- Velocity limits are the flight modes' (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN in their own
  table): their references respect them, so the position loop does not repeat them. The rate
  integral does not hear the mixer's saturation (PX4 does, per axis and sign).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.airframe import (
    B_THRUST,
    GRAVITY,
    OMEGA_MAX,
    allocation_matrix,
    mass_properties,
    total_mass,
)
from autopilot.controllers.base import D_ATT, D_CORR, D_INT, D_LEN, D_RAW, D_UX, D_UY, Controller
from autopilot.controllers.registry import register
from autopilot.onboard import begin, believed_inertia, finish
from autopilot.params import ParamSpec, ParamTable
from autopilot.wire import CONFIG_BY_NAME


def _layout(*sizes: int) -> list[int]:
    offsets, at = [], 0
    for n in sizes:
        offsets.append(at)
        at += n
    return [*offsets, at]


# The block: settings (from the parameters, in SI units), state, diagnostics.
(K_POS, K_VP, K_VI, K_VD, VELD_LP, TILT, THR_MIN, THR_MAX, THR_MARG, K_ATT, YAW_W, RATE_MAX,
 R_P, R_I, R_D, R_FF, R_LIM, DGYRO_LP, YAW_LP, ALPHA,
 VEL_INT, VEL_PREV, VEL_DOT, RATE_INT, RATE_PREV, RATE_DOT, YAW_TQ, INIT,
 DIAG, B_LEN) = _layout(3, 3, 3, 3, 1, 1, 1, 1, 1, 3, 1, 3, 3, 3, 3, 3, 3, 1, 1, 3,
                        3, 3, 3, 3, 3, 3, 1, 1, D_LEN)
_STATE = VEL_INT  # from here to DIAG: what reset() clears

#: Rate error at which PX4 starts shrinking the rate integral's gain (rate_control.cpp).
I_FACTOR_RATE = math.radians(400.0)


@njit(cache=True, inline="always")
def _lowpass_gain(cutoff_hz: float, dt: float) -> float:
    """Gain k of y += k (x - y), a first-order low-pass at ``cutoff_hz`` (0: no filter)."""
    if cutoff_hz <= 0.0:
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (dt + rc)


# Small vectors and quaternions (w, x, y, z) are tuples of floats: numba keeps them in
# registers, where arrays would cost a heap allocation each, every tick.


@njit(cache=True, inline="always")
def _qmul(a: tuple, b: tuple) -> tuple:
    """Hamilton product a b."""
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@njit(cache=True, inline="always")
def _conj(q: tuple) -> tuple:
    return (q[0], -q[1], -q[2], -q[3])


@njit(cache=True, inline="always")
def _canonical(q: tuple) -> tuple:
    """q or -q, whichever has w >= 0 (the same rotation, the shorter way)."""
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


@njit(cache=True, inline="always")
def _cross(a: tuple, b: tuple) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _unit(v: tuple) -> tuple:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n)


@njit(cache=True)
def _quat_of_axes(bx: tuple, by: tuple, bz: tuple) -> tuple:
    """Unit quaternion of the rotation whose columns are the body axes bx, by, bz in the world
    (Shepperd's method; w >= 0)."""
    r00, r11, r22 = bx[0], by[1], bz[2]
    tr = r00 + r11 + r22
    if tr > 0.0:
        t = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * t, (by[2] - bz[1]) / t, (bz[0] - bx[2]) / t, (bx[1] - by[0]) / t)
    elif r00 > r11 and r00 > r22:
        t = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((by[2] - bz[1]) / t, 0.25 * t, (by[0] + bx[1]) / t, (bz[0] + bx[2]) / t)
    elif r11 > r22:
        t = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((bz[0] - bx[2]) / t, (by[0] + bx[1]) / t, 0.25 * t, (bz[1] + by[2]) / t)
    else:
        t = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((bx[1] - by[0]) / t, (bz[0] + bx[2]) / t, (bz[1] + by[2]) / t, 0.25 * t)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return _canonical((q[0] / n, q[1] / n, q[2] / n, q[3] / n))


@njit(cache=True)
def _rate_setpoint(x: np.ndarray, bz: tuple, psi_d: float, dpsi_d: float, blk: np.ndarray,
                   diag: np.ndarray) -> tuple:
    """The attitude loop: the desired attitude from the thrust direction ``bz`` and the yaw,
    then PX4's quaternion P law with the tilt first; returns the body-rate set point."""
    # Desired attitude (bodyzToAttitude): x axis towards the yaw, orthogonal to bz.
    bx = _cross((-math.sin(psi_d), math.cos(psi_d), 0.0), bz)
    if bz[2] < 0.0:
        bx = (-bx[0], -bx[1], -bx[2])
    bx = _unit(bx)
    by = _cross(bz, bx)
    qd = _quat_of_axes(bx, by, bz)
    diag[D_ATT] = math.atan2(by[2], bz[2])
    diag[D_ATT + 1] = -math.asin(min(max(bx[2], -1.0), 1.0))
    diag[D_ATT + 2] = math.atan2(bx[1], bx[0])

    # The vehicle's attitude R = Rz(psi) Ry(theta) Rx(phi) (the paper's eq. 9).
    cr, sr = math.cos(0.5 * x[6]), math.sin(0.5 * x[6])
    cp, sp = math.cos(0.5 * x[7]), math.sin(0.5 * x[7])
    cy, sy = math.cos(0.5 * x[8]), math.sin(0.5 * x[8])
    q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
    # the whole angles' from the half angles' (double-angle formulas: six calls fewer)
    cphi, sphi = cr * cr - sr * sr, 2.0 * sr * cr
    cth, sth = cp * cp - sp * sp, 2.0 * sp * cp
    cpsi, spsi = cy * cy - sy * sy, 2.0 * sy * cy
    # Its thrust axis in the world (R's third column) and the shortest rotation to the
    # desired one, in the world frame: the reduced attitude, the tilt alone.
    ez = (cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi, cphi * cth)
    axis = _cross(ez, bz)
    w = 1.0 + ez[0] * bz[0] + ez[1] * bz[1] + ez[2] * bz[2]
    n = math.sqrt(w * w + axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    q_red = (w / n, axis[0] / n, axis[1] / n, axis[2] / n)
    if abs(q_red[1]) > 1.0 - 1e-5 or abs(q_red[2]) > 1.0 - 1e-5:
        q_red = qd  # thrust exactly opposite: the full attitude error has no yaw part anyway
    else:
        q_red = _qmul(q_red, q)
    # The yaw left over, scaled by the yaw weight.
    q_mix = _canonical(_qmul(_conj(q_red), qd))
    yaw_w = blk[YAW_W]
    w_mix, z_mix = min(max(q_mix[0], -1.0), 1.0), min(max(q_mix[3], -1.0), 1.0)
    qd = _qmul(q_red, (math.cos(yaw_w * math.acos(w_mix)), 0.0, 0.0,
                       math.sin(yaw_w * math.asin(z_mix))))
    qe = _canonical(_qmul(_conj(q), qd))
    # The world's z axis in the body frame (R's third row) carries the yaw-rate feed-forward.
    z_body = (-sth, sphi * cth, cphi * cth)
    r0 = 2.0 * qe[1] * blk[K_ATT] + z_body[0] * dpsi_d
    r1 = 2.0 * qe[2] * blk[K_ATT + 1] + z_body[1] * dpsi_d
    r2 = 2.0 * qe[3] * blk[K_ATT + 2] + z_body[2] * dpsi_d
    lim = blk[RATE_MAX:RATE_MAX + 3]
    return (min(max(r0, -lim[0]), lim[0]), min(max(r1, -lim[1]), lim[1]),
            min(max(r2, -lim[2]), lim[2]))


@njit(cache=True, inline="always")
def _velocity_pid(i: int, x: np.ndarray, ref: np.ndarray, blk: np.ndarray) -> tuple:
    """Axis i: position P with the velocity feed-forward, then velocity PID with the
    acceleration one; returns (velocity error, acceleration set point)."""
    e_v = ref[3 + i] + blk[K_POS + i] * (ref[i] - x[i]) - x[3 + i]
    acc = ref[6 + i] + blk[K_VP + i] * e_v + blk[VEL_INT + i] - blk[K_VD + i] * blk[VEL_DOT + i]
    return e_v, acc


@njit(cache=True, inline="always")
def _rate_pid(i: int, rate_sp: float, x: np.ndarray, blk: np.ndarray, grounded: bool,
              dt: float) -> float:
    """Axis i of the rate PID (normalised torque); its integral, shrunk at large errors and
    limited, does not run on the ground."""
    e = rate_sp - x[9 + i]
    tau = (blk[R_P + i] * e + blk[RATE_INT + i] - blk[R_D + i] * blk[RATE_DOT + i]
           + blk[R_FF + i] * rate_sp)
    if not grounded:
        shrink = e / I_FACTOR_RATE
        integral = blk[RATE_INT + i] + max(0.0, 1.0 - shrink * shrink) * blk[R_I + i] * e * dt
        blk[RATE_INT + i] = min(max(integral, -blk[R_LIM + i]), blk[R_LIM + i])
    return tau


@njit(cache=True)
def pid_step(dt: float, x: np.ndarray, ref: np.ndarray, J: np.ndarray, af: np.ndarray,
             grounded: bool, blk: np.ndarray, u: np.ndarray) -> None:
    """One step of the cascade: fill ``u`` = [U1..U4] and the diagnostics of ``blk``."""
    diag = blk[DIAG:B_LEN]
    m, g = total_mass(af), af[GRAVITY]
    if blk[INIT] == 0.0:
        for i in range(3):
            blk[VEL_PREV + i] = x[3 + i]
            blk[RATE_PREV + i] = x[9 + i]
        blk[INIT] = 1.0
    kv, kr = _lowpass_gain(blk[VELD_LP], dt), _lowpass_gain(blk[DGYRO_LP], dt)
    for i in range(3):
        blk[VEL_DOT + i] += kv * ((x[3 + i] - blk[VEL_PREV + i]) / dt - blk[VEL_DOT + i])
        blk[RATE_DOT + i] += kr * ((x[9 + i] - blk[RATE_PREV + i]) / dt - blk[RATE_DOT + i])
        blk[VEL_PREV + i] = x[3 + i]
        blk[RATE_PREV + i] = x[9 + i]
    if grounded:  # no tilt, no wind-up against the ground's reaction; altitude still runs
        blk[VEL_INT] = blk[VEL_INT + 1] = 0.0
        for i in range(3):
            blk[RATE_INT + i] = 0.0

    ev_x, acc_x = _velocity_pid(0, x, ref, blk)
    ev_y, acc_y = _velocity_pid(1, x, ref, blk)
    ev_z, acc_z = _velocity_pid(2, x, ref, blk)
    if grounded:
        acc_x = acc_y = 0.0

    # Acceleration to thrust: the tilt from (a_x, a_y, g), limited; vertical thrust first.
    bz = _unit((acc_x, acc_y, g))
    if bz[2] < blk[TILT]:  # tilted more than MPC_TILTMAX_AIR (TILT holds its cosine)
        h = math.hypot(bz[0], bz[1])
        s_tilt = math.sqrt(1.0 - blk[TILT] * blk[TILT])
        bz = (bz[0] / h * s_tilt, bz[1] / h * s_tilt, blk[TILT])
    thr_min, thr_max = blk[THR_MIN], max(blk[THR_MAX], blk[THR_MIN])
    collective = max(m * (g + acc_z) / bz[2], thr_min)
    tx, ty, tz = bz[0] * collective, bz[1] * collective, bz[2] * collective
    if (tz <= thr_min and ev_z <= 0.0) or (tz >= thr_max and ev_z >= 0.0):
        ev_z = 0.0
    t_xy = math.hypot(tx, ty)
    margin = min(t_xy, blk[THR_MARG])
    tz = min(tz, math.sqrt(max(thr_max * thr_max - margin * margin, 0.0)))
    t_xy_max = math.sqrt(max(thr_max * thr_max - tz * tz, 0.0))
    if t_xy > t_xy_max:
        tx *= t_xy_max / t_xy
        ty *= t_xy_max / t_xy
    arw = 2.0 / blk[K_VP]  # tracking anti-windup: the integral unwinds what the limits took
    if not grounded:
        blk[VEL_INT] += (ev_x - arw * (acc_x - tx / m)) * blk[K_VI] * dt
        blk[VEL_INT + 1] += (ev_y - arw * (acc_y - ty / m)) * blk[K_VI + 1] * dt
    blk[VEL_INT + 2] = min(max(blk[VEL_INT + 2] + ev_z * blk[K_VI + 2] * dt, -g), g)
    u1 = math.sqrt(tx * tx + ty * ty + tz * tz)
    bz = (tx / u1, ty / u1, tz / u1)

    rate_sp = _rate_setpoint(x, bz, ref[9], ref[10], blk, diag)

    # Rate PID in normalised torque, then the angular acceleration a unit gives, times J.
    tau_x = _rate_pid(0, rate_sp[0], x, blk, grounded, dt)
    tau_y = _rate_pid(1, rate_sp[1], x, blk, grounded, dt)
    tau_z = _rate_pid(2, rate_sp[2], x, blk, grounded, dt)
    blk[YAW_TQ] += _lowpass_gain(blk[YAW_LP], dt) * (tau_z - blk[YAW_TQ])
    a0, a1, a2 = blk[ALPHA] * tau_x, blk[ALPHA + 1] * tau_y, blk[ALPHA + 2] * blk[YAW_TQ]
    u[0] = u1
    for i in range(3):
        u[1 + i] = J[i, 0] * a0 + J[i, 1] * a1 + J[i, 2] * a2

    diag[D_UX], diag[D_UY] = bz[0], bz[1]
    diag[D_RAW], diag[D_RAW + 1] = diag[D_ATT], diag[D_ATT + 1]
    for i in range(3):
        diag[D_CORR + i] = diag[D_INT + i] = blk[VEL_INT + i]
        diag[D_CORR + 3 + i] = diag[D_INT + 3 + i] = blk[RATE_INT + i]


@njit(cache=True)
def pid_tick(
    dt: float, armed: bool, x: np.ndarray, ref: np.ndarray, af: np.ndarray, blk: np.ndarray,
    servo: np.ndarray, model: np.ndarray, out: np.ndarray, cmd: np.ndarray,
) -> float:
    """The whole tick with the cascade inside (autopilot.onboard's halves around the step)."""
    grounded = begin(dt, armed, x, ref, af, servo, model, out)
    if armed:
        pid_step(dt, x, ref, believed_inertia(model), af, grounded, blk, out[0:4])
    return finish(armed, af, model, out, servo, cmd)


def unit_torque_acceleration(af: np.ndarray) -> np.ndarray:
    """alpha [rad/s^2]: the angular acceleration, about each body axis of the X configuration,
    of the torque PX4's allocator makes of a unit of normalised torque on this airframe."""
    sigma = np.array(CONFIG_BY_NAME["X"].sigma, dtype=np.float64)
    cog, J, r, M = np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3)), np.zeros((4, 4))
    mass_properties(sigma, af, cog, J, r)
    allocation_matrix(r, af, M)
    # Rows U1..U4 per normalised rotor thrust (a share of b w_max^2), as PX4's effectiveness.
    mix = np.linalg.inv(M * af[OMEGA_MAX] ** 2)
    rp_scale = math.sqrt(max(mix[:, 1] @ mix[:, 1], mix[:, 2] @ mix[:, 2]) / 2.0)
    yaw_scale = float(mix[:, 3].max())
    return np.array([1.0 / rp_scale, 1.0 / rp_scale, 1.0 / yaw_scale]) / np.diag(J)


def _axes(fmt: str, names: tuple[str, str, str], values: tuple[float, float, float], lo: float,
          hi: float, unit: str, doc: str) -> tuple[ParamSpec, ...]:
    return tuple(ParamSpec(fmt.format(n), v, lo, hi, unit, f"{doc}, {n.lower()}")
                 for n, v in zip(names, values, strict=True))


_RPY = ("ROLL", "PITCH", "YAW")
_PX4 = "PX4 default"


@register
class PX4CascadedPID(Controller):
    """PX4's cascade: position P, velocity PID, attitude P, rate PID (PX4 gains).

    See the module's doc for the sources and the adaptation to this airframe."""

    name = "pid"
    ctl_type = 2
    params = (
        ParamSpec("MPC_XY_P", 0.95, 0.0, 2.0, "1/s", f"horizontal position P gain ({_PX4})"),
        ParamSpec("MPC_Z_P", 1.0, 0.1, 1.5, "1/s", f"vertical position P gain ({_PX4})"),
        ParamSpec("MPC_XY_VEL_P_ACC", 1.8, 1.2, 5.0, "1/s", "horizontal velocity P gain"),
        ParamSpec("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s^2", "horizontal velocity I gain"),
        ParamSpec("MPC_XY_VEL_D_ACC", 0.2, 0.1, 2.0, "", "horizontal velocity D gain"),
        ParamSpec("MPC_Z_VEL_P_ACC", 4.0, 2.0, 15.0, "1/s", "vertical velocity P gain"),
        ParamSpec("MPC_Z_VEL_I_ACC", 2.0, 0.2, 3.0, "1/s^2", "vertical velocity I gain"),
        ParamSpec("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "", "vertical velocity D gain"),
        ParamSpec("MPC_VELD_LP", 5.0, 0.0, 50.0, "Hz",
                  "low-pass cutoff of the velocity derivative (0: none)"),
        ParamSpec("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "tilt limit in the air"),
        ParamSpec("MPC_THR_MIN", 0.12, 0.05, 0.5, "", "least collective thrust, of 4 b w_max^2"),
        ParamSpec("MPC_THR_MAX", 1.0, 0.0, 1.0, "", "most collective thrust, of 4 b w_max^2"),
        ParamSpec("MPC_THR_XY_MARG", 0.3, 0.0, 0.5, "",
                  "horizontal thrust kept when vertical saturates, of 4 b w_max^2"),
        ParamSpec("MC_ROLL_P", 6.5, 0.0, 12.0, "1/s", "roll attitude P gain (mc_att_control)"),
        ParamSpec("MC_PITCH_P", 6.5, 0.0, 12.0, "1/s", "pitch attitude P gain"),
        ParamSpec("MC_YAW_P", 2.8, 0.0, 5.0, "1/s", "yaw attitude P gain"),
        ParamSpec("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "", "yaw priority against roll and pitch"),
        *_axes("MC_{}RATE_MAX", _RPY, (220.0, 220.0, 200.0), 0.0, 1800.0, "deg/s",
               "body rate limit"),
        *_axes("MC_{}RATE_P", _RPY, (0.15, 0.15, 0.2), 0.0, 0.6, "1/(rad/s)",
               "rate P gain, normalised torque"),
        *_axes("MC_{}RATE_I", _RPY, (0.2, 0.2, 0.1), 0.0, 10.0, "1/rad", "rate I gain"),
        *_axes("MC_{}RATE_D", _RPY, (0.003, 0.003, 0.0), 0.0, 0.1, "1/(rad/s^2)",
               "rate D gain"),
        *_axes("MC_{}RATE_FF", _RPY, (0.0, 0.0, 0.0), 0.0, 10.0, "1/(rad/s)",
               "rate feed-forward"),
        *_axes("MC_{}RATE_K", _RPY, (1.0, 1.0, 1.0), 0.01, 5.0, "",
               "rate P, I and D scale"),
        *_axes("MC_{}_INT_LIM", ("RR", "PR", "YR"), (0.3, 0.3, 0.3), 0.0, 10.0, "",
               "rate integral limit, normalised torque"),
        ParamSpec("IMU_DGYRO_CUTOFF", 20.0, 0.0, 400.0, "Hz",
                  "low-pass cutoff of the angular acceleration, rate D term (0: none)"),
        ParamSpec("MC_YAW_TQ_CUTOFF", 2.0, 0.0, 10.0, "Hz",
                  "low-pass cutoff of the yaw torque (0: none)"),
    )
    tick = staticmethod(pid_tick)

    def __init__(self, params: ParamTable, airframe_packed: np.ndarray) -> None:
        super().__init__(params, airframe_packed)
        self.block = np.zeros(B_LEN)
        self.diag = self.block[DIAG:B_LEN]
        self.block[ALPHA:ALPHA + 3] = unit_torque_acceleration(airframe_packed)
        self._load_params()
        params.subscribe(lambda _name, _value: self._load_params())

    def _load_params(self) -> None:
        p, b = self.params, self.block
        full_thrust = 4.0 * self.af[B_THRUST] * self.af[OMEGA_MAX] ** 2
        b[K_POS:K_POS + 3] = p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"]
        for at, kind in ((K_VP, "P"), (K_VI, "I"), (K_VD, "D")):
            xy, z = p[f"MPC_XY_VEL_{kind}_ACC"], p[f"MPC_Z_VEL_{kind}_ACC"]
            b[at:at + 3] = xy, xy, z
        b[VELD_LP] = p["MPC_VELD_LP"]
        b[TILT] = math.cos(math.radians(p["MPC_TILTMAX_AIR"]))
        b[THR_MIN] = p["MPC_THR_MIN"] * full_thrust
        b[THR_MAX] = p["MPC_THR_MAX"] * full_thrust
        b[THR_MARG] = p["MPC_THR_XY_MARG"] * full_thrust
        yaw_w = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
        b[YAW_W] = yaw_w
        yaw_p = p["MC_YAW_P"] / yaw_w if yaw_w > 1e-4 else p["MC_YAW_P"]
        b[K_ATT:K_ATT + 3] = p["MC_ROLL_P"], p["MC_PITCH_P"], yaw_p
        for i, axis in enumerate(_RPY):
            k = p[f"MC_{axis}RATE_K"]
            b[RATE_MAX + i] = math.radians(p[f"MC_{axis}RATE_MAX"])
            b[R_P + i] = k * p[f"MC_{axis}RATE_P"]
            b[R_I + i] = k * p[f"MC_{axis}RATE_I"]
            b[R_D + i] = k * p[f"MC_{axis}RATE_D"]
            b[R_FF + i] = p[f"MC_{axis}RATE_FF"]
        b[R_LIM:R_LIM + 3] = p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"]
        b[DGYRO_LP] = p["IMU_DGYRO_CUTOFF"]
        b[YAW_LP] = p["MC_YAW_TQ_CUTOFF"]

    def reset(self) -> None:
        self.block[_STATE:DIAG] = 0.0

    def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:  # see Controller
        pid_step(dt, x, ref, J, self.af, grounded, self.block, u)
