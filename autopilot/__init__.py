"""On-board flight software of the foldable quadrotor: it would run on a real vehicle.

It sees the world only through its sensor input and actuator output (``autopilot.io``) and the
ground only through MAVLink; it imports nothing from ``sitl`` or ``gcs_scripts``.
"""

from autopilot import _numba_cache

_numba_cache.configure()
