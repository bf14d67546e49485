"""Controllers built on the shared backstepping kernel, differing only in the correction law."""

from __future__ import annotations

import math

import numpy as np

from autopilot.controllers.base import Controller, register, tilt_limit_rad
from autopilot.controllers.kernel import (
    C_DIAG,
    C_FILT,
    C_GAINS,
    C_INT,
    C_LEN,
    C_SET,
    G_C,
    G_KAPPA,
    G_LAM1,
    G_LAM2,
    LAW_CLASSICAL,
    LAW_SUPER_TWISTING,
    S_ACC_MAX,
    S_FILT_W,
    S_FILT_Z,
    S_RATE_MAX,
    S_TILT_MAX,
    backstepping_step,
)
from autopilot.params import ParamTable


class KernelController(Controller):
    """A controller that is a law of the compiled backstepping kernel. The autopilot runs it
    fused with the servo PIDs and the mixer in one compiled call (``law``, ``block``); gains
    and settings are read from the parameter table and follow its changes live."""

    law: int = LAW_SUPER_TWISTING

    def __init__(self, params: ParamTable, airframe_packed: np.ndarray) -> None:
        super().__init__(params, airframe_packed)
        self.block = np.zeros(C_LEN)
        self.gains = self.block[C_GAINS:C_SET].reshape(4, 6)
        self.settings = self.block[C_SET:C_FILT]
        self.filt = self.block[C_FILT:C_INT]
        self.integral = self.block[C_INT:C_DIAG]
        self.diag = self.block[C_DIAG:]
        self._load_params()
        params.subscribe(lambda _name, _value: self._load_params())

    def _load_params(self) -> None:
        p = self.params
        self.gains[G_KAPPA] = p.channel("CTL_KAP")
        self.gains[G_LAM1] = p.channel("ST_LAM1")
        self.gains[G_LAM2] = p.channel("ST_LAM2")
        self.gains[G_C] = p.channel("BS_C")
        self.settings[S_TILT_MAX] = tilt_limit_rad(p)
        self.settings[S_FILT_W] = p["CTL_FILT_W"]
        self.settings[S_FILT_Z] = p["CTL_FILT_Z"]
        self.settings[S_RATE_MAX] = math.radians(p["CTL_ATT_RMAX"])
        self.settings[S_ACC_MAX] = math.radians(p["CTL_ATT_AMAX"])

    def reset(self) -> None:
        self.filt[:] = 0.0
        self.integral[:] = 0.0

    def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:  # see Controller
        backstepping_step(self.law, dt, x, ref, J, self.af, omega_r, grounded, self.block, u)


@register("st")
class SuperTwistingBackstepping(KernelController):
    """The paper's controller: backstepping with a super-twisting correction (eqs. 78-83)."""

    law = LAW_SUPER_TWISTING


@register("backstepping")
class ClassicalBackstepping(KernelController):
    """Classical backstepping, the paper's baseline: upsilon2 = -rho1 - c rho2, same kappa."""

    law = LAW_CLASSICAL
