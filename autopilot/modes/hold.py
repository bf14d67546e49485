"""Hold (PX4 AUTO_LOITER): brake and stay where the vehicle is."""

from __future__ import annotations

import numpy as np

from autopilot.modes.base import FlightMode, register
from autopilot.wire import PX4_AUTO_LOITER, PX4_MAIN_AUTO


@register
class Hold(FlightMode):
    key = (PX4_MAIN_AUTO, PX4_AUTO_LOITER)
    name = "Hold"

    def enter(self, t_us: int) -> None:
        if self.host.flying:
            self.nav.stop(t_us)

    def update(self, t_us: int, s: np.ndarray) -> None:
        if self.host.flight.taking_off:  # a climb that ended in Hold
            self.nav.climb_done(t_us, s)
