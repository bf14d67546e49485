"""The IMU: gyro (body rates) and accelerometer (specific force, the mean over the last tick)
with white noise, a turn-on bias, a Gauss-Markov in-run bias, quantisation and full scale."""

from __future__ import annotations

import numpy as np
from numba import njit

from autopilot.io import IMU_LEN, VEL, Reading
from sitl.config import ImuSensor
from sitl.sensors.kernels import ErrorProcess, body_from_world, quantise
from sitl.sensors.sampled import SampledSensor

# Converter settings vector of imu_measure.
_G_LSB, _G_FS, _A_LSB, _A_FS, _GRAVITY, _DT = range(6)


@njit(cache=True)
def imu_measure(s: np.ndarray, v_prev: np.ndarray, err: np.ndarray, p: np.ndarray,
                out: np.ndarray) -> None:
    """``out`` = gyro and accelerometer (IMU_* layout, body FLU) of the state ``s``: the
    rates, and the specific force R^T (dv/dt + g e3), dv/dt over the last tick (``v_prev``:
    the velocity one tick before), each plus its error ``err``, clipped and quantised."""
    dt = p[_DT]
    fx, fy = (s[3] - v_prev[0]) / dt, (s[4] - v_prev[1]) / dt
    fz = (s[5] - v_prev[2]) / dt + p[_GRAVITY]
    ax, ay, az = body_from_world(s[6], s[7], s[8], fx, fy, fz)
    for i in range(3):
        out[i] = quantise(s[9 + i] + err[i], p[_G_LSB], p[_G_FS])
    out[3] = quantise(ax + err[3], p[_A_LSB], p[_A_FS])
    out[4] = quantise(ay + err[4], p[_A_LSB], p[_A_FS])
    out[5] = quantise(az + err[5], p[_A_LSB], p[_A_FS])


class Imu(SampledSensor):
    """Gyro and accelerometer of ``state`` (the plant's array) into ``reading``."""

    def __init__(self, cfg: ImuSensor, state: np.ndarray, gravity: float, reading: Reading,
                 rng: np.random.Generator, tick_s: float = 1e-3) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        dt = self.period_us * 1e-6
        # white sigma per sample: the noise density over the sample's bandwidth (N / sqrt(dt))
        white = np.repeat([cfg.gyro_noise_density, cfg.accel_noise_density], 3) / np.sqrt(dt)
        self.errors = ErrorProcess(
            rng, dt, white,
            np.repeat([cfg.gyro_bias_instability, cfg.accel_bias_instability], 3),
            np.repeat([cfg.gyro_bias_tau, cfg.accel_bias_tau], 3),
            np.repeat([cfg.gyro_turn_on_bias, cfg.accel_turn_on_bias], 3))
        self._p = np.array([cfg.gyro_resolution, cfg.gyro_range, cfg.accel_resolution,
                            cfg.accel_range, gravity, tick_s])
        self._state = state
        self._v_prev = state[VEL].copy()
        self._out = np.zeros(IMU_LEN)

    def measure(self, t_us: int) -> np.ndarray:
        imu_measure(self._state, self._v_prev, self.errors.next(), self._p, self._out)
        return self._out

    def sample(self, t_us: int) -> None:
        super().sample(t_us)
        self._v_prev[:] = self._state[VEL]  # every tick: the accelerometer's last tick
