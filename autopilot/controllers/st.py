"""The paper's controller: backstepping with a super-twisting correction (eqs. 78-83)."""

from __future__ import annotations

from autopilot.controllers.kernel import (
    G_LAM1,
    G_LAM2,
    LAW_SUPER_TWISTING,
    TABLE4_LAMBDA1,
    KernelController,
    channel,
    per_channel,
)
from autopilot.controllers.registry import register
from autopilot.params import ParamTable


@register
class SuperTwistingBackstepping(KernelController):
    """The paper's: backstepping with a super-twisting correction (eqs. 78-83).

    upsilon2 = -lambda1 |rho2|^(1/2) sign(rho2) - lambda2 I,  I' = sign(rho2)."""

    name = "st"
    ctl_type = 0
    law = LAW_SUPER_TWISTING
    params = (
        *KernelController.params,
        *per_channel("ST_LAM1", TABLE4_LAMBDA1, 0.0, 1.0e3, "",
                     "super-twisting lambda1 (square-root term)"),
        *per_channel("ST_LAM2", dict(X=0.2, Y=0.2, Z=0.1, RLL=0.2, PIT=0.2, YAW=0.01), 0.0,
                     1.0e3, "", "super-twisting lambda2 (integral term)"),
    )

    def load_law_gains(self, params: ParamTable) -> None:
        self.gains[G_LAM1] = channel(params, "ST_LAM1")
        self.gains[G_LAM2] = channel(params, "ST_LAM2")
