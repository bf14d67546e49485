"""The IMU: gyro (body rates) and accelerometer (specific force, the mean over the sample
interval) with white noise, a turn-on bias, a Gauss-Markov in-run bias, quantisation and full
scale."""

from __future__ import annotations

import numpy as np
from numba import njit

from autopilot.io import VEL, Reading
from sitl.config import ImuSensor
from sitl.sensors.kernels import ErrorProcess, body_from_world, quantise
from sitl.sensors.sampled import SampledSensor

# Workspace of imu_measure: converter settings, gravity, sample interval, the velocity at the
# last sample, the row of the error block for the next sample.
_G_LSB, _G_FS, _A_LSB, _A_FS, _GRAVITY, _DT, _V_PREV, _ROW = 0, 1, 2, 3, 4, 5, 6, 9
_WS_LEN = 10


@njit(cache=True)
def imu_measure(s: np.ndarray, p: np.ndarray, errors: np.ndarray, out: np.ndarray) -> bool:
    """``out`` = gyro and accelerometer (IMU_* layout, body FLU) of the state ``s``: the
    rates, and the specific force R^T (dv/dt + g e3) with dv/dt the mean since the last
    sample, each plus its error (the next row of ``errors``), quantised and clipped. True when
    the block of errors is spent."""
    dt, v = p[_DT], _V_PREV
    fx, fy = (s[3] - p[v]) / dt, (s[4] - p[v + 1]) / dt
    fz = (s[5] - p[v + 2]) / dt + p[_GRAVITY]
    p[v], p[v + 1], p[v + 2] = s[3], s[4], s[5]
    k = int(p[_ROW])
    p[_ROW] = k + 1
    ax, ay, az = body_from_world(s[6], s[7], s[8], fx, fy, fz)
    for i in range(3):
        out[i] = quantise(s[9 + i] + errors[k, i], p[_G_LSB], p[_G_FS])
    out[3] = quantise(ax + errors[k, 3], p[_A_LSB], p[_A_FS])
    out[4] = quantise(ay + errors[k, 4], p[_A_LSB], p[_A_FS])
    out[5] = quantise(az + errors[k, 5], p[_A_LSB], p[_A_FS])
    return k + 1 == errors.shape[0]


class Imu(SampledSensor):
    """Gyro and accelerometer of ``state`` (the plant's array) into ``reading``."""

    def __init__(self, cfg: ImuSensor, state: np.ndarray, gravity: float, reading: Reading,
                 rng: np.random.Generator) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        dt = self.period_us * 1e-6
        # white sigma per sample: the noise density over the sample's bandwidth (N / sqrt(dt))
        white = np.repeat([cfg.gyro_noise_density, cfg.accel_noise_density], 3) / np.sqrt(dt)
        self.errors = ErrorProcess(
            rng, dt, white,
            np.repeat([cfg.gyro_bias_instability, cfg.accel_bias_instability], 3),
            np.repeat([cfg.gyro_bias_tau, cfg.accel_bias_tau], 3),
            np.repeat([cfg.gyro_turn_on_bias, cfg.accel_turn_on_bias], 3))
        self._p = np.zeros(_WS_LEN)
        self._p[:_V_PREV] = (cfg.gyro_resolution, cfg.gyro_range, cfg.accel_resolution,
                             cfg.accel_range, gravity, dt)
        self._p[_V_PREV:_ROW] = state[VEL]
        self._state = state
        self.errors.refill()

    def measure(self, t_us: int) -> None:
        if imu_measure(self._state, self._p, self.errors.block, self.out):
            self.errors.refill()
            self._p[_ROW] = 0
