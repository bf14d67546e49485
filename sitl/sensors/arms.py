"""The arm-angle sensors: each servo's potentiometer read by an ADC, with white noise and the
converter's step."""

from __future__ import annotations

import numpy as np
from numba import njit

from autopilot.io import ARMS_LEN, Reading
from sitl.config import ArmSensors
from sitl.sensors.kernels import ErrorProcess, quantise
from sitl.sensors.sampled import SampledSensor


@njit(cache=True)
def arms_measure(s: np.ndarray, p: np.ndarray, errors: np.ndarray, out: np.ndarray) -> bool:
    """``out`` = the arm angles of the state ``s`` (SIGMA) plus the next row of ``errors``
    (``p``: the ADC step and that row), quantised. True when the block is spent."""
    k = int(p[1])
    p[1] = k + 1
    for i in range(ARMS_LEN):
        out[i] = quantise(s[16 + i] + errors[k, i], p[0], 0.0)
    return k + 1 == errors.shape[0]


class ArmAngles(SampledSensor):
    """The four arm angles of ``state`` into ``reading``."""

    def __init__(self, cfg: ArmSensors, state: np.ndarray, reading: Reading,
                 rng: np.random.Generator) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        dt = self.period_us * 1e-6
        self.errors = ErrorProcess(rng, dt, np.full(ARMS_LEN, cfg.noise), np.zeros(ARMS_LEN),
                                   np.ones(ARMS_LEN))
        self._p = np.array([cfg.resolution, 0.0])  # the ADC step, the row of the next sample
        self._state = state
        self.errors.refill()

    def measure(self, t_us: int) -> None:
        if arms_measure(self._state, self._p, self.errors.block, self.out):
            self.errors.refill()
            self._p[1] = 0
