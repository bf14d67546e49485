"""Sensor readings synthesised from a known truth, for the estimator's tests only (the
product's sensor models live in ``sitl``): white noise and a constant bias on the IMU, white
noise on GNSS and barometer, the GNSS delivered GPS_DELAY_US late and stamped with the time
measured (as ``sitl.sensors``) or, ``arrival_stamps``, when it arrives (as PX4's drivers
stamp it). Two truths: an analytic
trajectory (``TrajectorySensors``) and the plant of a loop (``PlantSensors``, which also keeps
the paper world's readings: the exact state, battery)."""

from __future__ import annotations

import collections
import math

import numpy as np

from autopilot.frames import NED_TO_ENU, TangentPlane, rot_zyx
from autopilot.geomag import ONBOARD_YEAR, wmm_field_ned
from autopilot.io import SensorInput
from autopilot.wire import DEFAULT_HOME
from sitl.sensors import PaperSensors

G = 9.81
GYRO_SD, ACCEL_SD = 0.003, 0.03  # per 1 kHz sample
GYRO_BIAS, ACCEL_BIAS = np.array([0.01, -0.02, 0.015]), np.array([0.1, -0.05, 0.08])
GPS_POS_SD, GPS_VEL_SD, BARO_SD, MAG_SD = 0.3, 0.05, 0.1, 0.005
GPS_PERIOD_US, GPS_DELAY_US, BARO_PERIOD_US, MAG_PERIOD_US = 200_000, 110_000, 20_000, 20_000


def trajectory(t: float, moving: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, acceleration, Euler angles) at ``t``: at rest at 1 m, or a circle
    of 3 m at 0.4 rad/s with a climb, rolling, pitching and yawing."""
    if not moving:
        z3 = np.zeros(3)
        return np.array([0.5, -0.2, 1.0]), z3, z3.copy(), np.array([0.02, -0.01, 0.7])
    w, r = 0.4, 3.0
    p = np.array([r * math.cos(w * t), r * math.sin(w * t), 1.0 + 0.2 * math.sin(0.3 * t)])
    v = np.array([-r * w * math.sin(w * t), r * w * math.cos(w * t), 0.06 * math.cos(0.3 * t)])
    a = np.array([-r * w * w * math.cos(w * t), -r * w * w * math.sin(w * t),
                  -0.018 * math.sin(0.3 * t)])
    e = np.array([0.1 * math.sin(0.7 * t), 0.08 * math.cos(0.5 * t), 0.5 * math.sin(0.2 * t)])
    return p, v, a, e


def euler_rates_to_body(e: np.ndarray, de: np.ndarray) -> np.ndarray:
    phi, th = e[0], e[1]
    return np.array([de[0] - math.sin(th) * de[2],
                     math.cos(phi) * de[1] + math.sin(phi) * math.cos(th) * de[2],
                     -math.sin(phi) * de[1] + math.cos(phi) * math.cos(th) * de[2]])


class _Writer:
    """Writes the IMU, barometer, GNSS and magnetometer (the World Magnetic Model's field at
    home, the one the vehicle looks its declination up in) readings."""

    def __init__(self, inputs: SensorInput, seed: int, sats: int = 10,
                 arrival_stamps: bool = False) -> None:
        self.inputs = inputs
        self.arrival_stamps = arrival_stamps
        self.rng = np.random.default_rng(seed)
        self.mag_rng = self.rng
        self.plane = TangentPlane(*DEFAULT_HOME)
        self.field_enu = NED_TO_ENU @ wmm_field_ned(*DEFAULT_HOME, ONBOARD_YEAR)
        self.sats = sats
        self._past: collections.deque = collections.deque()

    def write(self, t_us: int, p, v, a, e, rates) -> None:  # noqa: ANN001
        rng, s = self.rng, self.inputs
        R = rot_zyx(*e)
        f = R.T @ (a + np.array([0.0, 0.0, G]))
        s.imu.write(t_us, np.concatenate([rates + GYRO_BIAS + rng.normal(0, GYRO_SD, 3),
                                          f + ACCEL_BIAS + rng.normal(0, ACCEL_SD, 3)]))
        if t_us % MAG_PERIOD_US == 0:
            s.mag.write(t_us, R.T @ self.field_enu + self.mag_rng.normal(0, MAG_SD, 3))
        if t_us % BARO_PERIOD_US == 0:
            h = p[2] + DEFAULT_HOME[2] + rng.normal(0, BARO_SD)
            s.baro.write(t_us, np.array([101325.0 * (1 - h / 44330.77) ** (1 / 0.190263), 20.0]))
        self._past.append((t_us, p.copy(), v.copy()))
        while self._past and self._past[0][0] < t_us - GPS_DELAY_US:
            self._past.popleft()
        if t_us % GPS_PERIOD_US == 0 and self._past[0][0] == t_us - GPS_DELAY_US:
            _, pm, vm = self._past[0]
            pm = pm + rng.normal(0, GPS_POS_SD, 3)
            vm = vm + rng.normal(0, GPS_VEL_SD, 3)
            lat, lon, alt = self.plane.to_global(*pm)
            stamp = t_us if self.arrival_stamps else t_us - GPS_DELAY_US
            s.gps.write(stamp, np.array([lat, lon, alt, vm[1], vm[0], -vm[2],
                                        GPS_POS_SD, GPS_POS_SD * 1.5, 3, self.sats]))


class TrajectorySensors(_Writer):
    """Readings of the analytic ``trajectory``."""

    def __init__(self, inputs: SensorInput, moving: bool, seed: int = 0,
                 arrival_stamps: bool = False) -> None:
        super().__init__(inputs, seed, arrival_stamps=arrival_stamps)
        self.moving = moving

    def truth(self, t_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, v, _, e = trajectory(t_us * 1e-6, self.moving)
        return p, v, e

    def sample(self, t_us: int) -> None:
        t, h = t_us * 1e-6, 1e-5
        p, v, a, e = trajectory(t, self.moving)
        de = (trajectory(t + h, self.moving)[3] - trajectory(t - h, self.moving)[3]) / (2 * h)
        self.write(t_us, p, v, a, e, euler_rates_to_body(e, de))
        self.inputs.arms.write(t_us, np.zeros(4))


class PlantSensors(_Writer):
    """The paper world's sensors of ``plant`` plus readings of its state (the acceleration
    the backward difference of its velocity, the arm angles exact)."""

    def __init__(self, plant, inputs: SensorInput, seed: int = 0, sats: int = 10) -> None:  # noqa: ANN001
        super().__init__(inputs, seed, sats)
        self.paper = PaperSensors(plant, inputs, exact_mag=False)
        # the magnetometer on a stream of its own: the GNSS and barometer draws stay those of
        # the paper magnetometer's days (the arming tests stand on the ground on them)
        self.mag_rng = np.random.default_rng([seed, 1])
        self.plant = plant
        self._v_prev: np.ndarray | None = None
        self._t_prev = 0

    def sample(self, t_us: int) -> None:
        self.paper.sample(t_us)
        s = self.plant.state
        v = s[3:6].copy()
        dt = (t_us - self._t_prev) * 1e-6
        a = np.zeros(3) if self._v_prev is None or dt <= 0 else (v - self._v_prev) / dt
        self._v_prev, self._t_prev = v, t_us
        self.write(t_us, s[0:3].copy(), v, a, s[6:9].copy(), s[9:12].copy())
        self.inputs.arms.write(t_us, s[16:20])
