"""The autopilot's boundary with the hardware: the layout of its sensor input and actuator
output vectors. The plant keeps its state in the same layout, so the perfect-sensor SITL hands
its state over without copying field by field.
"""

from __future__ import annotations

# Sensor vector (and plant state) layout, float64, SI units, the paper's frames:
# world x east, y north, z up; body x forward, y left, z up; ZYX Euler angles.
POS = slice(0, 3)  #: CoG position in the world [m]
VEL = slice(3, 6)  #: CoG velocity in the world [m/s]
EULER = slice(6, 9)  #: roll phi, pitch theta, yaw psi [rad]
RATES = slice(9, 12)  #: body angular rates p, q, r [rad/s]
OMEGA = slice(12, 16)  #: rotor speeds [rad/s]
SIGMA = slice(16, 20)  #: arm angles (servo encoders) [rad]
SIGMA_RATE = slice(20, 24)  #: arm angular rates [rad/s]
STATE_LEN = 24

# Actuator command vector layout, float64.
CMD_OMEGA = slice(0, 4)  #: commanded rotor speeds [rad/s]
CMD_SERVO = slice(4, 8)  #: servo drive voltages [V]
CMD_LEN = 8
