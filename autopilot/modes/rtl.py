"""Return (PX4 AUTO_RTL): climb to RTL_RETURN_ALT above home if far and low, fly home at that
height, hover RTL_LAND_DELAY, land."""

from __future__ import annotations

import math

import numpy as np

from autopilot.modes.base import EndOfFlight, register
from autopilot.wire import PX4_AUTO_RTL, PX4_MAIN_AUTO


@register
class Return(EndOfFlight):
    key = (PX4_MAIN_AUTO, PX4_AUTO_RTL)
    name = "Return"

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        self.phase = ""  #: "climb" | "transit" | "delay" | "land"
        self._delay_since_us = 0

    def enter(self, t_us: int) -> None:
        host, nav = self.host, self.nav
        if not host.armed:
            return
        if host.flight.landed:
            nav.begin_landing(t_us, None, None)
            self.phase = "land"
            return
        here = nav.reference_state(t_us)
        home = host.home
        dist = math.hypot(here[0, 0] - home[0], here[1, 0] - home[1])
        z_return = home[2] + host.p["RTL_RETURN_ALT"]
        if dist > 2.0 * host.p["NAV_ACC_RAD"] and here[2, 0] < z_return:
            nav.move_to(t_us, np.array([here[0, 0], here[1, 0], z_return]))
            self.phase = "climb"
        else:
            self._transit(t_us)

    def _transit(self, t_us: int) -> None:
        here = self.nav.reference_state(t_us)
        home = self.host.home
        self.nav.move_to(t_us, np.array([home[0], home[1], here[2, 0]]))
        self.phase = "transit"

    def update(self, t_us: int, s: np.ndarray) -> None:
        host, nav = self.host, self.nav
        if not host.armed or host.flight.landed:
            return
        if self.phase == "climb" and nav.move_done(t_us):
            self._transit(t_us)
        elif self.phase == "transit" and nav.move_done(t_us):
            self.phase, self._delay_since_us = "delay", t_us
        elif self.phase == "delay" and (t_us - self._delay_since_us) * 1e-6 >= \
                host.p["RTL_LAND_DELAY"]:
            nav.begin_landing(t_us, host.home[0:2], None)
            self.phase = "land"
