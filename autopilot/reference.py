"""What the controller tracks: the reference vector, and who produces it each tick.

The offline run feeds a scenario trajectory; on the vehicle the flight modes (Takeoff, Hold,
Offboard, Mission, ...) do. Either is a ``Guidance``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

# Reference vector layout: world ENU, SI units.
REF_POS = slice(0, 3)  #: desired CoG position [m]
REF_VEL = slice(3, 6)  #: desired velocity [m/s]
REF_ACC = slice(6, 9)  #: desired acceleration (feed-forward) [m/s^2]
REF_YAW = 9  #: desired yaw [rad]
REF_YAW_RATE = 10  #: desired yaw rate [rad/s]
REF_YAW_ACC = 11  #: desired yaw acceleration [rad/s^2]
REF_LEN = 12


class Guidance(Protocol):
    """Produces the reference the controller tracks."""

    def reference(self, t_us: int, sensors: np.ndarray, ref: np.ndarray) -> None:
        """Fill ``ref`` (REF_LEN) in place for simulation time ``t_us``."""
        ...


class HoldHere:
    """Hold the position and yaw the vehicle had when this guidance first ran."""

    def __init__(self) -> None:
        self._held: np.ndarray | None = None

    def reference(self, t_us: int, sensors: np.ndarray, ref: np.ndarray) -> None:
        if self._held is None:
            self._held = np.zeros(REF_LEN)
            self._held[REF_POS] = sensors[0:3]
            self._held[REF_YAW] = sensors[8]
        ref[:] = self._held
