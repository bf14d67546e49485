"""Position (PX4 POSCTL): sticks (MANUAL_CONTROL) fly horizontal and vertical velocities and
a yaw rate; centred sticks brake and hold; sticks older than STICK_TIMEOUT_S count as centred."""

from __future__ import annotations

import math

import numpy as np

from autopilot.modes.base import FlightMode, register
from autopilot.wire import PX4_MAIN_POSCTL

#: A stick input older than this (x speed factor) counts as centred [s].
STICK_TIMEOUT_S = 0.5
#: Stick deflections below this are centred.
STICK_DEADBAND = 0.05


@register
class Position(FlightMode):
    key = (PX4_MAIN_POSCTL, 0)
    name = "Position"
    kept_on_disarm = True

    def __init__(self, host) -> None:  # noqa: ANN001 (ModeHost)
        super().__init__(host)
        self._sticks = (0.0, 0.0, 0.0, 0.0)
        self._sticks_us: int | None = None
        self._active = False

    def sticks(self, t_us: int, x: float, y: float, z: float, r: float) -> None:
        """Normalised sticks: x forward, y right, z throttle 0..1, r yaw (kept in any mode)."""
        self._sticks = (x, y, z, r)
        self._sticks_us = t_us

    def enter(self, t_us: int) -> None:
        if self.host.flying:
            self.nav.stop(t_us)
        self._active = False

    def update(self, t_us: int, s: np.ndarray) -> None:
        host, nav = self.host, self.nav
        stale = self._sticks_us is None or (t_us - self._sticks_us) * 1e-6 > \
            STICK_TIMEOUT_S * host.link_time_scale
        x, y, z, r = (0.0, 0.0, 0.5, 0.0) if stale else self._sticks
        x, y, r = (v if abs(v) > STICK_DEADBAND else 0.0 for v in (x, y, r))
        climb = (z - 0.5) * 2.0
        climb = climb if abs(climb) > 2 * STICK_DEADBAND else 0.0
        active = any((x, y, r, climb))
        if not host.armed:
            return
        if host.flight.landed:
            if climb > 0.3:
                nav.climb_from_ground(t_us, s[2] + 1.0)
                host.flight.taking_off = False
            return
        if not active:
            if self._active:
                nav.stop(t_us)
                self._active = False
            return
        p = host.p
        v_man, yaw = p["MPC_VEL_MANUAL"], float(s[8])
        # FRD sticks: x forward, y right -> world ENU through the heading
        fwd = np.array([math.cos(yaw), math.sin(yaw)])
        right = np.array([math.sin(yaw), -math.cos(yaw)])
        v_xy = v_man * (x * fwd + y * right)
        v_z = climb * (p["MPC_Z_VEL_MAX_UP"] if climb > 0 else p["MPC_Z_VEL_MAX_DN"])
        rate = -r * math.radians(p["MPC_MAN_Y_MAX"])  # stick right = clockwise = -ENU yaw
        nav.fly_velocity(t_us, np.array([v_xy[0], v_xy[1], v_z]), rate, v_man)
        self._active = True
