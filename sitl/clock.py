"""The sample grid of the simulation clock, shared by everything in the world that samples at
its own rate (sensors, the wind)."""

from __future__ import annotations


def next_on_grid(t_us: int, period_us: int) -> int:
    """When a sample taken at ``t_us`` is next due: the first multiple of ``period_us`` after
    it, so that a sample taken late does not shift the ones after it."""
    return t_us - t_us % period_us + period_us
