"""The paper's two scenarios as data (model-spec §10; the paper gives no numbers).

The offline run flies them by feeding ``reference`` to the autopilot and the fold schedule to
its morphing manager; the mission scripts turn the same waypoints, timings and fold points into
a MAVLink mission. Change them here and both follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from autopilot.modes.trajectory import evaluate as evaluate_segment
from sitl.config import Initial

Vec3 = tuple[float, float, float]


@njit(cache=True)
def quintic(tau: float) -> tuple[float, float, float]:
    """Minimum-jerk blend s(tau) on [0, 1] with zero rate and acceleration at both ends:
    (s, ds/dtau, d2s/dtau2)."""
    tau = min(max(tau, 0.0), 1.0)
    t2, t3 = tau * tau, tau * tau * tau
    return (10 * t3 - 15 * t2 * t2 + 6 * t3 * t2,
            30 * t2 - 60 * t3 + 30 * t2 * t2,
            60 * tau - 180 * t2 + 120 * t3)


@njit(cache=True)
def legs_reference(t: float, legs: np.ndarray, ref: np.ndarray) -> None:
    """Fill ``ref`` at time ``t`` from a table of straight legs, one row each: start time,
    duration, begin (3), end - begin (3); quintic blends; after the last leg, hold its end."""
    ref[:] = 0.0
    n = legs.shape[0]
    for i in range(n):
        t0, T = legs[i, 0], legs[i, 1]
        if t < t0 + T or i == n - 1:
            s, ds, dds = quintic((t - t0) / T)
            if t >= t0 + T:
                ds = dds = 0.0
            for k in range(3):
                ref[k] = legs[i, 2 + k] + s * legs[i, 5 + k]
                ref[3 + k] = ds / T * legs[i, 5 + k]
                ref[6 + k] = dds / (T * T) * legs[i, 5 + k]
            return


@njit(cache=True)
def circle_reference(t: float, radius: float, w: float, altitude: float,
                     ref: np.ndarray) -> None:
    c, s = math.cos(w * t), math.sin(w * t)
    ref[:] = 0.0
    ref[0], ref[1], ref[2] = radius * c, radius * s, altitude
    ref[3], ref[4] = -radius * w * s, radius * w * c
    ref[6], ref[7] = -radius * w * w * c, -radius * w * w * s


#: How a reference is made (``reference_at``): a scenario's straight legs or circle, or a
#: flight mode's trajectory segment (``autopilot.modes.trajectory``, in the place of the circle).
GUIDE_LEGS, GUIDE_CIRCLE, GUIDE_SEGMENT = 0, 1, 2


@njit(cache=True)
def reference_at(t: float, kind: int, legs: np.ndarray, circle: np.ndarray,
                 ref: np.ndarray) -> None:
    """Fill ``ref`` at time ``t`` [s] from a scenario's ``guide`` (kind, legs table, circle's
    radius, angular rate and altitude): what both the per-tick guidance and the compiled
    whole-flight driver call. GUIDE_SEGMENT: ``circle`` is a flight mode's segment, evaluated
    as its navigator evaluates it."""
    if kind == GUIDE_LEGS:
        legs_reference(t, legs, ref)
    elif kind == GUIDE_CIRCLE:
        circle_reference(t, circle[0], circle[1], circle[2], ref)
    else:
        evaluate_segment(circle, t, ref)


_NO_LEGS, _NO_CIRCLE = np.zeros((1, 8)), np.zeros(3)


@dataclass(frozen=True)
class Segment:
    """A straight leg to ``end``, flown in ``duration_s`` by a quintic blend, in configuration
    ``config`` (switched to at the start of the leg)."""

    end: Vec3
    duration_s: float
    config: str


@dataclass(frozen=True)
class WaypointScenario:
    name: str
    start: Vec3
    segments: tuple[Segment, ...]
    description: str = ""

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.segments)

    @property
    def initial(self) -> Initial:
        return Initial(position=self.start, configuration=self.segments[0].config)

    @property
    def fold_schedule(self) -> tuple[tuple[float, str], ...]:
        """(time, configuration) of every change of configuration."""
        out, t, current = [], 0.0, self.segments[0].config
        for segment in self.segments:
            if segment.config != current:
                out.append((t, segment.config))
                current = segment.config
            t += segment.duration_s
        return tuple(out)

    @cached_property
    def legs(self) -> np.ndarray:
        """The legs as legs_reference's table."""
        rows, t0, begin = [], 0.0, self.start
        for segment in self.segments:
            delta = [e - b for e, b in zip(segment.end, begin, strict=True)]
            rows.append([t0, segment.duration_s, *begin, *delta])
            t0, begin = t0 + segment.duration_s, segment.end
        return np.array(rows, dtype=np.float64)

    @cached_property
    def guide(self) -> tuple[int, np.ndarray, np.ndarray]:
        """``reference_at``'s description of this trajectory."""
        return GUIDE_LEGS, self.legs, _NO_CIRCLE

    def reference(self, t: float, ref: np.ndarray) -> None:
        """Fill the autopilot.reference vector at time ``t`` [s]."""
        reference_at(t, *self.guide, ref)


@dataclass(frozen=True)
class CircleScenario:
    name: str
    radius: float
    period_s: float
    altitude: float
    duration_s: float
    config: str = "X"
    description: str = ""

    @property
    def initial(self) -> Initial:
        w = 2 * math.pi / self.period_s
        return Initial(
            position=(self.radius, 0.0, self.altitude),
            velocity=(0.0, self.radius * w, 0.0),
            configuration=self.config,
        )

    @property
    def fold_schedule(self) -> tuple[tuple[float, str], ...]:
        return ()

    @cached_property
    def guide(self) -> tuple[int, np.ndarray, np.ndarray]:
        """``reference_at``'s description of this trajectory."""
        return GUIDE_CIRCLE, _NO_LEGS, np.array(
            [self.radius, 2 * math.pi / self.period_s, self.altitude])

    def reference(self, t: float, ref: np.ndarray) -> None:
        """Fill the autopilot.reference vector at time ``t`` [s]."""
        reference_at(t, *self.guide, ref)


Scenario = WaypointScenario | CircleScenario

SQUARE = WaypointScenario(
    name="square",
    start=(0.0, 0.0, 0.0),
    segments=(
        Segment((0.0, 0.0, 2.0), 10.0, "X"),  # ascent
        Segment((2.0, 0.0, 2.0), 10.0, "Y"),  # side 1
        Segment((2.0, 2.0, 2.0), 10.0, "YI"),  # side 2
        Segment((0.0, 2.0, 2.0), 10.0, "H"),  # side 3
        Segment((0.0, 0.0, 2.0), 10.0, "T"),  # side 4
        Segment((0.0, 0.0, 0.0), 10.0, "O"),  # descent
    ),
    description="scenario 1: 2 m square at 2 m, X->Y->YI->H->T->O at the corners (60 s)",
)

CIRCLE = CircleScenario(
    name="circle",
    radius=1.5,
    period_s=20.0,
    altitude=2.0,
    duration_s=40.0,
    description="scenario 2: circle R 1.5 m at 2 m, 20 s per lap, two laps, X (40 s)",
)

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (SQUARE, CIRCLE)}


def scenario(name: str) -> Scenario:
    """The scenario called ``name``; ValueError listing the valid ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise ValueError(
            f"unknown scenario {name!r} (choose from {', '.join(SCENARIOS)})"
        ) from None
