"""The vehicle's battery, a part of the simulated world: a 4S LiPo drained by the rotors.

The current is the idle draw plus the hover current scaled by (thrust / weight)^1.5, the
thrust being the rotors' true one (b w^2 summed over the plant's rotor speeds); the voltage
falls with the charge used and the current. With ``actuators.voltage_limit`` it caps the
rotors' speed (``sitl.plant``: omega_max at the full pack's voltage, proportional below); the
autopilot sees it only through its battery sensor reading
(``autopilot.io`` BAT_*). Cells and capacity match the vehicle's BAT1_N_CELLS and
BAT1_CAPACITY parameters (a test checks it), as a PX4 setup must.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.airframe import Airframe


@dataclass
class Battery:
    cells: int = 4
    capacity_mah: float = 5000.0
    hover_a: float = 12.0  #: current at hover thrust [A]
    idle_a: float = 0.4  #: draw of the electronics [A]
    consumed_mah: float = 0.0
    current_a: float = 0.4

    def drain(self, dt_s: float, rotor_speeds: np.ndarray, airframe: Airframe) -> None:
        """The current the rotors draw now, and the charge it takes over ``dt_s``."""
        thrust = airframe.b * float(np.dot(rotor_speeds, rotor_speeds))
        load = max(thrust / (airframe.mass * airframe.g), 0.0) ** 1.5
        self.current_a = self.idle_a + self.hover_a * load
        self.consumed_mah += self.current_a * dt_s / 3.6  # A s -> mAh

    @property
    def remaining(self) -> float:
        """Share of the capacity left, 0..1."""
        return max(0.0, 1.0 - self.consumed_mah / self.capacity_mah)

    @property
    def full_voltage(self) -> float:
        """Voltage of the full pack at rest [V]: the rotors reach omega_max on it."""
        return self.cells * 4.2

    @property
    def voltage(self) -> float:
        """Pack voltage [V]: 4.2 V a cell full, 3.5 V empty, less a little under load."""
        return self.cells * (3.5 + 0.7 * self.remaining - 0.002 * self.current_a)
