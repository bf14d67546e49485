"""The magnetometer: the World Magnetic Model's field (``autopilot.geomag``) at the home
position, turned into the body frame, plus a hard-iron offset, white noise, a Gauss-Markov
bias and quantisation."""

from __future__ import annotations

import numpy as np

from autopilot.frames import NED_TO_ENU
from autopilot.geomag import wmm_field_ned
from autopilot.io import EULER, Reading
from sitl.config import MagSensor
from sitl.sensors.kernels import ErrorProcess, body_from_world, quantise
from sitl.sensors.sampled import SampledSensor


class Magnetometer(SampledSensor):
    """The field of ``home`` (lat, lon, alt) in the body frame of ``state`` into ``reading``."""

    def __init__(self, cfg: MagSensor, state: np.ndarray, home: tuple[float, float, float],
                 reading: Reading, rng: np.random.Generator) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        dt = self.period_us * 1e-6
        self.field_enu = (NED_TO_ENU @ wmm_field_ned(*home, cfg.wmm_year)).tolist()
        self.errors = ErrorProcess(rng, dt, np.full(3, cfg.noise_density / np.sqrt(dt)),
                                   np.full(3, cfg.bias_instability), np.full(3, cfg.bias_tau))
        self.cfg, self._state = cfg, state
        self._offset = np.array(cfg.offset)

    def measure(self, t_us: int) -> None:
        roll, pitch, yaw = self._state[EULER].tolist()
        body = body_from_world(roll, pitch, yaw, *self.field_enu)
        err = (self.errors.block[self.errors.take()] + self._offset).tolist()
        lsb = self.cfg.resolution
        for i in range(3):
            self.out[i] = quantise(body[i] + err[i], lsb, 0.0)
