"""The navigation commands: takeoff, land, return, reposition, orbit, speed, home and the
mission's start, current item and pause, each turned into a request of the commander.
Positional parameters are decoded by their frame (COMMAND_LONG: latitude/longitude degrees and
altitude AMSL; COMMAND_INT: by its frame); NaN means "unchanged" where MAVLink says so.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from autopilot import frames
from autopilot.mavlink.acks import Ack, Command, denied, finite, from_refusal, ok
from autopilot.mavlink.dialect import MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME, mavlink
from autopilot.mavlink.positions import GLOBAL_AMSL, GLOBAL_RELATIVE, global_position
from autopilot.wire import PX4_AUTO_LOITER, PX4_AUTO_MISSION, PX4_MAIN_AUTO

if TYPE_CHECKING:
    from autopilot.modes.commander import Commander

INT32_MAX = 2**31 - 1


class NavigationCommands:
    """The navigation handlers of ``CommandService`` (entered in its ``handlers``)."""

    commander: Commander

    def _global_target(self, cmd: Command) -> tuple[np.ndarray, Ack | None]:
        """ENU target of a positional command (NaN components: unchanged). COMMAND_LONG:
        p5/p6 lat/lon degrees, p7 altitude AMSL; COMMAND_INT: by its frame."""
        c = self.commander
        out = np.full(3, np.nan)
        if cmd.frame is None:
            frame, lat, lon = mavlink.MAV_FRAME_GLOBAL, cmd.p5, cmd.p6
            if (math.isnan(lat) != math.isnan(lon)) or math.isinf(lat) or math.isinf(lon):
                return out, denied("latitude/longitude: both numbers or both NaN")
            if lat == 0.0 and lon == 0.0:
                lat = lon = math.nan
        else:
            frame = cmd.frame
            if frame not in GLOBAL_AMSL | GLOBAL_RELATIVE:
                return out, Ack(MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME,
                                f"frame {frame} not supported for command {cmd.command}")
            unset = (cmd.x in (0, INT32_MAX) and cmd.y in (0, INT32_MAX))
            lat, lon = (math.nan, math.nan) if unset else (cmd.x * 1e-7, cmd.y * 1e-7)
        position, why = global_position(frame, lat, lon, cmd.p7, c.origin)
        if position is None:
            return out, denied(why)
        return position.resolve(float(c.home[2]), c.ground_z), None

    @staticmethod
    def _yaw(deg: float) -> float | None:
        """ENU yaw of a NED heading in degrees; NaN: unchanged."""
        if not math.isfinite(deg):
            return None
        return frames.yaw_ned_to_enu(math.radians(deg))

    def takeoff(self, cmd: Command) -> Ack:
        c = self.commander
        if math.isinf(cmd.p7):
            return denied("Takeoff: altitude is infinite")
        target, err = self._global_target(cmd) if cmd.frame is not None else (None, None)
        if err is not None:
            return err
        if cmd.frame is None:
            # COMMAND_LONG is ambiguous between tools (reference §1.10): NaN = MIS_TAKEOFF_ALT,
            # above the home altitude = AMSL (QGC), otherwise relative to home (MAVProxy)
            _lat, _lon, home_amsl = c.home_global()
            if math.isnan(cmd.p7):
                z = None
            elif cmd.p7 > home_amsl:
                z = cmd.p7 - c.origin.alt0
            else:
                z = c.home[2] + cmd.p7
            xy = None
            if finite(cmd.p5, cmd.p6) and not (cmd.p5 == 0 and cmd.p6 == 0):
                where, why = global_position(mavlink.MAV_FRAME_GLOBAL, cmd.p5, cmd.p6, math.nan,
                                             c.origin)
                if where is None:
                    return denied(f"Takeoff: {why}")
                xy = where.enu[0:2]
        else:
            z = None if math.isnan(target[2]) else float(target[2])
            xy = None if math.isnan(target[0]) else target[0:2]
        return from_refusal(c.takeoff(cmd.t_us, z, xy, self._yaw(cmd.p4)))

    def land(self, cmd: Command) -> Ack:
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        xy = None if math.isnan(target[0]) else target[0:2]
        return from_refusal(self.commander.land(cmd.t_us, xy, self._yaw(cmd.p4)))

    def rtl(self, cmd: Command) -> Ack:
        return from_refusal(self.commander.return_to_launch(cmd.t_us))

    def reposition(self, cmd: Command) -> Ack:
        c = self.commander
        speed = None
        if finite(cmd.p1) and cmd.p1 > 0:
            if cmd.p1 > c.p["MPC_XY_VEL_MAX"]:
                return denied(f"Reposition: speed {cmd.p1:g} m/s above MPC_XY_VEL_MAX")
            speed = cmd.p1
        elif math.isinf(cmd.p1):
            return denied("Reposition: speed is infinite")
        if math.isinf(cmd.p4):
            return denied("Reposition: yaw is infinite")
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        return from_refusal(c.reposition(cmd.t_us, target, self._yaw(cmd.p4), speed))

    def orbit(self, cmd: Command) -> Ack:
        c = self.commander
        radius = cmd.p1 if not math.isnan(cmd.p1) else c.p["NAV_LOITER_RAD"]
        speed = cmd.p2 if not math.isnan(cmd.p2) else c.p["MPC_XY_CRUISE"]
        if not finite(radius, speed):
            return denied("Orbit: radius and speed must be finite")
        speed = abs(speed)
        yaw_mode = int(cmd.p3) if finite(cmd.p3) else 0
        turns = cmd.p4 if finite(cmd.p4) else 0.0
        if turns < 0:
            return denied("Orbit: negative number of orbits")
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        return from_refusal(c.orbit(cmd.t_us, radius, speed, yaw_mode, turns, target))

    def change_speed(self, cmd: Command) -> Ack:
        if not finite(cmd.p2):
            return denied("Change speed: speed must be a number")
        if finite(cmd.p1) and int(cmd.p1) in (2, 3):
            return ok()  # climb / descent speed: planned moves use MPC_Z_VEL_MAX_*
        if cmd.p2 == -1.0:
            return ok()
        speed = None if cmd.p2 == -2.0 else cmd.p2
        return from_refusal(self.commander.change_speed(cmd.t_us, speed))

    def set_home(self, cmd: Command) -> Ack:
        c = self.commander
        if cmd.p1 == 1.0:
            return from_refusal(c.set_home(cmd.t_us, None))
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        if np.any(np.isnan(target)):
            return denied("Set home: latitude, longitude and altitude required")
        return from_refusal(c.set_home(cmd.t_us, target, self._yaw(cmd.p4)))

    def mission_start(self, cmd: Command) -> Ack:
        first = int(cmd.p1) if finite(cmd.p1) and cmd.p1 >= 0 else None
        if first is not None and first == 0 and self.commander.mission.seq != 0:
            first = None  # tools pad with 0: keep the current item
        return from_refusal(self.commander.mission_start(cmd.t_us, first))

    def set_mission_current(self, cmd: Command) -> Ack:
        c = self.commander
        if not finite(cmd.p1):
            return denied("Set mission current: item must be a number")
        if finite(cmd.p2) and cmd.p2 == 1.0:
            c.mission.load(c.mission.items)
            return ok()
        if cmd.p1 == -1:
            return ok()
        return from_refusal(c.mission_set_current(cmd.t_us, int(cmd.p1)))

    def pause_continue(self, cmd: Command) -> Ack:
        c = self.commander
        if cmd.p1 == 0.0:
            return from_refusal(c.set_mode(cmd.t_us, PX4_MAIN_AUTO, PX4_AUTO_LOITER))
        if cmd.p1 == 1.0:
            return from_refusal(c.set_mode(cmd.t_us, PX4_MAIN_AUTO, PX4_AUTO_MISSION))
        return denied("Pause/continue: param1 must be 0 or 1")
