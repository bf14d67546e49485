"""The autopilot's boundary with the hardware: its sensor input and its actuator output.

The world (``sitl``) writes each sensor's samples into the autopilot's ``SensorInput`` after
every plant step, as a vehicle's drivers would; the autopilot reads only that. One reading per
sensor, each with the simulation time of its last sample. The exact-state reading uses the
state layout below, which the plant keeps its state in too: the paper world's state sensor
copies it whole. A realistic world adds readings (IMU, barometer, GPS, ...) beside these and an
estimator on board turns them into the state the controllers fly on.
"""

from __future__ import annotations

import numpy as np

# State layout (the exact-state reading, the plant's state), float64, SI units, the paper's
# frames: world x east, y north, z up; body x forward, y left, z up; ZYX Euler angles.
POS = slice(0, 3)  #: CoG position in the world [m]
VEL = slice(3, 6)  #: CoG velocity in the world [m/s]
EULER = slice(6, 9)  #: roll phi, pitch theta, yaw psi [rad]
RATES = slice(9, 12)  #: body angular rates p, q, r [rad/s]
OMEGA = slice(12, 16)  #: rotor speeds [rad/s]
SIGMA = slice(16, 20)  #: arm angles (servo encoders) [rad]
SIGMA_RATE = slice(20, 24)  #: arm angular rates [rad/s]
STATE_LEN = 24

# Battery monitor reading (as a smart battery reports it).
BAT_VOLTAGE, BAT_CURRENT = 0, 1  #: pack voltage [V], current drawn [A]
BAT_CONSUMED, BAT_REMAINING = 2, 3  #: charge used [mAh], share of the capacity left (0..1)
BAT_LEN = 4
#: Magnetometer reading: the field in the body frame (FLU) [gauss].
MAG_LEN = 3

# The realistic world's readings (written by ``sitl.sensors``; the paper world leaves them at
# t_us = -1). Body vectors are FLU, world vectors ENU, as the state layout.
#: IMU: angular rate [rad/s] and specific force (acceleration minus gravity) [m/s^2], body FLU.
IMU_GYRO, IMU_ACCEL = slice(0, 3), slice(3, 6)
IMU_LEN = 6
#: Barometer: static pressure [Pa] and temperature [degC].
BARO_PRESSURE, BARO_TEMPERATURE = 0, 1
BARO_LEN = 2
#: GNSS receiver: WGS84 latitude and longitude [deg], altitude AMSL [m], velocity NED [m/s]
#: (as the receiver reports it), horizontal and vertical accuracy [m], fix type (GPS_FIX_TYPE),
#: satellites used.
GPS_LAT, GPS_LON, GPS_ALT = 0, 1, 2
GPS_VEL_NED = slice(3, 6)
GPS_EPH, GPS_EPV, GPS_FIX, GPS_SATS = 6, 7, 8, 9
GPS_LEN = 10
#: Motion capture / vision position: CoG position [m] world ENU and ZYX Euler angles [rad].
VISION_POS, VISION_EULER = slice(0, 3), slice(3, 6)
VISION_LEN = 6
#: Arm-angle sensors (the servo potentiometers) [rad].
ARMS_LEN = 4

# Actuator command vector layout, float64.
CMD_OMEGA = slice(0, 4)  #: commanded rotor speeds [rad/s]
CMD_SERVO = slice(4, 8)  #: servo drive voltages [V]
CMD_LEN = 8


class Reading:
    """One sensor's last sample: its values and when it was taken (-1: never)."""

    __slots__ = ("values", "t_us")

    def __init__(self, size: int) -> None:
        self.values = np.zeros(size)
        self.t_us = -1

    def write(self, t_us: int, values: np.ndarray) -> None:
        self.values[:] = values
        self.t_us = t_us


class GroundTruth:
    """The simulator's truth, which a SITL hands to the vehicle's MAVLink component for
    SIM_STATE only (a real vehicle has none; the autopilot never flies on it): the plant's
    state array (state layout, kept current by the plant) and its gravity [m/s^2]."""

    __slots__ = ("state", "gravity")

    def __init__(self, state: np.ndarray, gravity: float) -> None:
        self.state, self.gravity = state, float(gravity)


class SensorInput:
    """What the world last measured, one reading per sensor."""

    def __init__(self) -> None:
        self.state = Reading(STATE_LEN)  #: the exact state (state layout)
        self.battery = Reading(BAT_LEN)  #: BAT_* layout
        self.mag = Reading(MAG_LEN)  #: body FLU [gauss]
        self.imu = Reading(IMU_LEN)  #: IMU_* layout
        self.baro = Reading(BARO_LEN)  #: BARO_* layout
        self.gps = Reading(GPS_LEN)  #: GPS_* layout
        self.vision = Reading(VISION_LEN)  #: VISION_* layout
        self.arms = Reading(ARMS_LEN)  #: arm angles [rad]
