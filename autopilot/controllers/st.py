"""The paper's controller: backstepping with a super-twisting correction (eqs. 78-83)."""

from __future__ import annotations

from autopilot.controllers.base import ROBUST_GAINS
from autopilot.controllers.kernel import (
    G_LAM1,
    G_LAM2,
    LAW_SUPER_TWISTING,
    ROBUST_KAPPA,
    S_ST_DISC,
    ST_DISC_EXPLICIT,
    ST_DISC_IMPLICIT,
    TABLE4_LAMBDA1,
    KernelController,
    channel,
    per_channel,
)
from autopilot.controllers.registry import register
from autopilot.params import ParamSpec, ParamTable


@register
class SuperTwistingBackstepping(KernelController):
    """The paper's: backstepping with a super-twisting correction (eqs. 78-83).

    upsilon2 = -lambda1 |rho2|^(1/2) sign(rho2) - lambda2 I,  I' = sign(rho2).

    ST_DISC chooses how its sign terms are discretised: explicit Euler at the step's start
    (the paper's; on the sliding surface upsilon2 switches by about h lambda1^2 every step of
    h), or implicit Euler at its end (``kernel.implicit_sign``), which lands on the surface
    in finitely many steps and stays there without switching."""

    name = "st"
    ctl_type = 0
    law = LAW_SUPER_TWISTING
    params = (
        *KernelController.params,
        *per_channel("ST_LAM1", TABLE4_LAMBDA1, 0.0, 1.0e3, "",
                     "super-twisting lambda1 (square-root term)"),
        *per_channel("ST_LAM2", dict(X=0.2, Y=0.2, Z=0.1, RLL=0.2, PIT=0.2, YAW=0.01), 0.0,
                     1.0e3, "", "super-twisting lambda2 (integral term)"),
        ParamSpec("ST_DISC", ST_DISC_EXPLICIT, ST_DISC_EXPLICIT, ST_DISC_IMPLICIT, "",
                  "discretisation of the sign terms: 0 explicit Euler (the paper's), "
                  "1 implicit (Brogliato, Polyakov & Efimov 2020)", integer=True),
    )
    #: docs/gains.md derives each value: lambda2 from the paper's condition (52) for the
    #: realistic world's disturbance rates, lambda1 of roll/pitch/yaw from the rotors' lag
    presets = {ROBUST_GAINS: {
        **ROBUST_KAPPA,
        "ST_LAM2_X": 0.3, "ST_LAM2_Y": 0.3, "ST_LAM2_Z": 0.4,
        "ST_LAM1_RLL": 20.0, "ST_LAM1_PIT": 20.0, "ST_LAM2_RLL": 5.0, "ST_LAM2_PIT": 5.0,
        "ST_LAM1_YAW": 10.0,
    }}

    def load_law_gains(self, params: ParamTable) -> None:
        self.gains[G_LAM1] = channel(params, "ST_LAM1")
        self.gains[G_LAM2] = channel(params, "ST_LAM2")
        self.settings[S_ST_DISC] = params["ST_DISC"]
