"""Motion capture / vision: the CoG position and the attitude with white noise, at the lab
system's rate and latency."""

from __future__ import annotations

import numpy as np

from autopilot.frames import wrap_pi
from autopilot.io import EULER, POS, VISION_EULER, VISION_POS, Reading
from sitl.config import VisionSensor
from sitl.sensors.kernels import ErrorProcess
from sitl.sensors.sampled import SampledSensor


class Vision(SampledSensor):
    """Position and ZYX Euler angles of ``state`` into ``reading``."""

    def __init__(self, cfg: VisionSensor, state: np.ndarray, reading: Reading,
                 rng: np.random.Generator) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        dt = self.period_us * 1e-6
        white = np.repeat([cfg.position_sigma, cfg.attitude_sigma], 3)
        self.errors = ErrorProcess(rng, dt, white, np.zeros(6), np.ones(6))
        self._state = state

    def measure(self, t_us: int) -> None:
        err = self.errors.block[self.errors.take()]
        self.out[VISION_POS] = self._state[POS] + err[0:3]
        self.out[VISION_EULER] = self._state[EULER] + err[3:6]
        self.out[VISION_EULER.stop - 1] = wrap_pi(float(self.out[VISION_EULER.stop - 1]))  # yaw
