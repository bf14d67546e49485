"""The land detector: the vehicle rests on the ground when it is low over the ground it last
stood on, slow, and (armed) not asked to climb, for LAND_TIME_S."""

from __future__ import annotations

import math

import numpy as np

from autopilot.modes.navigator import FlightState

#: The vehicle rests on the ground below these ...
LAND_HEIGHT, LAND_SPEED = 0.12, 0.25
#: ... for this long [s].
LAND_TIME_S = 0.5


class LandDetector:
    def __init__(self, flight: FlightState) -> None:
        self.flight = flight
        self.landed_at_us = 0  #: when it last touched down

    def update(self, t_us: int, s: np.ndarray, armed: bool, ref_z: float) -> bool:
        """One decision step; True when it has just touched down."""
        f = self.flight
        height = float(s[2]) - f.ground_z
        speed = math.sqrt(float(s[3]) ** 2 + float(s[4]) ** 2 + float(s[5]) ** 2)
        resting = height < LAND_HEIGHT and speed < LAND_SPEED and not f.taking_off
        if armed and resting:
            resting = ref_z <= s[2] + 0.05  # armed: landed only if not asked to climb
        if not resting:
            f.land_since_us = None
            if f.landed and (height > 2 * LAND_HEIGHT or f.taking_off):
                f.landed = False
            return False
        if f.land_since_us is None:
            f.land_since_us = t_us
        if not f.landed and (t_us - f.land_since_us) * 1e-6 >= LAND_TIME_S:
            f.landed = True
            f.landing = False
            self.landed_at_us = t_us
            f.ground_z = float(s[2])
            return True
        return False
