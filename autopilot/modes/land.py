"""Land (PX4 AUTO_LAND): fly to the landing point at the current height, descend (fast, then
at MPC_LAND_SPEED below MPC_LAND_ALT2) until the land detector says landed."""

from __future__ import annotations

import numpy as np

from autopilot.modes.base import EndOfFlight, register
from autopilot.wire import PX4_AUTO_LAND, PX4_MAIN_AUTO


@register
class Land(EndOfFlight):
    key = (PX4_MAIN_AUTO, PX4_AUTO_LAND)
    name = "Land"

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        #: Where and with which heading the next entry lands (None: here, as it is).
        self.request: tuple[np.ndarray | None, float | None] = (None, None)

    def enter(self, t_us: int) -> None:
        xy, yaw = self.request
        self.request = (None, None)
        if self.host.armed:
            self.nav.begin_landing(t_us, xy, yaw)
