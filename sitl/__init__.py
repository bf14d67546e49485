"""The simulated world and the process that hosts the vehicle: plant, clock, pacing, loop."""

import autopilot  # noqa: F401  (configures numba's cache before any kernel is compiled)
