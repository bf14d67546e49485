"""The command protocol: every COMMAND_LONG / COMMAND_INT addressed to us is answered with a
COMMAND_ACK from component 1 (UNSUPPORTED for what the vehicle does not do, never silence).

A refused command gets a non-ACCEPTED result and a STATUSTEXT with the reason, and changes
nothing. Numbers are checked before use: NaN where a number is required, infinities and values
out of range are refused (NaN where MAVLink means "default" or "unchanged" is honoured as that).
The fold command (MAV_CMD_USER_1) is long-running: IN_PROGRESS with progress while the arms
move, then ACCEPTED, FAILED or CANCELLED (COMMAND_CANCEL).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from autopilot import frames
from autopilot.events import Event
from autopilot.mavlink import identity
from autopilot.mavlink.dialect import (
    MAV_RESULT_CANCELLED,
    MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME,
    mavlink,
)
from autopilot.mavlink.link import Link
from autopilot.mavlink.positions import GLOBAL_AMSL, GLOBAL_RELATIVE, global_position
from autopilot.modes.base import Refusal
from autopilot.morphing import FoldState, MorphingManager
from autopilot.wire import (
    CONFIG_BY_ID,
    EVENT_FOLD_DONE,
    EVENT_FOLD_FAILED,
    EVENT_FOLD_START,
    MAV_CMD_FOLD,
    PX4_AUTO_LAND,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    PX4_AUTO_RTL,
    PX4_AUTO_TAKEOFF,
    PX4_MAIN_AUTO,
    PX4_MAIN_POSCTL,
    arm_angle,
    px4_mode_parts,
)

if TYPE_CHECKING:
    from autopilot.mavlink.telemetry import Telemetry
    from autopilot.modes.commander import Commander

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS

#: Force-arm magic values of param2: the MAVLink spec's, and QGroundControl's.
FORCE_MAGIC = (21196.0, 2989.0)
#: IN_PROGRESS updates of a running fold, in simulation time [us].
PROGRESS_US = 100_000
INT32_MAX = 2**31 - 1
#: MESSAGE_INTERVAL carries message ids as uint16 (every id this vehicle streams is below).
MAX_MSG_ID = 2**16
STANDARD_MODES = {
    mavlink.MAV_STANDARD_MODE_POSITION_HOLD: (PX4_MAIN_POSCTL, 0),
    mavlink.MAV_STANDARD_MODE_MISSION: (PX4_MAIN_AUTO, PX4_AUTO_MISSION),
    mavlink.MAV_STANDARD_MODE_LAND: (PX4_MAIN_AUTO, PX4_AUTO_LAND),
    mavlink.MAV_STANDARD_MODE_TAKEOFF: (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
    mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY: (PX4_MAIN_AUTO, PX4_AUTO_RTL),
}


@dataclass
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    p5: float  #: COMMAND_INT: x as a float (degE7 / raw)
    p6: float
    p7: float
    frame: int | None  #: None for COMMAND_LONG
    x: int | None  #: COMMAND_INT raw x, y
    y: int | None
    src_system: int
    src_component: int
    confirmation: int
    link: Link
    t_us: int


@dataclass
class Ack:
    result: int
    reason: str | None = None
    progress: int = 0


def _ok() -> Ack:
    return Ack(ACCEPTED)


def _denied(reason: str) -> Ack:
    return Ack(DENIED, reason)


def _from_refusal(refusal: Refusal | None) -> Ack:
    if refusal is None:
        return _ok()
    return Ack(TEMPORARILY_REJECTED if refusal.temporary else DENIED, refusal.reason)


def _finite(*values: float) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) for v in values)


@dataclass
class _Running:
    command: int
    link: Link
    src_system: int
    src_component: int
    config: int
    next_progress_us: int


class CommandService:
    def __init__(self, commander: Commander, arms: MorphingManager, telemetry: Telemetry,
                 text: Callable[[Link | None, str, int], None], sysid: int) -> None:
        self.commander = commander  #: the flight modes' requests
        self.arms = arms  #: the fold's progress and outcome
        self.telemetry = telemetry  #: messages built on request, stream intervals
        self.text = text  #: STATUSTEXT to a link (None: every link)
        self.sysid = sysid
        self._fold_outcome: int | None = None  #: EVENT_FOLD_DONE / _FAILED of the last fold
        arms.events.subscribe(self._on_event)
        self.handlers: dict[int, Callable[[Command], Ack]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            mavlink.MAV_CMD_DO_SET_MODE: self.set_mode,
            mavlink.MAV_CMD_DO_SET_STANDARD_MODE: self.set_standard_mode,
            mavlink.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            mavlink.MAV_CMD_NAV_LAND: self.land,
            mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.rtl,
            mavlink.MAV_CMD_DO_REPOSITION: self.reposition,
            mavlink.MAV_CMD_DO_ORBIT: self.orbit,
            mavlink.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            mavlink.MAV_CMD_DO_SET_HOME: self.set_home,
            mavlink.MAV_CMD_MISSION_START: self.mission_start,
            mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
            mavlink.MAV_CMD_DO_PAUSE_CONTINUE: self.pause_continue,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.request_autopilot_version,
            mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: self.request_protocol_version,
            mavlink.MAV_CMD_GET_HOME_POSITION: self.get_home_position,
            mavlink.MAV_CMD_DO_FLIGHTTERMINATION: self.flight_termination,
            mavlink.MAV_CMD_DO_SET_ACTUATOR: self.set_actuator,
            MAV_CMD_FOLD: self.fold,
        }
        self.running: dict[int, _Running] = {}
        self.counts: dict[int, int] = {}  #: COMMAND_ACK results sent, by result

    # -- entry points ------------------------------------------------------------------------

    def command_long(self, link: Link, m: mavlink.MAVLink_command_long_message, t_us: int
                     ) -> None:
        cmd = Command(m.command, m.param1, m.param2, m.param3, m.param4, m.param5, m.param6,
                      m.param7, None, None, None, m.get_srcSystem(), m.get_srcComponent(),
                      m.confirmation, link, t_us)
        self._run(cmd)

    def command_int(self, link: Link, m: mavlink.MAVLink_command_int_message, t_us: int
                    ) -> None:
        cmd = Command(m.command, m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y),
                      m.z, m.frame, m.x, m.y, m.get_srcSystem(), m.get_srcComponent(), 0,
                      link, t_us)
        self._run(cmd)

    def cancel(self, link: Link, command: int, src_system: int, src_component: int, t_us: int
               ) -> None:
        """COMMAND_CANCEL: stop a long-running command; its final ACK says CANCELLED."""
        run = self.running.get(command)
        if run is None or not self.commander.cancel_fold(t_us):
            self.text(link, f"Cancel: command {command} is not running",
                        mavlink.MAV_SEVERITY_INFO)
            return
        self._finish(t_us)

    def _run(self, cmd: Command) -> None:
        handler = self.handlers.get(cmd.command)
        if handler is None:
            ack = Ack(UNSUPPORTED)
        else:
            try:
                ack = handler(cmd)
            except (ValueError, OverflowError) as exc:  # a number the checks let through
                ack = _denied(f"invalid parameter: {exc}")
        if ack is not _ACKED:
            self.ack(cmd.link, cmd.command, ack, cmd.src_system, cmd.src_component)

    def ack(self, link: Link, command: int, ack: Ack, sysid: int, compid: int) -> None:
        self.counts[ack.result] = self.counts.get(ack.result, 0) + 1
        link.send(mavlink.MAVLink_command_ack_message(command, ack.result, ack.progress, 0,
                                                      sysid, compid))
        if ack.reason and ack.result not in (ACCEPTED, IN_PROGRESS):
            self.text(link, ack.reason, mavlink.MAV_SEVERITY_WARNING)

    def service(self, t_us: int) -> None:
        """Progress and completion of long-running commands."""
        if not self.running:
            return
        morph = self.arms
        if self._fold_outcome is None:
            for run in self.running.values():
                if t_us >= run.next_progress_us:
                    run.next_progress_us = t_us + PROGRESS_US
                    pct = int(max(0.0, min(morph.progress, 0.99)) * 100)
                    self.ack(run.link, run.command, Ack(IN_PROGRESS, progress=pct),
                             run.src_system, run.src_component)
            return
        self._finish(t_us)

    def _finish(self, t_us: int) -> None:
        reason = self.arms.reason
        for run in list(self.running.values()):
            if self._fold_outcome == EVENT_FOLD_DONE:
                ack = Ack(ACCEPTED, progress=100)
            elif reason == "cancelled":
                ack = Ack(MAV_RESULT_CANCELLED, "Fold cancelled")
            else:
                ack = Ack(FAILED, f"Fold failed: {reason or 'arms stopped'}")
            self.ack(run.link, run.command, ack, run.src_system, run.src_component)
        self.running.clear()

    def _on_event(self, ev: Event) -> None:
        if ev.kind in (EVENT_FOLD_DONE, EVENT_FOLD_FAILED):
            self._fold_outcome = ev.kind  # the running fold command is answered by service()
        elif ev.kind == EVENT_FOLD_START:
            self._fold_outcome = None

    # -- helpers -------------------------------------------------------------------------------

    def _global_target(self, cmd: Command) -> tuple[np.ndarray, Ack | None]:
        """ENU target of a positional command (NaN components: unchanged). COMMAND_LONG:
        p5/p6 lat/lon degrees, p7 altitude AMSL; COMMAND_INT: by its frame."""
        c = self.commander
        out = np.full(3, np.nan)
        if cmd.frame is None:
            frame, lat, lon = mavlink.MAV_FRAME_GLOBAL, cmd.p5, cmd.p6
            if (math.isnan(lat) != math.isnan(lon)) or math.isinf(lat) or math.isinf(lon):
                return out, _denied("latitude/longitude: both numbers or both NaN")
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
            return out, _denied(why)
        return position.resolve(float(c.home[2]), c.ground_z), None

    @staticmethod
    def _yaw(deg: float) -> float | None:
        """ENU yaw of a NED heading in degrees; NaN: unchanged."""
        if not math.isfinite(deg):
            return None
        return frames.yaw_ned_to_enu(math.radians(deg))

    # -- handlers ------------------------------------------------------------------------------

    def arm_disarm(self, cmd: Command) -> Ack:
        c, t = self.commander, cmd.t_us
        if cmd.p1 not in (0.0, 1.0):
            return _denied(f"Arm/disarm: param1 must be 0 or 1, got {cmd.p1!r}")
        force = cmd.p2 in FORCE_MAGIC
        if cmd.p1 == 1.0:
            return _from_refusal(c.arm(t, force=force))
        return _from_refusal(c.disarm(t, force=force, why="forced" if force else "commanded"))

    def set_mode(self, cmd: Command) -> Ack:
        if not _finite(cmd.p1, cmd.p2):
            return _denied("Set mode: base mode and custom mode must be numbers")
        if not int(cmd.p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return _denied("Set mode: only custom (PX4) modes are supported")
        if cmd.p2 >= 65536:
            main, sub = px4_mode_parts(int(cmd.p2))  # the full custom_mode (QGC's form)
        else:
            main = int(cmd.p2)
            sub = int(cmd.p3) if _finite(cmd.p3) else 0
        return _from_refusal(self.commander.set_mode(cmd.t_us, main, sub))

    def set_standard_mode(self, cmd: Command) -> Ack:
        key = STANDARD_MODES.get(int(cmd.p1)) if _finite(cmd.p1) else None
        if key is None:
            return _denied(f"Standard mode {cmd.p1!r} not available")
        return _from_refusal(self.commander.set_mode(cmd.t_us, *key))

    def takeoff(self, cmd: Command) -> Ack:
        c = self.commander
        if math.isinf(cmd.p7):
            return _denied("Takeoff: altitude is infinite")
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
            if _finite(cmd.p5, cmd.p6) and not (cmd.p5 == 0 and cmd.p6 == 0):
                where, why = global_position(mavlink.MAV_FRAME_GLOBAL, cmd.p5, cmd.p6, math.nan,
                                             c.origin)
                if where is None:
                    return _denied(f"Takeoff: {why}")
                xy = where.enu[0:2]
        else:
            z = None if math.isnan(target[2]) else float(target[2])
            xy = None if math.isnan(target[0]) else target[0:2]
        return _from_refusal(c.takeoff(cmd.t_us, z, xy, self._yaw(cmd.p4)))

    def land(self, cmd: Command) -> Ack:
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        xy = None if math.isnan(target[0]) else target[0:2]
        return _from_refusal(self.commander.land(cmd.t_us, xy, self._yaw(cmd.p4)))

    def rtl(self, cmd: Command) -> Ack:
        return _from_refusal(self.commander.return_to_launch(cmd.t_us))

    def reposition(self, cmd: Command) -> Ack:
        c = self.commander
        speed = None
        if _finite(cmd.p1) and cmd.p1 > 0:
            if cmd.p1 > c.p["MPC_XY_VEL_MAX"]:
                return _denied(f"Reposition: speed {cmd.p1:g} m/s above MPC_XY_VEL_MAX")
            speed = cmd.p1
        elif math.isinf(cmd.p1):
            return _denied("Reposition: speed is infinite")
        if math.isinf(cmd.p4):
            return _denied("Reposition: yaw is infinite")
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        return _from_refusal(c.reposition(cmd.t_us, target, self._yaw(cmd.p4), speed))

    def orbit(self, cmd: Command) -> Ack:
        c = self.commander
        radius = cmd.p1 if not math.isnan(cmd.p1) else c.p["NAV_LOITER_RAD"]
        speed = cmd.p2 if not math.isnan(cmd.p2) else c.p["MPC_XY_CRUISE"]
        if not _finite(radius, speed):
            return _denied("Orbit: radius and speed must be finite")
        speed = abs(speed)
        yaw_mode = int(cmd.p3) if _finite(cmd.p3) else 0
        turns = cmd.p4 if _finite(cmd.p4) else 0.0
        if turns < 0:
            return _denied("Orbit: negative number of orbits")
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        return _from_refusal(c.orbit(cmd.t_us, radius, speed, yaw_mode, turns, target))

    def change_speed(self, cmd: Command) -> Ack:
        if not _finite(cmd.p2):
            return _denied("Change speed: speed must be a number")
        if _finite(cmd.p1) and int(cmd.p1) in (2, 3):
            return _ok()  # climb / descent speed: planned moves use MPC_Z_VEL_MAX_*
        if cmd.p2 == -1.0:
            return _ok()
        speed = None if cmd.p2 == -2.0 else cmd.p2
        return _from_refusal(self.commander.change_speed(cmd.t_us, speed))

    def set_home(self, cmd: Command) -> Ack:
        c = self.commander
        if cmd.p1 == 1.0:
            return _from_refusal(c.set_home(cmd.t_us, None))
        target, err = self._global_target(cmd)
        if err is not None:
            return err
        if np.any(np.isnan(target)):
            return _denied("Set home: latitude, longitude and altitude required")
        return _from_refusal(c.set_home(cmd.t_us, target, self._yaw(cmd.p4)))

    def mission_start(self, cmd: Command) -> Ack:
        first = int(cmd.p1) if _finite(cmd.p1) and cmd.p1 >= 0 else None
        if first is not None and first == 0 and self.commander.mission.seq != 0:
            first = None  # tools pad with 0: keep the current item
        return _from_refusal(self.commander.mission_start(cmd.t_us, first))

    def set_mission_current(self, cmd: Command) -> Ack:
        c = self.commander
        if not _finite(cmd.p1):
            return _denied("Set mission current: item must be a number")
        if _finite(cmd.p2) and cmd.p2 == 1.0:
            c.mission.load(c.mission.items)
            return _ok()
        if cmd.p1 == -1:
            return _ok()
        return _from_refusal(c.mission_set_current(cmd.t_us, int(cmd.p1)))

    def pause_continue(self, cmd: Command) -> Ack:
        c = self.commander
        if cmd.p1 == 0.0:
            return _from_refusal(c.set_mode(cmd.t_us, PX4_MAIN_AUTO, PX4_AUTO_LOITER))
        if cmd.p1 == 1.0:
            return _from_refusal(c.set_mode(cmd.t_us, PX4_MAIN_AUTO, PX4_AUTO_MISSION))
        return _denied("Pause/continue: param1 must be 0 or 1")

    def request_message(self, cmd: Command) -> Ack:
        if not _finite(cmd.p1) or not 0 <= cmd.p1 < MAX_MSG_ID or cmd.p1 != int(cmd.p1):
            return _denied(f"Request message: invalid message id {cmd.p1!r}")
        msg = self.telemetry.build(int(cmd.p1), cmd.t_us)
        if msg is None:
            return Ack(UNSUPPORTED)
        self.ack(cmd.link, cmd.command, _ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(msg)
        return _ACKED

    def set_message_interval(self, cmd: Command) -> Ack:
        if not _finite(cmd.p1, cmd.p2) or not 0 <= cmd.p1 < MAX_MSG_ID or cmd.p1 != int(cmd.p1):
            return _denied("Set message interval: message id and interval must be numbers")
        reason = self.telemetry.set_interval(cmd.link, int(cmd.p1), cmd.p2, cmd.t_us)
        return _ok() if reason is None else _denied(reason)

    def get_message_interval(self, cmd: Command) -> Ack:
        if not _finite(cmd.p1) or not 0 <= cmd.p1 < MAX_MSG_ID or cmd.p1 != int(cmd.p1):
            return _denied("Get message interval: invalid message id")
        interval = self.telemetry.interval_of(cmd.link, int(cmd.p1))
        self.ack(cmd.link, cmd.command, _ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(mavlink.MAVLink_message_interval_message(int(cmd.p1), interval))
        return _ACKED

    def request_autopilot_version(self, cmd: Command) -> Ack:
        self.ack(cmd.link, cmd.command, _ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(identity.autopilot_version(self.sysid))
        return _ACKED

    def request_protocol_version(self, cmd: Command) -> Ack:
        self.ack(cmd.link, cmd.command, _ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(identity.protocol_version())
        return _ACKED

    def get_home_position(self, cmd: Command) -> Ack:
        self.ack(cmd.link, cmd.command, _ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(self.telemetry.build(mavlink.MAVLINK_MSG_ID_HOME_POSITION, cmd.t_us))
        return _ACKED

    def flight_termination(self, cmd: Command) -> Ack:
        if not _finite(cmd.p1):
            return _denied("Flight termination: param1 must be a number")
        if cmd.p1 > 0.5:
            self.commander.text(cmd.t_us, "Flight termination: motors off", 2)
            return _from_refusal(self.commander.disarm(cmd.t_us, force=True,
                                                         why="flight termination"))
        return _ok()

    def set_actuator(self, cmd: Command) -> Ack:
        if not _finite(cmd.p7) or cmd.p7 != 0:
            return _denied("Set actuator: only actuator set 0 (arms 1-4) exists")
        values = [cmd.p1, cmd.p2, cmd.p3, cmd.p4, cmd.p5, cmd.p6]
        given = [(i, v) for i, v in enumerate(values) if not math.isnan(v)]
        if not given:
            return _denied("Set actuator: no value given")
        for i, v in given:
            if i >= 4:
                return _denied(f"Set actuator: actuator {i + 1} does not exist (arms are 1-4)")
            if not math.isfinite(v) or not -1.0 <= v <= 1.0:
                return _denied(f"Set actuator: value {v!r} of arm {i + 1} outside [-1, 1]")
        if len(given) > 1:
            return _denied("Set actuator: one arm per command")
        arm, v = given[0]
        return _from_refusal(self.commander.set_arm_angle(cmd.t_us, arm, arm_angle(v)))

    def fold(self, cmd: Command) -> Ack:
        c, morph = self.commander, self.arms
        if not _finite(cmd.p1) or cmd.p1 != int(cmd.p1) or int(cmd.p1) not in CONFIG_BY_ID:
            valid = ", ".join(f"{k} {v.name}" for k, v in CONFIG_BY_ID.items())
            return _denied(f"Fold: invalid configuration {cmd.p1!r} (valid: {valid})")
        config = int(cmd.p1)
        duration: float | None = None
        if not math.isnan(cmd.p2) and cmd.p2 != 0.0:
            if not math.isfinite(cmd.p2) or cmd.p2 < 0:
                return _denied(f"Fold: transition time {cmd.p2!r} must be a positive number")
            duration = cmd.p2
        run = self.running.get(MAV_CMD_FOLD)
        if run is not None and morph.state is FoldState.MOVING:
            if run.config == config and run.src_system == cmd.src_system:
                # a retransmission of the running command: idempotent
                return Ack(IN_PROGRESS, progress=int(morph.progress * 100))
            return Ack(TEMPORARILY_REJECTED, "Fold: a transition is already running")
        if morph.current_config == config and morph.state is not FoldState.MOVING:
            c.text(cmd.t_us, f"Arms: already in {CONFIG_BY_ID[config].name}", 6)
            return _ok()
        refusal = c.fold(cmd.t_us, config, duration)
        if refusal is not None:
            return _from_refusal(refusal)
        self.running[MAV_CMD_FOLD] = _Running(MAV_CMD_FOLD, cmd.link, cmd.src_system,
                                              cmd.src_component, config,
                                              cmd.t_us + PROGRESS_US)
        return Ack(IN_PROGRESS, progress=0)


class _Acked(Ack):
    """Marker: the handler already sent its ACK (before the message it answers with)."""


_ACKED = _Acked(ACCEPTED)
