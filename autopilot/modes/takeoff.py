"""Takeoff (PX4 AUTO_TAKEOFF): climb to the requested height (MIS_TAKEOFF_ALT above home by
default), then Hold, flying on to the requested position if one was given. A takeoff asked for
while disarmed waits for the arming (QGroundControl's order)."""

from __future__ import annotations

import numpy as np

from autopilot.events import INFO
from autopilot.modes.base import FlightMode, register
from autopilot.wire import PX4_AUTO_LOITER, PX4_AUTO_TAKEOFF, PX4_MAIN_AUTO


@register
class Takeoff(FlightMode):
    key = (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF)
    name = "Takeoff"
    ends_takeoff_itself = True

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        self.alt: float | None = None  #: target height, world z (None: the default)
        self.xy: np.ndarray | None = None  #: where to go once up
        self.yaw: float | None = None

    def configure(self, alt_z: float, xy: np.ndarray | None, yaw: float | None) -> None:
        self.alt, self.xy, self.yaw = alt_z, xy, yaw

    def enter(self, t_us: int) -> None:
        host, nav = self.host, self.nav
        z = self.alt if self.alt is not None else host.home[2] + host.p["MIS_TAKEOFF_ALT"]
        nav.climb_towards(z)
        if not host.armed:
            return  # waits for arming
        if host.flight.landed:
            nav.climb_from_ground(t_us, z, self.yaw)
        else:
            here = nav.reference_state(t_us)
            nav.move_to(t_us, np.array([here[0, 0], here[1, 0], z]), self.yaw)
            host.flight.taking_off = True

    def on_armed(self, t_us: int) -> None:
        self.enter(t_us)

    def update(self, t_us: int, s: np.ndarray) -> None:
        host = self.host
        if host.armed and host.flight.taking_off and self.nav.climb_done(t_us, s):
            self.alt = None
            host.text(t_us, "Takeoff complete", INFO)
            xy = self.xy
            host.switch(t_us, (PX4_MAIN_AUTO, PX4_AUTO_LOITER), quiet_enter=True)
            if xy is not None:
                self.nav.move_to(t_us, np.array([xy[0], xy[1], s[2]]), self.yaw)
            self.xy = None
