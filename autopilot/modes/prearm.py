"""The pre-arm checks: why arming would be refused now, whatever the mode."""

from __future__ import annotations

import math

import numpy as np

from autopilot.airframe import Airframe
from autopilot.allocation import hover_feasible
from autopilot.io import SIGMA
from autopilot.morphing import FoldState, MorphingManager

#: Arming needs the vehicle this level [rad].
ARM_TILT = math.radians(20.0)


def prearm_problem(s: np.ndarray | None, crashed: bool, landed: bool, arms: MorphingManager,
                   airframe: Airframe, hover_margin: float,
                  estimator: str | None = None) -> str | None:
    """None when arming would be allowed, else the reason it is refused; ``estimator`` is the
    estimator's own check (``Ekf.prearm_problem``; None when flying on the exact state)."""
    if crashed:
        return "vehicle crashed"
    if estimator is not None:  # before the state: PX4 names the estimator's problem first
        return estimator
    if s is None:
        return "no sensor data yet"
    if not landed:
        return "not landed"
    if abs(s[6]) > ARM_TILT or abs(s[7]) > ARM_TILT:
        return "vehicle not level"
    if arms.state is FoldState.MOVING:
        return "arms are moving"
    ok, why = hover_feasible(np.asarray(s[SIGMA]), airframe, hover_margin)
    if not ok:
        return f"cannot hover with the arms where they are ({why})"
    return None
