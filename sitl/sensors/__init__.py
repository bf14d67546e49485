"""The world's sensors: what the autopilot receives of the plant, written into its sensor
input (``autopilot.io.SensorInput``) after every plant step, as a real vehicle's drivers
would publish their samples.

``paper``: the paper world's exact state, battery monitor and exact magnetometer.
The realistic world's models, one module each, sources of their defaults in default.toml:
``imu``, ``baro``, ``mag``, ``gnss``, ``vision``, ``arms``; ``world`` builds the configured
set; ``kernels`` holds the compiled pieces they share.
"""

from sitl.sensors.paper import BATTERY_PERIOD_US, EARTH_FIELD_NED, MAG_PERIOD_US, PaperSensors
from sitl.sensors.world import RealisticSensors, world_sensors

__all__ = ["BATTERY_PERIOD_US", "EARTH_FIELD_NED", "MAG_PERIOD_US", "PaperSensors",
           "RealisticSensors", "world_sensors"]
