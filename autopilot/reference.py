"""The reference vector: what the controller tracks, as the guidance fills it every tick
(``autopilot.guidance``) and the state bus publishes it (topic ``reference``)."""

from __future__ import annotations

# Reference vector layout: world ENU, SI units.
REF_POS = slice(0, 3)  #: desired CoG position [m]
REF_VEL = slice(3, 6)  #: desired velocity [m/s]
REF_ACC = slice(6, 9)  #: desired acceleration (feed-forward) [m/s^2]
REF_YAW = 9  #: desired yaw [rad]
REF_YAW_RATE = 10  #: desired yaw rate [rad/s]
REF_YAW_ACC = 11  #: desired yaw acceleration [rad/s^2]
#: Attitude setpoints (offboard SET_ATTITUDE_TARGET): when REF_ATTITUDE is 1, a controller
#: that flies them (``Controller.attitude_setpoints``) tracks the roll and pitch below, the
#: yaw of REF_YAW / REF_YAW_RATE and the collective thrust, instead of the position.
REF_ATTITUDE = 12  #: 0: track the position reference, 1: the attitude and thrust below
REF_ROLL, REF_PITCH = 13, 14  #: desired roll and pitch, the paper's ZYX angles [rad]
REF_THRUST = 15  #: collective thrust, share of the largest (4 b omega_max^2), 0..1
REF_LEN = 16
