"""Physical ranges of the world's parameters: each field of the airframe and of the simulated
world's sections (``sitl.config``) declares the interval a real vehicle of this kind can have,
and a value outside it is refused with one line naming the field, the value and the interval.

The ranges keep a typo (a drag of 1e4 instead of 1e-4) from reaching the integrator; they do not
promise that every combination inside them is numerically tame, which the plant's divergence
guard (``sitl.plant``) covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Range:
    """A closed interval [lo, hi] in ``unit``."""

    lo: float
    hi: float
    unit: str = ""

    def text(self) -> str:
        return f"[{self.lo:g}, {self.hi:g}]" + (f" {self.unit}" if self.unit else "")


def check_number(section: str, name: str, value: Any, rng: Range | None = None) -> None:
    """ValueError naming ``section.name`` unless ``value`` is a finite number inside ``rng``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{section}.{name} must be a finite number, got {value!r}")
    if rng is not None and not rng.lo <= value <= rng.hi:
        raise ValueError(f"{section}.{name} = {value:g} is outside its physical range "
                         f"{rng.text()}")


def check_fields(section: str, obj: Any, ranges: dict[str, Range]) -> None:
    """Every field of ``obj`` named in ``ranges`` (a number or a sequence of them) in range."""
    for name, rng in ranges.items():
        value = getattr(obj, name)
        for v in value if isinstance(value, tuple | list) else (value,):
            check_number(section, name, v, rng)
