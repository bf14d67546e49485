"""The distributions a campaign draws its parameters from, and the seeds of its flights.

Every draw comes from its own stream, seeded by (campaign seed, sample, parameter name): a
flight's parameters depend on nothing but the spec and its row, so the table is the same on
any number of workers in any order, and adding a parameter to a spec leaves the draws of the
others as they were.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

KINDS = ("normal", "uniform", "log-uniform", "choice", "fixed")
_KEYS = {
    "normal": ("mean", "std"),
    "uniform": ("low", "high"),
    "log-uniform": ("low", "high"),
    "choice": ("values",),
    "fixed": ("value",),
}


@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution; a ``relative`` draw is a factor on the base value."""

    kind: str
    args: tuple[Any, ...]
    relative: bool = False

    def draw(self, rng: np.random.Generator) -> Any:
        if self.kind == "normal":
            return float(rng.normal(self.args[0], self.args[1]))
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "log-uniform":
            return float(math.exp(rng.uniform(math.log(self.args[0]), math.log(self.args[1]))))
        if self.kind == "choice":
            values = self.args[0]
            return values[int(rng.integers(len(values)))]
        return self.args[0]

    def extremes(self) -> tuple[Any, ...]:
        """The values a spec check tries: the bounds, every choice, or a normal's mean (a
        normal draw outside the parameter's range is a flight with that error)."""
        if self.kind in ("uniform", "log-uniform"):
            return self.args
        if self.kind == "choice":
            return tuple(self.args[0])
        return self.args[:1]

    @property
    def numeric(self) -> bool:
        return all(_number(v) for v in self.extremes())


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _category(value: Any) -> str | None:
    if isinstance(value, bool):
        return "bool"
    if _number(value):
        return "number" if math.isfinite(value) else None
    return "str" if isinstance(value, str) else None


def _finite(name: str, value: Any) -> float:
    if not _number(value) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def parse_distribution(entry: Any) -> Distribution:
    """A Distribution from its spec table, e.g. ``{dist = "uniform", low = 0.8, high = 1.2,
    relative = true}``; ValueError saying what is wrong."""
    if not isinstance(entry, dict):
        raise ValueError(f"must be a table {{dist = ...}}, got {entry!r}")
    kind = entry.get("dist")
    if kind not in KINDS:
        raise ValueError(f"dist must be one of {', '.join(KINDS)}, got {kind!r}")
    relative = entry.get("relative", False)
    if not isinstance(relative, bool):
        raise ValueError(f"relative must be true or false, got {relative!r}")
    expected = set(_KEYS[kind])
    given = set(entry) - {"dist", "relative"}
    if given != expected:
        raise ValueError(f"dist = {kind!r} takes {', '.join(_KEYS[kind])} "
                         f"(got {', '.join(sorted(given)) or 'nothing'})")
    if kind == "choice":
        values = entry["values"]
        if not isinstance(values, list) or not values:
            raise ValueError("values must be a non-empty list")
        if len({_category(v) for v in values}) != 1 or _category(values[0]) is None:
            raise ValueError(f"values must be all numbers, all strings or all booleans, "
                             f"got {values!r}")
        args: tuple[Any, ...] = (tuple(float(v) if _number(v) else v for v in values),)
    elif kind == "fixed":
        value = entry["value"]
        if _category(value) is None:
            raise ValueError(f"value must be a finite number, a string or a boolean, "
                             f"got {value!r}")
        args = (float(value) if _number(value) else value,)
    else:
        a, b = (_finite(k, entry[k]) for k in _KEYS[kind])
        if kind == "normal" and b < 0:
            raise ValueError(f"std must not be negative, got {b:g}")
        if kind != "normal" and not a <= b:
            raise ValueError(f"low must not exceed high ({a:g} > {b:g})")
        if kind == "log-uniform" and a <= 0:
            raise ValueError(f"log-uniform needs low > 0, got {a:g}")
        args = (a, b)
    dist = Distribution(kind, args, relative)
    if relative and not dist.numeric:
        raise ValueError("relative needs numbers (factors on the base value)")
    return dist


def _stream(*words: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(list(words)))


def draw_sample(seed: int, sample: int, parameters: dict[str, Distribution]) -> dict[str, Any]:
    """The drawn value of every parameter for one sample of the campaign."""
    return {key: dist.draw(_stream(seed, sample, zlib.crc32(key.encode())))
            for key, dist in parameters.items()}


def flight_seed(seed: int, sample: int) -> int:
    """The world's seed (its random disturbance) for one sample: from the campaign's seed."""
    return int(np.random.SeedSequence([seed, sample]).generate_state(1, np.uint32)[0])
