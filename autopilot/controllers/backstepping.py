"""Classical backstepping, the paper's baseline (model-spec §9, since its ref. [4] is not
available): upsilon2 = -rho1 - c rho2 with the same kappa as the paper's controller."""

from __future__ import annotations

from autopilot.controllers.base import ROBUST_GAINS
from autopilot.controllers.kernel import (
    G_C,
    LAW_CLASSICAL,
    ROBUST_KAPPA,
    TABLE4_LAMBDA1,
    KernelController,
    channel,
    per_channel,
)
from autopilot.controllers.registry import register
from autopilot.params import ParamTable


@register
class ClassicalBackstepping(KernelController):
    """The paper's baseline: classical backstepping, upsilon2 = -rho1 - c rho2.

    Under a constant disturbance d it keeps the steady error rho1 = d / (1 + c kappa)."""

    name = "backstepping"
    ctl_type = 1
    law = LAW_CLASSICAL
    params = (
        *KernelController.params,
        *per_channel("BS_C", TABLE4_LAMBDA1, 0.0, 1.0e3, "1/s",
                     "classical backstepping damping c (= ST lambda1)"),
    )
    #: docs/gains.md: the same rule as st's (the attitude loop fast against the position loop
    #: and slow against the rotors' lag), so that c = st's lambda1 holds in both presets
    presets = {ROBUST_GAINS: {**ROBUST_KAPPA, "BS_C_RLL": 20.0, "BS_C_PIT": 20.0,
                              "BS_C_YAW": 10.0}}

    def load_law_gains(self, params: ParamTable) -> None:
        self.gains[G_C] = channel(params, "BS_C")
