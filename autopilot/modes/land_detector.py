"""The land detector: the vehicle rests on the ground when it is slow and low over the ground
it last stood on, or (armed) slow while asked to be well below where it is (the ground holds
it up), and (armed) not asked to be well above, for LAND_TIME_S. Disarmed on the ground it
stays landed, its ground following the estimate (PX4's "when not armed, consider to be
landed").

The second way is PX4's (its land detector needs no height: a descent commanded and none
made): flown on an estimate, the height over the remembered ground is the estimate's, and the
EKF's vertical error (the GNSS's 2 m, the barometer's drift) is many times LAND_HEIGHT; a
vehicle on the ground then went on "landing" for half a minute, its reference sinking below
the ground and the controllers' integrals and observers winding up until it lifted off again;
or, the estimate sinking on the ground below the landing's reference, was "asked to climb"
and took off again."""

from __future__ import annotations

import math

import numpy as np

from autopilot.modes.navigator import FlightState

#: The vehicle rests on the ground below these ...
LAND_HEIGHT, LAND_SPEED = 0.12, 0.25
#: ... for this long [s].
LAND_TIME_S = 0.5
#: Armed and slow, asked to be this much lower than it is: held up by the ground; this much
#: higher: asked to climb [m]. Twice LAND_HEIGHT: in flight a slow vehicle follows its
#: reference far closer (a descent at MPC_LAND_SPEED is faster than LAND_SPEED), and on the
#: ground an estimate sinks below its landing reference by more than the 5 cm of the paper
#: world's exact state.
LAND_STALL = 2 * LAND_HEIGHT


class LandDetector:
    def __init__(self, flight: FlightState) -> None:
        self.flight = flight
        self.landed_at_us = 0  #: when it last touched down

    def update(self, t_us: int, s: np.ndarray, armed: bool, ref_z: float) -> bool:
        """One decision step; True when it has just touched down."""
        f = self.flight
        if f.landed and not armed:
            # PX4's "when not armed, consider to be landed": standing disarmed, the ground is
            # where the estimate says it is (on the EKF it walks by tens of centimetres a
            # minute; measured: "Arming denied: not landed" for 2-9 s every 40-50 s before)
            f.ground_z = float(s[2])
            f.land_since_us = None
            return False
        height = float(s[2]) - f.ground_z
        speed = math.sqrt(float(s[3]) ** 2 + float(s[4]) ** 2 + float(s[5]) ** 2)
        gap = ref_z - float(s[2])
        held_up = armed and gap < -LAND_STALL
        resting = (height < LAND_HEIGHT or held_up) and speed < LAND_SPEED and not f.taking_off
        if armed and resting:
            resting = gap <= LAND_STALL  # armed: landed only if not asked to climb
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
