"""On-board parameters: controller gains and morphing settings, each with a name of at most 16
characters (the MAVLink PARAM protocol's limit), a unit, a default and a range. The vehicle's
table (``autopilot.vehicle.onboard_specs``) is CTL_TYPE and the registered controllers'
parameters, then the morphing manager's and the servos' below.

A refused value keeps the old one and says why; a change reaches its users (the controller,
the morphing manager) through the listeners, so that tuning from a ground station is live.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    lo: float
    hi: float
    unit: str
    doc: str
    integer: bool = False

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than 16 characters")
        if not self.lo <= self.default <= self.hi:
            raise ValueError(f"default of {self.name} is outside [{self.lo}, {self.hi}]")

    def check(self, value: float) -> str | None:
        """None when ``value`` is acceptable, else the reason it is refused."""
        if not isinstance(value, int | float) or math.isnan(value) or math.isinf(value):
            return f"{self.name}: {value!r} is not a finite number"
        if self.integer and value != int(value):
            return f"{self.name}: {value} is not an integer"
        if not self.lo <= value <= self.hi:
            return f"{self.name}: {value:g} is outside [{self.lo:g}, {self.hi:g}] {self.unit}"
        return None


#: The autopilot's own parameters (the controllers declare theirs, controllers.registry):
#: the morphing manager's and the servo PIDs'.
MORPHING_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MORPH_TIME", 0.0, 0.0, 30.0, "s",
              "default transition time of a fold (0: step set point, as fast as the servos)"),
    ParamSpec("MORPH_HOV_MRG", 0.95, 0.5, 1.0, "",
              "largest share of omega_max a configuration may need to hover"),
    ParamSpec("SRV_KP", 33.06079, 0.0, 1.0e3, "V/rad", "servo PID proportional gain (Table 3)"),
    ParamSpec("SRV_KI", 10.0, 0.0, 1.0e3, "V/(rad s)", "servo PID integral gain (Table 3)"),
    ParamSpec("SRV_KD", 0.2, 0.0, 1.0e2, "V s/rad", "servo PID derivative gain (Table 3)"),
    ParamSpec("SRV_V_MAX", 6.0, 0.1, 24.0, "V", "servo drive voltage limit"),
)

Listener = Callable[[str, float], None]


def parse_assignment(text: str, specs: Iterable[ParamSpec]) -> tuple[str, float]:
    """``NAME=VALUE`` (a command line's ``--set``) checked against ``specs``; ValueError with
    the reason when the name is unknown or the value refused."""
    name, sep, value = text.partition("=")
    if not sep:
        raise ValueError(f"{text!r} is not NAME=VALUE")
    by_name = {s.name: s for s in specs}
    if name not in by_name:
        raise ValueError(f"unknown parameter {name!r}")
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"{name}: {value!r} is not a number") from None
    reason = by_name[name].check(number)
    if reason:
        raise ValueError(reason)
    return name, number


class ParamTable:
    """An ordered, fixed table of parameters (index 0..N-1 never changes)."""

    def __init__(self, specs: Iterable[ParamSpec]) -> None:
        self.specs: tuple[ParamSpec, ...] = tuple(specs)
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        if len(self._index) != len(self.specs):
            raise ValueError("duplicate parameter names")
        self._values = [float(s.default) for s in self.specs]
        self._listeners: list[Listener] = []

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[self._index[name]]

    def index(self, name: str) -> int:
        return self._index[name]

    def spec(self, name: str) -> ParamSpec:
        return self.specs[self._index[name]]

    def items(self) -> list[tuple[str, float]]:
        return [(s.name, v) for s, v in zip(self.specs, self._values, strict=True)]

    def subscribe(self, listener: Listener) -> None:
        """Call ``listener(name, value)`` after every accepted change."""
        self._listeners.append(listener)

    def set(self, name: str, value: float) -> str | None:
        """Set a parameter; returns None when accepted, else the reason (the old value stays)."""
        if name not in self._index:
            return f"unknown parameter {name!r}"
        reason = self.spec(name).check(value)
        if reason is not None:
            return reason
        self._values[self._index[name]] = float(value)
        for listener in self._listeners:
            listener(name, float(value))
        return None

    def update(self, values: dict[str, float]) -> None:
        """Set several parameters; raises ValueError naming the first refused one."""
        for name, value in values.items():
            reason = self.set(name, value)
            if reason is not None:
                raise ValueError(reason)
