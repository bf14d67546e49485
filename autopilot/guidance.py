"""Who produces the reference the controller tracks, each tick: a ``Guidance``.

On the vehicle the flight modes do (``autopilot.modes.commander``); the offline run feeds a
scenario's trajectory. The reference vector's layout is ``autopilot.reference``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from autopilot.reference import REF_LEN, REF_POS, REF_YAW


class Guidance(Protocol):
    """Produces the reference the controller tracks."""

    def update(self, t_us: int, state: np.ndarray, ref: np.ndarray) -> None:
        """Advance to simulation time ``t_us`` (the vehicle's ``state``, autopilot.io layout)
        and fill ``ref`` (REF_LEN) in place."""
        ...


class HoldHere:
    """Hold the position and yaw the vehicle had when this guidance first ran."""

    def __init__(self) -> None:
        self._held: np.ndarray | None = None

    def update(self, t_us: int, state: np.ndarray, ref: np.ndarray) -> None:
        if self._held is None:
            self._held = np.zeros(REF_LEN)
            self._held[REF_POS] = state[0:3]
            self._held[REF_YAW] = state[8]
        ref[:] = self._held
