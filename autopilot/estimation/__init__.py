"""On-board state estimation: the error-state EKF (``ekf``, compiled in ``kernel``) that turns
the realistic world's sensor readings into the state the controllers fly on."""

from autopilot.estimation.ekf import Ekf
from autopilot.estimation.params import EKF_SPECS

__all__ = ["EKF_SPECS", "Ekf"]
