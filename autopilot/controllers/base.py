"""The controller interface and the registry that selects a controller by name.

A controller turns the sensor vector and the reference into [U1, U2, U3, U4] (thrust and body
torques about the CoG). Mixing to rotor speeds, the arms and the flight modes are not its
business. To try your own, write one module in this package with a ``Controller`` subclass
decorated with ``@register("name")`` and add the module to ``controllers/__init__.py``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np

from autopilot.controllers.kernel import D_LEN
from autopilot.params import ParamTable


class Controller(ABC):
    """Base of every controller. ``diag`` (kernel.D_LEN) carries what the telemetry reports:
    the virtual controls ux, uy, the desired attitude and the robust correction per channel."""

    name: str = ""

    def __init__(self, params: ParamTable, airframe_packed: np.ndarray) -> None:
        self.params = params
        self.af = airframe_packed
        self.diag = np.zeros(D_LEN)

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


_REGISTRY: dict[str, Callable[[ParamTable, np.ndarray], Controller]] = {}


def register(name: str) -> Callable[[type[Controller]], type[Controller]]:
    def decorate(cls: type[Controller]) -> type[Controller]:
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return decorate


def controller_names() -> list[str]:
    return list(_REGISTRY)


def make_controller(name: str, params: ParamTable, airframe_packed: np.ndarray) -> Controller:
    """The controller registered under ``name``; ValueError listing the valid names."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ValueError(
            f"unknown controller {name!r} (choose from {', '.join(_REGISTRY)})"
        ) from None
    return factory(params, airframe_packed)


def tilt_limit_rad(params: ParamTable) -> float:
    return math.radians(params["CTL_TILT_MAX"])
