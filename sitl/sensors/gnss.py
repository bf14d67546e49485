"""The GNSS receiver: position and velocity with first-order Gauss-Markov errors, reported as
WGS84 latitude/longitude (the tangent plane around home of ``autopilot.frames``), altitude
AMSL and NED velocity in the receiver's units, after its latency, with its accuracy, fix type
and satellite count."""

from __future__ import annotations

import numpy as np

from autopilot.frames import ENU_TO_NED, TangentPlane
from autopilot.io import (
    GPS_ALT,
    GPS_EPH,
    GPS_EPV,
    GPS_FIX,
    GPS_LAT,
    GPS_LON,
    GPS_SATS,
    GPS_VEL_NED,
    POS,
    VEL,
    Reading,
)
from autopilot.mavlink.dialect import mavlink
from sitl.config import GpsSensor
from sitl.sensors.kernels import ErrorProcess
from sitl.sensors.sampled import SampledSensor

#: A fix takes at least this many satellites (PX4's GPS simulator: SIM_GPS_USED >= 4).
MIN_SATELLITES = 4
#: The receiver's units (u-blox UBX-NAV-PVT): 1e-7 deg, 1 mm, 1 mm/s.
DEG_LSB, ALT_LSB, VEL_LSB = 1e-7, 1e-3, 1e-3


class Gnss(SampledSensor):
    """The receiver's solution of ``state`` into ``reading``."""

    def __init__(self, cfg: GpsSensor, state: np.ndarray, home: tuple[float, float, float],
                 reading: Reading, rng: np.random.Generator) -> None:
        super().__init__(reading, cfg.rate, cfg.latency)
        dt = self.period_us * 1e-6
        h, v = cfg.position_sigma_h, cfg.position_sigma_v
        vh, vv = cfg.velocity_sigma_h, cfg.velocity_sigma_v
        # ENU position errors then ENU velocity errors, no white part
        self.errors = ErrorProcess(rng, dt, np.zeros(6), np.array([h, h, v, vh, vh, vv]),
                                   np.repeat([cfg.position_tau, cfg.velocity_tau], 3))
        self.plane = TangentPlane(*home)
        self._state = state
        self.out[GPS_EPH], self.out[GPS_EPV] = cfg.eph, cfg.epv
        self.out[GPS_SATS] = cfg.satellites
        self.out[GPS_FIX] = (mavlink.GPS_FIX_TYPE_3D_FIX if cfg.satellites >= MIN_SATELLITES
                              else mavlink.GPS_FIX_TYPE_NO_FIX)

    def measure(self, t_us: int) -> None:
        err = self.errors.block[self.errors.take()]
        east, north, up = (self._state[POS] + err[0:3]).tolist()
        lat, lon, alt = self.plane.to_global(east, north, up)
        out = self.out
        out[GPS_LAT], out[GPS_LON] = round(lat / DEG_LSB) * DEG_LSB, round(lon / DEG_LSB) * DEG_LSB
        out[GPS_ALT] = round(alt / ALT_LSB) * ALT_LSB
        out[GPS_VEL_NED] = np.round(ENU_TO_NED @ (self._state[VEL] + err[3:6]) / VEL_LSB) * VEL_LSB
