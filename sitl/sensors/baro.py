"""The barometer: ISA static pressure at the vehicle's altitude above mean sea level, with
white noise, a constant offset, a linear drift and quantisation; the ISA air temperature."""

from __future__ import annotations

import numpy as np

from autopilot.atmosphere import isa_pressure, isa_temperature
from autopilot.io import BARO_PRESSURE, BARO_TEMPERATURE, Reading
from sitl.config import BaroSensor
from sitl.sensors.kernels import quantise
from sitl.sensors.sampled import SampledSensor


class Barometer(SampledSensor):
    """Pressure and temperature at ``home_alt + z`` of ``state`` into ``reading``."""

    def __init__(self, cfg: BaroSensor, state: np.ndarray, home_alt: float, reading: Reading,
                 rng: np.random.Generator) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        self.cfg, self._state, self._home_alt, self._rng = cfg, state, home_alt, rng
        self._noise = np.zeros(0)
        self._next = 0

    def measure(self, t_us: int) -> None:
        if self._next == self._noise.shape[0]:  # white noise drawn in blocks
            self._noise, self._next = self.cfg.noise * self._rng.standard_normal(1000), 0
        cfg, alt = self.cfg, self._home_alt + float(self._state[2])
        error = cfg.offset + cfg.drift_rate * t_us * 1e-6 + float(self._noise[self._next])
        self._next += 1
        self.out[BARO_PRESSURE] = quantise(isa_pressure(alt) + error, cfg.resolution, 0.0)
        self.out[BARO_TEMPERATURE] = isa_temperature(alt) + cfg.temperature_offset
