"""The backstepping structure shared by the paper's controller and its classical baseline:
eqs. (18)-(21), (60) and (78)-(83) with the errata of model-spec §12 fixed.

For every channel k in (x, y, z, phi, theta, psi), with reference r and its derivatives:

    rho1 = q - r,   upsilon1 = r' - kappa rho1,   upsilon1' = r'' - kappa (q' - r'),
    rho2 = q' - upsilon1,
    q'' = f(q, q') + g(q) U  is made equal to  upsilon1' + upsilon2,

so that rho2' = upsilon2 (+ disturbance). The controllers differ only in upsilon2:

- LAW_SUPER_TWISTING (the paper, eqs. 78-83):
      upsilon2 = -lambda1 |rho2|^(1/2) sign(rho2) - lambda2 I,   I' = sign(rho2)
  (the paper's "integral of sign(rho(z)) dz" is a time integral, model-spec §12),
  discretised by explicit Euler (the paper's) or implicitly (``implicit_sign``);
- LAW_CLASSICAL (baseline, model-spec §9, since ref. [4] is unavailable):
      upsilon2 = -rho1 - c rho2
  which, under a constant disturbance d, leaves the steady error rho1 = d / (1 + c kappa);
- LAW_OBSERVER (``observer.py``): the classical law minus a disturbance observer's estimate,
      upsilon2 = -rho1 - c rho2 - d_hat
  where d_hat is kept, by the observer, in the integral slot of the channel.

The desired roll and pitch come from eq. (60), limited to the tilt limit, and pass through a
second-order command filter that supplies their first and second derivatives (model-spec §9).

Here too are what the two controllers share: kappa and the command filter (their parameters),
and ``KernelController``, the base of both (``st.py``, ``backstepping.py``), which runs the
kernel fused with the rest of the tick in one compiled call (``kernel_tick``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numba import njit

from autopilot.airframe import (
    B_THRUST,
    GRAVITY,
    J_ROTOR,
    K_AF_X,
    K_AF_Y,
    K_AF_Z,
    K_DF_X,
    K_DF_Y,
    K_DF_Z,
    OMEGA_MAX,
    total_mass,
)
from autopilot.controllers.base import (
    D_ATT,
    D_CORR,
    D_INT,
    D_LEN,
    D_RAW,
    D_UX,
    D_UY,
    ROBUST_GAINS,
    Controller,
)
from autopilot.onboard import begin, believed_inertia, finish, last_omega_r
from autopilot.params import ParamSpec, ParamTable
from autopilot.reference import REF_ATTITUDE, REF_PITCH, REF_ROLL, REF_THRUST

LAW_SUPER_TWISTING, LAW_CLASSICAL, LAW_OBSERVER = 0, 1, 2

# Gain matrix rows (each a length-6 vector over the channels x, y, z, phi, theta, psi).
G_KAPPA, G_LAM1, G_LAM2, G_C = 0, 1, 2, 3
# Settings vector (S_ST_DISC: the super-twisting's discretisation, ST_DISC_*; S_SIN_TILT:
# sin(S_TILT_MAX), eq. 60's limit, evaluated when the parameters change, not every tick).
S_TILT_MAX, S_FILT_W, S_FILT_Z, S_RATE_MAX, S_ACC_MAX, S_ST_DISC, S_SIN_TILT = range(7)
ST_DISC_EXPLICIT, ST_DISC_IMPLICIT = 0, 1
# Filter state: phi_f, phi_f', theta_f, theta_f', initialised flag.
F_LEN = 5
# The controller's block: everything it keeps, one array so that one argument carries it;
# the diagnostics (controllers.base D_* layout), the law, and the acceleration each channel
# asked for this step (upsilon1' + upsilon2: what a disturbance observer's model predicts).
C_GAINS, C_SET, C_FILT, C_INT, C_DIAG = 0, 24, 31, 36, 42
C_LAW = C_DIAG + D_LEN
C_ACC = C_LAW + 1
C_LEN = C_ACC + 6


@njit(cache=True, inline="always")
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0, as the sliding-mode laws use it."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True, inline="always")
def _clip(x: float, limit: float) -> float:
    return min(max(x, -limit), limit)


@njit(cache=True, inline="always")
def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, inline="always")
def implicit_sign(s: float, v: float, h: float, k1: float, k2: float) -> tuple[float, float]:
    """The super-twisting's sign solved by implicit (backward) Euler, in closed form.

    One step of s' = -k1 |s|^(1/2) Sgn(s) + v, v' = -k2 Sgn(s), with Sgn set-valued and both
    its occurrences taken at the step's end (Brogliato, Polyakov & Efimov, "The implicit
    discretization of the super-twisting sliding-mode control algorithm", IEEE TAC 65(8),
    2020): with z = s + h v, the state the step reaches without the sign terms, the sign
    xi in Sgn(s_next) is the projection of z / (h^2 k2) onto [-1, 1], and r = |s_next|^(1/2)
    solves r^2 + h k1 r = |z| - h^2 k2 (0 inside the projection's linear part, where the step
    lands on s = 0). Returns (xi, r); the control is -k1 r xi + v - h k2 xi."""
    z = s + h * v
    a = h * h * k2
    if abs(z) <= a:
        return (z / a if a > 0.0 else 0.0), 0.0
    c = abs(z) - a
    b = h * k1
    # r = (-b + sqrt(b^2 + 4c)) / 2, written without the cancellation when 4c << b^2.
    return sign(z), 2.0 * c / (b + math.sqrt(b * b + 4.0 * c))


@njit(cache=True, inline="always")
def desired_tilt(ux: float, uy: float, psi_d: float, s_lim: float) -> tuple[float, float]:
    """The desired roll and pitch of eq. (60) from the horizontal virtual controls and the
    desired yaw, each limited to the tilt limit, of sine ``s_lim`` (before the command
    filter)."""
    spd, cpd = math.sin(psi_d), math.cos(psi_d)
    phi_d = math.asin(min(max(spd * ux - cpd * uy, -s_lim), s_lim))
    theta_d = math.asin(min(max((cpd * ux + spd * uy) / math.cos(phi_d), -s_lim), s_lim))
    return phi_d, theta_d


@njit(cache=True)
def desired_tilt_series(ux: np.ndarray, uy: np.ndarray, psi_d: np.ndarray,
                        tilt_max: float) -> np.ndarray:
    """``desired_tilt`` of every sample of a flight, (N, 2): what the ground-side analysis
    recomputes from the recorded ux, uy and desired yaw (the control stream keeps only the
    command-filtered angles)."""
    out = np.empty((ux.size, 2))
    s_lim = math.sin(tilt_max)
    for i in range(ux.size):
        out[i, 0], out[i, 1] = desired_tilt(ux[i], uy[i], psi_d[i], s_lim)
    return out


@njit(cache=True)
def _channel(
    k: int,
    law: int,
    disc: float,
    dt: float,
    q: float,
    dq: float,
    r: float,
    dr: float,
    ddr: float,
    ctl: np.ndarray,
) -> float:
    """upsilon1' + upsilon2 for channel k: the acceleration the channel asks for; its gains,
    integral and diagnostics in the controller's block ``ctl`` (C_* layout), read by offset
    (six channels a tick, and a view costs two reference counts)."""
    kappa = ctl[C_GAINS + 6 * G_KAPPA + k]
    rho1 = _wrap(q - r) if k == 5 else q - r
    ups1 = dr - kappa * rho1
    dups1 = ddr - kappa * (dq - dr)
    rho2 = dq - ups1
    lam1, lam2 = ctl[C_GAINS + 6 * G_LAM1 + k], ctl[C_GAINS + 6 * G_LAM2 + k]
    if law == LAW_SUPER_TWISTING and disc == ST_DISC_IMPLICIT:
        # rho2' = upsilon2 (nominal), v = -lambda2 I: both sign terms at the step's end.
        xi, root = implicit_sign(rho2, -lam2 * ctl[C_INT + k], dt, lam1, lam2)
        ctl[C_INT + k] += xi * dt
        ups2 = -lam1 * root * xi - lam2 * ctl[C_INT + k]
    elif law == LAW_SUPER_TWISTING:
        s = sign(rho2)
        ups2 = -lam1 * math.sqrt(abs(rho2)) * s - lam2 * ctl[C_INT + k]
        ctl[C_INT + k] += s * dt
    else:
        ups2 = -rho1 - ctl[C_GAINS + 6 * G_C + k] * rho2
        if law == LAW_OBSERVER:
            ups2 -= ctl[C_INT + k]
    ctl[C_DIAG + D_CORR + k] = ups2
    ctl[C_DIAG + D_INT + k] = ctl[C_INT + k]
    return dups1 + ups2


@njit(cache=True, inline="always")
def euler_rates(x: np.ndarray) -> tuple[float, float, float]:
    """The Euler angles' rates from the body rates of the sensor vector: eta' = W(eta) Omega."""
    phi, theta = x[6], x[7]
    p, qb, rb = x[9], x[10], x[11]
    sphi, cphi = math.sin(phi), math.cos(phi)
    cth, tth = math.cos(theta), math.tan(theta)
    return (p + sphi * tth * qb + cphi * tth * rb, cphi * qb - sphi * rb,
            (sphi * qb + cphi * rb) / cth)


@njit(cache=True)
def backstepping_step(
    law: int,
    dt: float,
    x: np.ndarray,
    ref: np.ndarray,
    J: np.ndarray,
    af: np.ndarray,
    omega_r: float,
    grounded: bool,
    ctl: np.ndarray,
    u: np.ndarray,
) -> None:
    """One control step: fill ``u`` = [U1, U2, U3, U4] and ``diag`` from the sensor vector ``x``
    (autopilot.io layout), the reference ``ref`` (autopilot.reference layout), the believed
    inertia ``J`` at the measured arm angles and the last commanded omega_r.

    ``grounded``: the vehicle stands on the ground and is not asked to leave it; as in any
    autopilot's land detector, it must not tilt nor wind up its horizontal and attitude
    integrals against the ground's reaction (only the altitude channel runs).

    ``ctl`` is the controller's block (C_* layout): gains, settings, filter, integrals and the
    diagnostics this step writes."""
    # The block is read and written by offset, not through views: a view costs two
    # reference counts, and this runs every tick.
    disc = ctl[C_SET + S_ST_DISC]
    if grounded:
        for k in (0, 1, 3, 4, 5):
            ctl[C_INT + k] = 0.0
        ctl[C_FILT + 4] = 0.0
    m, g = total_mass(af), af[GRAVITY]
    phi, theta, psi = x[6], x[7], x[8]
    cphi, cth = math.cos(phi), math.cos(theta)
    dphi, dtheta, dpsi = euler_rates(x)

    psi_d = ref[9]
    if ref[REF_ATTITUDE] != 0.0:
        # Attitude setpoints: the thrust and the desired roll and pitch are given (within the
        # tilt limit; none while grounded); the inner loop below flies them as it flies eq. 60.
        u_max = 4.0 * af[B_THRUST] * af[OMEGA_MAX] ** 2
        u1 = min(max(ref[REF_THRUST], 0.0), 1.0) * u_max
        ux = uy = 0.0
        tilt = ctl[C_SET + S_TILT_MAX]
        phi_d = 0.0 if grounded else _clip(ref[REF_ROLL], tilt)
        theta_d = 0.0 if grounded else _clip(ref[REF_PITCH], tilt)
    else:
        # Translation (eqs. 18-21, 80-83).
        ax = _channel(0, law, disc, dt, x[0], x[3], ref[0], ref[3], ref[6], ctl)
        ay = _channel(1, law, disc, dt, x[1], x[4], ref[1], ref[4], ref[7], ctl)
        az = _channel(2, law, disc, dt, x[2], x[5], ref[2], ref[5], ref[8], ctl)
        ctl[C_ACC], ctl[C_ACC + 1], ctl[C_ACC + 2] = ax, ay, az
        u1 = m * (g + af[K_DF_Z] / m * x[5] + az) / max(cphi * cth, 0.5)
        u1 = min(max(u1, 0.1 * m * g), 4.0 * af[B_THRUST] * af[OMEGA_MAX] ** 2)
        ux = 0.0 if grounded else m / u1 * (af[K_DF_X] / m * x[3] + ax)
        uy = 0.0 if grounded else m / u1 * (af[K_DF_Y] / m * x[4] + ay)

        phi_d, theta_d = desired_tilt(ux, uy, psi_d, ctl[C_SET + S_SIN_TILT])

    # Command filter: phi_f'' = w^2 (phi_d - phi_f) - 2 zeta w phi_f'.
    w, z = ctl[C_SET + S_FILT_W], ctl[C_SET + S_FILT_Z]
    f = C_FILT
    if ctl[f + 4] == 0.0:
        ctl[f], ctl[f + 1], ctl[f + 2], ctl[f + 3], ctl[f + 4] = phi_d, 0.0, theta_d, 0.0, 1.0
    phi_f, dphi_f, th_f, dth_f = ctl[f], ctl[f + 1], ctl[f + 2], ctl[f + 3]
    # Its rate and acceleration are limited to what the airframe can follow: unlimited, a jump
    # of the desired tilt asks ~w^2 x 30 deg = 800 rad/s^2 of feed-forward, the mixer
    # saturates, and the square-root law cannot undo the filter's later braking demand.
    # The acceleration fed forward is the one the limited rate really makes, so that the three
    # reference signals stay consistent.
    r_max, a_max = ctl[C_SET + S_RATE_MAX], ctl[C_SET + S_ACC_MAX]
    ddphi_f = _clip(w * w * (phi_d - phi_f) - 2.0 * z * w * dphi_f, a_max)
    ddth_f = _clip(w * w * (theta_d - th_f) - 2.0 * z * w * dth_f, a_max)
    ctl[f + 1] = _clip(dphi_f + dt * ddphi_f, r_max)  # semi-implicit Euler: stable, w dt << 1
    ctl[f + 3] = _clip(dth_f + dt * ddth_f, r_max)
    ddphi_f, ddth_f = (ctl[f + 1] - dphi_f) / dt, (ctl[f + 3] - dth_f) / dt
    ctl[f] = phi_f + dt * ctl[f + 1]
    ctl[f + 2] = th_f + dt * ctl[f + 3]

    # Rotation (eqs. 12 with the errata fixed, 78-79): U = J_kk (-f_k0 + upsilon1' + upsilon2).
    jxx, jyy, jzz, jr = J[0, 0], J[1, 1], J[2, 2], af[J_ROTOR]
    f_phi = ((jyy - jzz) * dtheta * dpsi - jr * omega_r * dtheta
             - af[K_AF_X] * dphi * abs(dphi)) / jxx
    f_theta = ((jzz - jxx) * dphi * dpsi + jr * omega_r * dphi
               - af[K_AF_Y] * dtheta * abs(dtheta)) / jyy
    f_psi = ((jxx - jyy) * dphi * dtheta - af[K_AF_Z] * dpsi * abs(dpsi)) / jzz
    a_phi = _channel(3, law, disc, dt, phi, dphi, phi_f, dphi_f, ddphi_f, ctl)
    a_th = _channel(4, law, disc, dt, theta, dtheta, th_f, dth_f, ddth_f, ctl)
    a_psi = _channel(5, law, disc, dt, psi, dpsi, psi_d, ref[10], ref[11], ctl)
    ctl[C_ACC + 3], ctl[C_ACC + 4], ctl[C_ACC + 5] = a_phi, a_th, a_psi
    u[0] = u1
    u[1] = jxx * (-f_phi + a_phi)
    u[2] = jyy * (-f_theta + a_th)
    u[3] = jzz * (-f_psi + a_psi)

    ctl[C_DIAG + D_UX], ctl[C_DIAG + D_UY] = ux, uy
    ctl[C_DIAG + D_ATT], ctl[C_DIAG + D_ATT + 1], ctl[C_DIAG + D_ATT + 2] = phi_f, th_f, psi_d
    ctl[C_DIAG + D_RAW], ctl[C_DIAG + D_RAW + 1] = phi_d, theta_d


@njit(cache=True)
def kernel_tick(
    dt: float, armed: bool, x: np.ndarray, ref: np.ndarray, af: np.ndarray, ctl: np.ndarray,
    servo: np.ndarray, model: np.ndarray, out: np.ndarray, cmd: np.ndarray,
) -> float:
    """The whole tick of a kernel controller (autopilot.onboard's halves around the step)."""
    grounded = begin(dt, armed, x, ref, af, servo, model, out)
    if armed:
        backstepping_step(int(ctl[C_LAW]), dt, x, ref, believed_inertia(model), af,
                          last_omega_r(out), grounded, ctl, out[0:4])
    return finish(armed, af, model, out, servo, cmd)


#: Channel suffixes of the six controlled degrees of freedom, in the kernel's order.
CHANNELS = ("X", "Y", "Z", "RLL", "PIT", "YAW")


def per_channel(prefix: str, values: dict[str, float], lo: float, hi: float, unit: str,
                doc: str) -> tuple[ParamSpec, ...]:
    """One parameter per channel, ``<prefix>_<channel>`` (``doc`` ends with the channel)."""
    return tuple(ParamSpec(f"{prefix}_{ch}", values[ch], lo, hi, unit, f"{doc}, {ch} channel")
                 for ch in CHANNELS)


def channel(params: ParamTable, prefix: str) -> list[float]:
    """The six per-channel values of a gain family, e.g. ``channel(params, "ST_LAM1")``."""
    return [params[f"{prefix}_{ch}"] for ch in CHANNELS]


#: Table 4 of the paper; its lambda1 is also the classical controller's c (model-spec §9).
TABLE4_LAMBDA1 = dict(X=3.0, Y=3.0, Z=2.0, RLL=3.0, PIT=3.0, YAW=40.0)

#: What the two controllers share: kappa (Table 4; kappa_psi = 8000 there, see model-spec §9,
#: 1 here), the tilt limit and the command filter of the desired roll and pitch.
SHARED_SPECS: tuple[ParamSpec, ...] = (
    *per_channel("CTL_KAP", dict(X=0.25, Y=0.25, Z=1.0, RLL=0.3, PIT=0.3, YAW=1.0), 0.0, 1.0e4,
                 "1/s", "backstepping kappa (both kernel controllers)"),
    ParamSpec("CTL_TILT_MAX", 30.0, 1.0, 60.0, "deg", "limit of the desired roll and pitch"),
    ParamSpec("CTL_FILT_W", 40.0, 1.0, 400.0, "rad/s",
              "natural frequency of the desired-angle command filter"),
    ParamSpec("CTL_FILT_Z", 1.0, 0.3, 3.0, "", "damping ratio of the command filter"),
    ParamSpec("CTL_ATT_RMAX", 180.0, 1.0, 2000.0, "deg/s",
              "rate limit of the command-filtered desired roll and pitch"),
    ParamSpec("CTL_ATT_AMAX", 2000.0, 10.0, 1.0e5, "deg/s^2",
              "acceleration limit of the command-filtered desired roll and pitch"),
)

_SPEC_DEFAULTS = {s.name: s.default for s in SHARED_SPECS}


#: The robust preset's kappa (docs/gains.md): roll and pitch converge at 4 1/s, faster than
#: the translational loop they serve (time-scale separation of the cascade), where Table 4's
#: 0.3 1/s is slower than the position loop's kappa_x = 0.25 plus lambda1 = 3; x, y, z, yaw keep
#: Table 4's.
ROBUST_KAPPA = {"CTL_KAP_RLL": 4.0, "CTL_KAP_PIT": 4.0}


class KernelController(Controller):
    """A controller that is a law of this kernel: gains and settings are read from the
    parameter table and follow its changes live; the tick runs compiled, in one call. A
    subclass sets ``law`` and fills the gain rows of its law in ``load_law_gains``."""

    law: int = LAW_SUPER_TWISTING
    params = SHARED_SPECS
    presets = {ROBUST_GAINS: ROBUST_KAPPA}
    tick = staticmethod(kernel_tick)
    attitude_setpoints = True
    #: The block's length: C_LEN, or more for a law that keeps its own state after it.
    block_len: int = C_LEN

    def __init__(self, params: ParamTable, airframe_packed: np.ndarray) -> None:
        super().__init__(params, airframe_packed)
        self.block = np.zeros(self.block_len)
        self.block[C_LAW] = self.law
        self.gains = self.block[C_GAINS:C_SET].reshape(4, 6)
        self.settings = self.block[C_SET:C_FILT]
        self.filt = self.block[C_FILT:C_INT]
        self.integral = self.block[C_INT:C_DIAG]
        self.diag = self.block[C_DIAG:C_LAW]
        self._load_params()
        params.subscribe(lambda _name, _value: self._load_params())

    def load_law_gains(self, params: ParamTable) -> None:
        """Fill this law's rows of ``self.gains`` (G_LAM1, G_LAM2 or G_C)."""

    def _load_params(self) -> None:
        p = self.params
        self.gains[G_KAPPA] = channel(p, "CTL_KAP")
        self.load_law_gains(p)
        self.settings[S_TILT_MAX] = math.radians(p["CTL_TILT_MAX"])
        self.settings[S_SIN_TILT] = math.sin(self.settings[S_TILT_MAX])  # libm's, as compiled
        self.settings[S_FILT_W] = p["CTL_FILT_W"]
        self.settings[S_FILT_Z] = p["CTL_FILT_Z"]
        self.settings[S_RATE_MAX] = math.radians(p["CTL_ATT_RMAX"])
        self.settings[S_ACC_MAX] = math.radians(p["CTL_ATT_AMAX"])

    @classmethod
    def unfiltered_tilt(cls, control: np.ndarray, params: Mapping[str, float]) -> np.ndarray:
        """Eq. (60)'s angles recomputed from the recorded ux, uy and desired yaw with the
        flight's tilt limit (the control record keeps only the command-filtered ones)."""
        tilt = params.get("CTL_TILT_MAX", _SPEC_DEFAULTS["CTL_TILT_MAX"])
        return desired_tilt_series(np.ascontiguousarray(control["ux"], dtype=np.float64),
                                   np.ascontiguousarray(control["uy"], dtype=np.float64),
                                   np.ascontiguousarray(control["att_d"][:, 2],
                                                        dtype=np.float64),
                                   math.radians(tilt))

    def reset(self) -> None:
        self.filt[:] = 0.0
        self.integral[:] = 0.0

    def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:  # see Controller
        backstepping_step(self.law, dt, x, ref, J, self.af, omega_r, grounded, self.block, u)
