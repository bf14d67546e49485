"""Backstepping with a finite-time disturbance observer (the paper's future work, sect. 5):
the classical backstepping law minus the lumped disturbances d1, d2 estimated by Levant's
robust exact differentiator used as a super-twisting observer (docs/observer.md).

For every channel k with measured velocity v (x', y', z', phi', theta', psi') and the
acceleration the nominal model predicts from the applied controls, a_nom:

    e = z0 - v,
    z0' = a_nom + z1 - K1 L^(1/2) |e|^(1/2) sign(e),
    z1' = -K0 L sign(e),

z1 converges in finite time to the channel's lumped disturbance d (v' = a_nom + d) when
|d'| <= L and the gains meet Levant's condition (docs/observer.md). The control is the
classical law with z1 taken out: upsilon2 = -rho1 - c rho2 - z1 (``kernel.LAW_OBSERVER``).

a_nom is the paper's model (eqs. 14-15) at the measured state with the controls the mixer
really applied (U = M omega^2 of the commanded rotor speeds), so that the rotors' saturation
is not taken for a disturbance: translation, U1 R e3 / m - g e3 - K_df v / m; rotation, the
acceleration the kernel asked for, corrected by what the mixer could not give, (U_applied -
U_asked) / J_kk.

The estimate z1 is the channel's integral slot of the controller's diagnostics (the
``estimate`` stream's ``integral``), upsilon2 its ``correction``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.airframe import GRAVITY, K_DF_X, K_DF_Y, K_DF_Z, total_mass
from autopilot.controllers.base import ROBUST_GAINS
from autopilot.controllers.kernel import (
    C_ACC,
    C_DIAG,
    C_INT,
    C_LEN,
    G_C,
    LAW_OBSERVER,
    ROBUST_KAPPA,
    TABLE4_LAMBDA1,
    KernelController,
    backstepping_step,
    channel,
    euler_rates,
    per_channel,
    sign,
)
from autopilot.controllers.registry import register
from autopilot.kernel_views import matrix
from autopilot.onboard import (
    MD_J,
    MD_M,
    MD_MINV,
    OUT_OMEGA,
    begin,
    believed_inertia,
    finish,
    last_omega_r,
)
from autopilot.params import ParamSpec, ParamTable

# The observer's part of the block, after the kernel's: z0 per channel, L per channel, the
# coefficients K0, K1, and whether z0 has been started at the measured velocity.
O_Z0, O_L = C_LEN, C_LEN + 6
O_K0, O_K1, O_STARTED = C_LEN + 12, C_LEN + 13, C_LEN + 14
O_LEN = C_LEN + 15


@njit(cache=True)
def observer_correct(dt: float, x: np.ndarray, blk: np.ndarray, restart: bool) -> None:
    """The observer's correction by the measured velocities of ``x``; ``restart``: start
    again from z0 = v, z1 = 0 (on the ground, whose reaction is no disturbance to learn)."""
    dphi, dtheta, dpsi = euler_rates(x)
    v = (x[3], x[4], x[5], dphi, dtheta, dpsi)
    z1 = blk[C_INT:C_DIAG]
    if restart or blk[O_STARTED] == 0.0:
        for k in range(6):
            blk[O_Z0 + k], z1[k] = v[k], 0.0
        blk[O_STARTED] = 1.0
        return
    k0, k1 = blk[O_K0], blk[O_K1]
    for k in range(6):
        e = blk[O_Z0 + k] - v[k]
        lip, s = blk[O_L + k], sign(e)
        blk[O_Z0 + k] += dt * (z1[k] - k1 * math.sqrt(lip * abs(e)) * s)
        z1[k] -= dt * k0 * lip * s


@njit(cache=True, inline="always")
def _applied(M: np.ndarray, out: np.ndarray, i: int) -> float:
    """Row i of M omega^2 for the commanded rotor speeds (a tuple of these, not a list: nothing
    allocated per tick)."""
    total = 0.0
    for j in range(4):
        total += M[i, j] * out[OUT_OMEGA + j] ** 2
    return total


@njit(cache=True)
def observer_predict(dt: float, x: np.ndarray, af: np.ndarray, model: np.ndarray,
                     out: np.ndarray, blk: np.ndarray) -> None:
    """z0 += dt a_nom: the nominal model's accelerations under the controls applied."""
    M = matrix(model[MD_M:MD_MINV], 4, 4)
    J = matrix(model[MD_J:MD_J + 9], 3, 3)
    applied = (_applied(M, out, 0), _applied(M, out, 1), _applied(M, out, 2),
               _applied(M, out, 3))
    m = total_mass(af)
    phi, theta, psi = x[6], x[7], x[8]
    sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    f = applied[0] / m
    blk[O_Z0] += dt * (f * (cf * st * cp + sf * sp) - af[K_DF_X] / m * x[3])
    blk[O_Z0 + 1] += dt * (f * (cf * st * sp - sf * cp) - af[K_DF_Y] / m * x[4])
    blk[O_Z0 + 2] += dt * (f * cf * ct - af[GRAVITY] - af[K_DF_Z] / m * x[5])
    for k in range(3):
        blk[O_Z0 + 3 + k] += dt * (blk[C_ACC + 3 + k] + (applied[1 + k] - out[1 + k]) / J[k, k])


@njit(cache=True)
def observer_tick(
    dt: float, armed: bool, x: np.ndarray, ref: np.ndarray, af: np.ndarray, blk: np.ndarray,
    servo: np.ndarray, model: np.ndarray, out: np.ndarray, cmd: np.ndarray,
) -> float:
    """The whole tick: the observer's correction, the backstepping step with its estimate,
    the mixer, then the observer's prediction under the controls the mixer applied."""
    grounded = begin(dt, armed, x, ref, af, servo, model, out)
    if armed:
        observer_correct(dt, x, blk, grounded)
        backstepping_step(LAW_OBSERVER, dt, x, ref, believed_inertia(model), af,
                          last_omega_r(out), grounded, blk, out[0:4])
    fault = finish(armed, af, model, out, servo, cmd)
    if armed and fault == 0.0:
        observer_predict(dt, x, af, model, out, blk)
    return fault


#: The bound L on the lumped disturbance's rate |d'| per channel (docs/observer.md): four
#: times the paper's sine d1 = 0.5 sin(0.5 t) m/s^2 (|d1'| <= 0.25 m/s^3) in translation; in
#: rotation what the arms' transitions add to d2 = 0.01 sin(0.5 t) rad/s^2.
DOB_L = dict(X=1.0, Y=1.0, Z=1.0, RLL=2.0, PIT=2.0, YAW=2.0)

#: The observer's gains: alpha = K0 L on sign(e), lambda = K1 L^(1/2) on the root term;
#: Levant's sufficient condition alpha > C, lambda^2 >= 4 C (alpha + C) / (alpha - C) holds
#: for |d'| <= C = 1.25 L with K0 = 3, K1 = 3.5 (docs/observer.md).
OBSERVER_SPECS: tuple[ParamSpec, ...] = (
    *per_channel("DOB_L", DOB_L, 0.0, 1.0e4, "(m|rad)/s^3",
                 "observer's bound L on the disturbance's rate |d'|"),
    ParamSpec("DOB_K0", 3.0, 1.0, 100.0, "", "observer gain K0: z1' = -K0 L sign(e)"),
    ParamSpec("DOB_K1", 3.5, 0.1, 100.0, "", "observer gain K1 of the root term K1 (L |e|)^(1/2)"),
)


@register
class DisturbanceObserverBackstepping(KernelController):
    """Backstepping with a finite-time disturbance observer of d1, d2 (Levant's differentiator).

    upsilon2 = -rho1 - c rho2 - d_hat, d_hat from a super-twisting observer (docs/observer.md)."""

    name = "dob"
    ctl_type = 3
    law = LAW_OBSERVER
    tick = staticmethod(observer_tick)
    block_len = O_LEN
    params = (
        *KernelController.params,
        *per_channel("DOB_C", TABLE4_LAMBDA1, 0.0, 1.0e3, "1/s",
                     "disturbance-observer backstepping damping c"),
        *OBSERVER_SPECS,
    )
    #: docs/observer.md: c as classical backstepping's robust preset (the attitude loop fast
    #: against the position loop, slow against the rotors' lag); L a quarter of the paper
    #: preset's, since on the EKF's velocities the observer's error grows as (L noise)^(1/2)
    #: (still proven for |d1'| <= 0.31 m/s^3, above the sine's 0.25)
    presets = {ROBUST_GAINS: {
        **ROBUST_KAPPA, "DOB_C_RLL": 20.0, "DOB_C_PIT": 20.0, "DOB_C_YAW": 10.0,
        "DOB_L_X": 0.25, "DOB_L_Y": 0.25, "DOB_L_Z": 0.25,
        "DOB_L_RLL": 0.5, "DOB_L_PIT": 0.5, "DOB_L_YAW": 0.5,
    }}

    def load_law_gains(self, params: ParamTable) -> None:
        self.gains[G_C] = channel(params, "DOB_C")
        self.block[O_L:O_K0] = channel(params, "DOB_L")
        self.block[O_K0], self.block[O_K1] = params["DOB_K0"], params["DOB_K1"]

    def reset(self) -> None:
        super().reset()
        self.block[O_Z0:O_L] = 0.0
        self.block[O_STARTED] = 0.0

    def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:  # see Controller
        # Never called: the autopilot runs ``tick`` whenever there is one, and the observer's
        # prediction needs the mixer's output, which ``compute`` does not see.
        raise NotImplementedError("dob runs on its compiled tick")
