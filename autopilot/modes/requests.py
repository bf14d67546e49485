"""What the ground may ask of the flight modes besides arming and mode changes: takeoff, land,
return, reposition, orbit, speed, home, arm transitions, offboard setpoints, sticks, the
mission. Each returns None when accepted or a ``Refusal`` with the reason; the MAVLink side
(autopilot.mavlink) turns that into COMMAND_ACK and STATUSTEXT. A part of the ``Commander``.
"""

from __future__ import annotations

import numpy as np

from autopilot.events import WARNING
from autopilot.io import POS
from autopilot.modes.base import Refusal
from autopilot.modes.mission_runner import MissionItem
from autopilot.modes.offboard import AttitudeSetpoint, Setpoint
from autopilot.morphing import FoldState
from autopilot.wire import MAX_DISTANCE_M


class FlightRequests:
    """The requests of the ``Commander`` that address one mode or part of the vehicle."""

    def takeoff(
        self, t_us: int, alt_z: float | None, xy: np.ndarray | None = None,
        yaw: float | None = None,
    ) -> Refusal | None:
        """Take off to absolute height ``alt_z`` (world z; None: MIS_TAKEOFF_ALT above home);
        accepted while disarmed (the climb starts on arming, as QGC expects)."""
        if self.crashed:
            return Refusal("Takeoff denied: vehicle crashed")
        z = self.home[2] + self.p["MIS_TAKEOFF_ALT"] if alt_z is None else float(alt_z)
        if z < self.flight.ground_z + 0.5:
            return Refusal(f"Takeoff denied: altitude {z - self.home[2]:.1f} m above home is "
                           "below 0.5 m")
        if z > self.home[2] + 500.0:
            return Refusal("Takeoff denied: altitude more than 500 m above home")
        self._takeoff.configure(z, xy, yaw)
        self.failsafes.user_decision()
        if self.mode is self._takeoff:
            self._takeoff.enter(t_us)
        else:
            self.switch(t_us, self._takeoff.key)
        return None

    def land(self, t_us: int, xy: np.ndarray | None = None, yaw: float | None = None
             ) -> Refusal | None:
        if not self.armed:
            return Refusal("Land: not armed")
        self._land.request = (xy, yaw)
        self.failsafes.user_decision()
        self.switch(t_us, self._land.key, force_enter=True)
        return None

    def return_to_launch(self, t_us: int) -> Refusal | None:
        if not self.armed:
            return Refusal("Return: not armed")
        self.failsafes.user_decision()
        self.switch(t_us, self._return.key, force_enter=True)
        return None

    def reposition(
        self, t_us: int, target: np.ndarray, yaw: float | None, speed: float | None
    ) -> Refusal | None:
        """Fly to ``target`` (world ENU, NaN components: keep the current one) and hold there;
        all NaN is a pause (Hold where the vehicle is)."""
        if not self.flying:
            return Refusal("Reposition: not flying")
        self.failsafes.user_decision()
        self.switch(t_us, self._hold.key, quiet_enter=True)
        if np.all(np.isnan(target)) and yaw is None:
            self.nav.stop(t_us)
        else:
            self.nav.move_to(t_us, self.nav.fill_position(t_us, target), yaw, speed)
        return None

    def orbit(
        self, t_us: int, radius: float, speed: float, yaw_mode: int, turns: float,
        centre: np.ndarray,
    ) -> Refusal | None:
        """Circle ``centre`` (ENU; NaN: current position / altitude). ``radius`` > 0 clockwise
        seen from above (MAVLink convention); ``turns`` 0 = forever."""
        if not self.flying:
            return Refusal("Orbit: not flying")
        if not 0.5 <= abs(radius) <= 1000.0:
            return Refusal(f"Orbit: radius {radius:g} m outside [0.5, 1000]")
        v_max = self.p["MPC_XY_VEL_MAX"]
        if not 0.0 < speed <= v_max:
            return Refusal(f"Orbit: speed {speed:g} m/s outside (0, {v_max:g}]")
        self.failsafes.user_decision()
        c = self.nav.fill_position(t_us, centre)
        direction = -1.0 if radius > 0 else 1.0  # MAVLink: positive radius = clockwise
        self.switch(t_us, self._orbit.key, quiet_enter=True)
        self._orbit.begin(t_us, c, abs(radius), direction * speed, yaw_mode, turns)
        return None

    def change_speed(self, t_us: int, speed: float | None) -> Refusal | None:
        """Cruise speed of the following moves (None: back to MPC_XY_CRUISE)."""
        if speed is not None and not 0.0 < speed <= self.p["MPC_XY_VEL_MAX"]:
            return Refusal(f"Change speed: {speed:g} m/s outside (0, "
                           f"{self.p['MPC_XY_VEL_MAX']:g}]")
        self.nav.cruise = speed
        if self.mode is self._mission:
            self.mission.cruise = speed
        return None

    def set_home(self, t_us: int, pos: np.ndarray | None, yaw: float | None = None
                 ) -> Refusal | None:
        """Home at ``pos`` (world ENU) or, None, where the vehicle is."""
        s = self.sensors
        if pos is None:
            if s is None:
                return Refusal("Set home: no position yet")
            pos, yaw = np.array(s[POS], dtype=float), float(s[8])
        if not np.all(np.isfinite(pos)):
            return Refusal("Set home: position not finite")
        if np.linalg.norm(pos[0:2]) > MAX_DISTANCE_M:
            return Refusal(f"Set home: more than {MAX_DISTANCE_M / 1000:g} km from the origin")
        self._set_home(t_us, pos, self.home_yaw if yaw is None else yaw)
        return None

    def fold(self, t_us: int, config_id: int, duration_s: float | None) -> Refusal | None:
        morph = self.ap.morphing
        if morph.state is FoldState.MOVING:
            return Refusal("a transition is already running", True)
        reason = morph.request(t_us, config_id, duration_s)
        if reason is not None:
            self.text(t_us, f"Fold refused: {reason}", WARNING)
            return Refusal(reason)
        return None

    def set_arm_angle(self, t_us: int, arm: int, angle: float) -> Refusal | None:
        morph = self.ap.morphing
        if morph.state is FoldState.MOVING:
            return Refusal("a transition is already running", True)
        reason = morph.request_arm(t_us, arm, angle)
        if reason is not None:
            return Refusal(reason)
        return None

    def fold_state(self) -> tuple[FoldState, str]:
        """Where the arms' transition is, and the reason of its last failure."""
        morph = self.ap.morphing
        return morph.state, morph.reason

    def cancel_fold(self, t_us: int) -> bool:
        return bool(self.ap.morphing.cancel(t_us))

    def offboard_setpoint(self, t_us: int, sp: Setpoint | AttitudeSetpoint) -> None:
        """A new offboard setpoint (world ENU, already converted from the wire)."""
        self._offboard.receive(sp)
        pending = self.failsafes.pending
        if pending is not None and pending.kind == "input":
            self.failsafes.clear(t_us, "input", "offboard setpoints back")  # back to Offboard
        elif self.mode is self._offboard:
            self._offboard.follow(t_us)

    def manual_control(self, t_us: int, x: float, y: float, z: float, r: float) -> None:
        """Sticks (MANUAL_CONTROL, normalised: x forward, y right, z throttle 0..1, r yaw)."""
        self._position.sticks(t_us, x, y, z, r)

    def gcs_heartbeat(self, t_us: int) -> None:
        self.failsafes.gcs_seen_us = t_us
        self.failsafes.clear(t_us, "link", "Ground station link regained")

    # -- missions -----------------------------------------------------------------------------

    def set_mission(self, t_us: int, items: list[MissionItem]) -> None:
        running = self.mode is self._mission
        self.mission.load(items)
        if running:
            if items and self.armed:
                self.mission.start(t_us)
            else:
                self.switch(t_us, self._hold.key)

    def mission_start(self, t_us: int, first: int | None = None) -> Refusal | None:
        if not self.mission.items:
            return Refusal("Mission: no mission uploaded")
        if first is not None:
            if not 0 <= first < len(self.mission.items):
                return Refusal(f"Mission: item {first} does not exist")
            self.mission.set_current(first)
        return self.set_mode(t_us, *self._mission.key) if self.mode is not self._mission \
            else None

    def mission_set_current(self, t_us: int, seq: int) -> Refusal | None:
        if not 0 <= seq < len(self.mission.items):
            return Refusal(f"Mission: item {seq} does not exist")
        self.mission.set_current(seq)
        if self.mode is self._mission and self.armed:
            self.mission.start(t_us)
        return None
