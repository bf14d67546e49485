"""The arm-angle sensors: each servo's potentiometer read by an ADC, with white noise and the
converter's step."""

from __future__ import annotations

import numpy as np

from autopilot.io import ARMS_LEN, SIGMA, Reading
from sitl.config import ArmSensors
from sitl.sensors.kernels import ErrorProcess
from sitl.sensors.sampled import SampledSensor


class ArmAngles(SampledSensor):
    """The four arm angles of ``state`` into ``reading``."""

    def __init__(self, cfg: ArmSensors, state: np.ndarray, reading: Reading,
                 rng: np.random.Generator) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        dt = self.period_us * 1e-6
        self.errors = ErrorProcess(rng, dt, np.full(ARMS_LEN, cfg.noise), np.zeros(ARMS_LEN),
                                   np.ones(ARMS_LEN))
        self._lsb = cfg.resolution
        self._state = state
        self._out = np.zeros(ARMS_LEN)

    def measure(self, t_us: int) -> np.ndarray:
        x = self._state[SIGMA] + self.errors.next()
        if self._lsb > 0.0:
            x = np.round(x / self._lsb) * self._lsb
        self._out[:] = x
        return self._out
