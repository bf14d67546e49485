"""The controller interface: what a controller declares and what the autopilot gives it.

A controller turns the sensor vector and the reference into [U1, U2, U3, U4] (thrust and body
torques about the CoG). Mixing to rotor speeds, the arms and the flight modes are not its
business. A controller is one class, in one module, that declares

- ``name``: how ``--controller``, the run directories and the tables call it;
- ``params``: its on-board parameters (``ParamSpec``: name of at most 16 characters, default,
  range, unit, one line of doc), which join the vehicle's parameter table, live-tunable over
  MAVLink; a spec shared by several controllers is declared once and listed by each;
- ``ctl_type`` (controllers of this package only): its fixed value of CTL_TYPE, so that saved
  parameter files keep meaning the same controller; installed plug-ins are numbered after
  them, by name;
- ``tick`` (optional): a compiled function that runs the whole numeric tick with the
  controller's step inside (``autopilot.onboard``); without one the controller's ``compute``
  runs from Python every tick, which is slower but needs no numba;
- ``attitude_setpoints`` (optional, default False): whether it flies the reference's attitude
  block (offboard SET_ATTITUDE_TARGET: roll, pitch, yaw and thrust); one that does not has
  attitude setpoints refused with its name;
- ``presets`` (optional): its parameters' values in the named gain presets other than
  ``paper`` (``GAIN_PRESETS``; ``paper`` is the parameters' defaults), e.g.
  ``{"robust": {"ST_LAM2_Z": 0.4}}``; a parameter a preset leaves out keeps its default;

and registers itself with ``@register`` (``controllers.registry``). Nothing else in the tree
names a controller: the registry finds every module of this package, and every installed
distribution that declares a controller class under the entry-point group
``morphquad.controllers``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import ClassVar

import numpy as np

from autopilot.params import ParamSpec, ParamTable

# What every controller reports in ``diag`` (telemetry, the state bus's control and estimate
# records): the horizontal virtual controls ux, uy (the thrust direction's horizontal
# components), the desired roll, pitch and yaw, a correction per channel x, y, z, roll, pitch,
# yaw (the term that rejects disturbances), its integral state per channel (0 where there is
# none), and the desired roll and pitch before any command filter.
D_UX, D_UY, D_ATT, D_CORR, D_INT, D_RAW = 0, 1, 2, 5, 11, 17
D_LEN = 19

#: The gain presets (``--gains``): ``paper``, the parameters' defaults (the paper's Table 4),
#: and ``robust``, derived for the realistic world (docs/gains.md).
PAPER_GAINS, ROBUST_GAINS = "paper", "robust"
GAIN_PRESETS = (PAPER_GAINS, ROBUST_GAINS)


class Controller(ABC):
    """Base of every controller; see the module's doc for what a subclass declares."""

    name: ClassVar[str] = ""
    params: ClassVar[tuple[ParamSpec, ...]] = ()
    ctl_type: ClassVar[int | None] = None
    #: tick(dt, armed, x, ref, af, block, servo, model, out, cmd) -> what ``finish``
    #: returned (its numerical-fault code), compiled, or None.
    tick: ClassVar[Callable[..., float] | None] = None
    #: Whether it flies attitude setpoints (the reference's REF_ATTITUDE block: roll, pitch,
    #: yaw and thrust, offboard SET_ATTITUDE_TARGET); a controller that does not is refused
    #: them with its name.
    attitude_setpoints: ClassVar[bool] = False
    #: preset name (GAIN_PRESETS but ``paper``) -> {parameter of ``params``: value}
    presets: ClassVar[dict[str, dict[str, float]]] = {}

    def __init__(self, params: ParamTable, airframe_packed: np.ndarray) -> None:
        self.params = params
        self.af = airframe_packed
        self.diag = np.zeros(D_LEN)
        #: The array ``tick`` receives as the controller's own state (gains, integrals...).
        self.block = self.diag

    @classmethod
    def unfiltered_tilt(cls, control: np.ndarray, params: Mapping[str, float]) -> np.ndarray:
        """The desired roll and pitch before any command filter, (N, 2), from a flight's
        control records (``wire.RECORDS["control"]``) and its parameters: what the ground's
        analysis compares the attitude with besides the recorded ``att_d``. This default is
        for a controller that filters nothing: the recorded ones."""
        return np.array(control["att_d"][:, :2], dtype=np.float64)

    @abstractmethod
    def reset(self) -> None:
        """Forget all internal state (integrals, filters): called on arming and on landing."""

    @abstractmethod
    def compute(
        self, dt: float, x: np.ndarray, ref: np.ndarray, J: np.ndarray, omega_r: float,
        grounded: bool, u: np.ndarray,
    ) -> None:
        """Fill ``u`` for one step of ``dt`` seconds; ``J`` is the believed inertia tensor at
        the measured arm angles, ``omega_r`` the last commanded w1 - w2 + w3 - w4; while
        ``grounded`` (on the ground and not asked to climb) the vehicle must not tilt."""
