"""The world's sensors: what the autopilot receives of the plant, written into its sensor
input (``autopilot.io.SensorInput``) after every plant step, as a real vehicle's drivers
would publish their samples.

The paper world has three: an exact-state sensor every tick (the state the paper's
controllers are fed), the battery monitor and the magnetometer, each at its own rate in
simulation time. The realistic world's models (``sitl.sensors.world``) sample beside these
and fill the same input; its magnetometer model then replaces the exact one.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.airframe import Airframe
from autopilot.frames import NED_TO_ENU
from autopilot.io import (
    BAT_CONSUMED,
    BAT_CURRENT,
    BAT_REMAINING,
    BAT_VOLTAGE,
    OMEGA,
    SensorInput,
)
from sitl.battery import Battery
from sitl.clock import next_on_grid
from sitl.sensors.kernels import body_from_world

#: Earth's magnetic field at the default home, NED [gauss] (WMM, Zurich, rounded).
EARTH_FIELD_NED = (0.21, 0.01, 0.43)
#: Sample periods [us of simulation time]: the battery monitor at 10 Hz, the magnetometer at
#: 50 Hz (every HIGHRES_IMU of the default API profile carries a fresh sample).
BATTERY_PERIOD_US, MAG_PERIOD_US = 100_000, 20_000
#: Every battery and magnetometer sample falls on a multiple of this [us].
PERIODIC_GRID_US = math.gcd(BATTERY_PERIOD_US, MAG_PERIOD_US)


class PaperSensors:
    """The exact state, the battery monitor and the magnetometer of ``plant`` into
    ``inputs`` (``exact_mag`` False: no magnetometer, a model of the realistic world reads
    it; ``exact_state`` False: no exact state, an estimator on board flies on the models)."""

    def __init__(self, plant, inputs: SensorInput, battery: Battery | None = None,  # noqa: ANN001 (sitl.plant.Plant)
                 exact_mag: bool = True, exact_state: bool = True) -> None:
        self.plant = plant
        self.exact_mag, self.exact_state = exact_mag, exact_state
        self.airframe: Airframe = plant.config.airframe
        self.inputs = inputs
        self.battery = battery or Battery()
        self._field_enu = (NED_TO_ENU @ np.array(EARTH_FIELD_NED)).tolist()
        self._state, self._src = inputs.state.values, plant.state
        self._state_reading = inputs.state
        self._next_battery_us = self._next_mag_us = 0
        self._battery_t_us: int | None = None

    def sample(self, t_us: int) -> None:
        """The samples due at ``t_us``: the plant holds the state of that time."""
        if self.exact_state:
            self._state[:] = self._src
            self._state_reading.t_us = t_us
        self.sample_periodic(t_us, self._src)

    def sample_periodic(self, t_us: int, state: np.ndarray) -> None:
        """The battery and magnetometer samples due at ``t_us``, of the plant's ``state`` of
        that time (a compiled driver hands over the states of PERIODIC_GRID_US afterwards)."""
        mag, battery = self._due(t_us)
        if mag:
            self._magnetometer(t_us, state)
        if battery:
            self._battery(t_us, state)

    def sample_periodic_many(self, times: np.ndarray, states: np.ndarray) -> None:
        """``sample_periodic`` for each time and state in order (a compiled driver's stretch),
        to the same inputs afterwards: every battery sample (each drains the pack), but only
        the last magnetometer sample, since each overwrites the one before (3000 a minute)."""
        last_mag = -1
        for j, t_us in enumerate(times.tolist()):
            mag, battery = self._due(t_us)
            if mag:
                last_mag = j
            if battery:
                self._battery(t_us, states[j])
        if last_mag >= 0:
            self._magnetometer(int(times[last_mag]), states[last_mag])

    def _due(self, t_us: int) -> tuple[bool, bool]:
        """Whether a magnetometer and a battery sample are due at ``t_us`` (each then
        scheduled for its next grid point)."""
        mag = self.exact_mag and t_us >= self._next_mag_us
        if mag:
            self._next_mag_us = next_on_grid(t_us, MAG_PERIOD_US)
        battery = t_us >= self._next_battery_us
        if battery:
            self._next_battery_us = next_on_grid(t_us, BATTERY_PERIOD_US)
        return mag, battery

    def _magnetometer(self, t_us: int, state: np.ndarray) -> None:
        """R^T m: the world field into the body frame (FLU)."""
        roll, pitch, yaw = state[6:9].tolist()
        mag = self.inputs.mag
        mag.values[0], mag.values[1], mag.values[2] = body_from_world(roll, pitch, yaw,
                                                                      *self._field_enu)
        mag.t_us = t_us

    def _battery(self, t_us: int, state: np.ndarray) -> None:
        bat = self.battery
        if self._battery_t_us is not None:
            bat.drain((t_us - self._battery_t_us) * 1e-6, state[OMEGA], self.airframe)
            self.plant.battery_changed()
        self._battery_t_us = t_us
        reading = self.inputs.battery.values
        reading[BAT_VOLTAGE], reading[BAT_CURRENT] = bat.voltage, bat.current_a
        reading[BAT_CONSUMED], reading[BAT_REMAINING] = bat.consumed_mah, bat.remaining
        self.inputs.battery.t_us = t_us
