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
REF_LEN = 12
