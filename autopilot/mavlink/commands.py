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

from autopilot.events import Event
from autopilot.mavlink.acks import (
    ACCEPTED,
    ACKED,
    FAILED,
    IN_PROGRESS,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Ack,
    Command,
    denied,
    finite,
    from_refusal,
    ok,
)
from autopilot.mavlink.dialect import MAV_RESULT_CANCELLED, mavlink
from autopilot.mavlink.link import Link
from autopilot.mavlink.message_commands import MessageCommands
from autopilot.mavlink.navigation_commands import NavigationCommands
from autopilot.morphing import FoldState, MorphingManager
from autopilot.wire import (
    CONFIG_BY_ID,
    EVENT_FOLD_DONE,
    EVENT_FOLD_FAILED,
    EVENT_FOLD_START,
    MAV_CMD_FOLD,
    PX4_AUTO_LAND,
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

#: Force-arm magic values of param2: the MAVLink spec's, and QGroundControl's.
FORCE_MAGIC = (21196.0, 2989.0)
#: IN_PROGRESS updates of a running fold, in simulation time [us].
PROGRESS_US = 100_000
STANDARD_MODES = {
    mavlink.MAV_STANDARD_MODE_POSITION_HOLD: (PX4_MAIN_POSCTL, 0),
    mavlink.MAV_STANDARD_MODE_MISSION: (PX4_MAIN_AUTO, PX4_AUTO_MISSION),
    mavlink.MAV_STANDARD_MODE_LAND: (PX4_MAIN_AUTO, PX4_AUTO_LAND),
    mavlink.MAV_STANDARD_MODE_TAKEOFF: (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
    mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY: (PX4_MAIN_AUTO, PX4_AUTO_RTL),
}


@dataclass
class _Running:
    command: int
    link: Link
    src_system: int
    src_component: int
    config: int
    next_progress_us: int


class CommandService(NavigationCommands, MessageCommands):
    """Every command addressed to us: its handler by MAV_CMD, its ACK, and the progress of
    the long-running ones (the fold)."""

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
                ack = denied(f"invalid parameter: {exc}")
        if ack is not ACKED:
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

    # -- handlers ------------------------------------------------------------------------------

    def arm_disarm(self, cmd: Command) -> Ack:
        c, t = self.commander, cmd.t_us
        if cmd.p1 not in (0.0, 1.0):
            return denied(f"Arm/disarm: param1 must be 0 or 1, got {cmd.p1!r}")
        force = cmd.p2 in FORCE_MAGIC
        if cmd.p1 == 1.0:
            return from_refusal(c.arm(t, force=force))
        return from_refusal(c.disarm(t, force=force, why="forced" if force else "commanded"))

    def set_mode(self, cmd: Command) -> Ack:
        if not finite(cmd.p1, cmd.p2):
            return denied("Set mode: base mode and custom mode must be numbers")
        if not int(cmd.p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return denied("Set mode: only custom (PX4) modes are supported")
        if cmd.p2 >= 65536:
            main, sub = px4_mode_parts(int(cmd.p2))  # the full custom_mode (QGC's form)
        else:
            main = int(cmd.p2)
            sub = int(cmd.p3) if finite(cmd.p3) else 0
        return from_refusal(self.commander.set_mode(cmd.t_us, main, sub))

    def set_standard_mode(self, cmd: Command) -> Ack:
        key = STANDARD_MODES.get(int(cmd.p1)) if finite(cmd.p1) else None
        if key is None:
            return denied(f"Standard mode {cmd.p1!r} not available")
        return from_refusal(self.commander.set_mode(cmd.t_us, *key))

    def flight_termination(self, cmd: Command) -> Ack:
        if not finite(cmd.p1):
            return denied("Flight termination: param1 must be a number")
        if cmd.p1 > 0.5:
            self.commander.text(cmd.t_us, "Flight termination: motors off", 2)
            return from_refusal(self.commander.disarm(cmd.t_us, force=True,
                                                         why="flight termination"))
        return ok()

    def set_actuator(self, cmd: Command) -> Ack:
        if not finite(cmd.p7) or cmd.p7 != 0:
            return denied("Set actuator: only actuator set 0 (arms 1-4) exists")
        values = [cmd.p1, cmd.p2, cmd.p3, cmd.p4, cmd.p5, cmd.p6]
        given = [(i, v) for i, v in enumerate(values) if not math.isnan(v)]
        if not given:
            return denied("Set actuator: no value given")
        for i, v in given:
            if i >= 4:
                return denied(f"Set actuator: actuator {i + 1} does not exist (arms are 1-4)")
            if not math.isfinite(v) or not -1.0 <= v <= 1.0:
                return denied(f"Set actuator: value {v!r} of arm {i + 1} outside [-1, 1]")
        if len(given) > 1:
            return denied("Set actuator: one arm per command")
        arm, v = given[0]
        return from_refusal(self.commander.set_arm_angle(cmd.t_us, arm, arm_angle(v)))

    def fold(self, cmd: Command) -> Ack:
        c, morph = self.commander, self.arms
        if not finite(cmd.p1) or cmd.p1 != int(cmd.p1) or int(cmd.p1) not in CONFIG_BY_ID:
            valid = ", ".join(f"{k} {v.name}" for k, v in CONFIG_BY_ID.items())
            return denied(f"Fold: invalid configuration {cmd.p1!r} (valid: {valid})")
        config = int(cmd.p1)
        duration: float | None = None
        if not math.isnan(cmd.p2) and cmd.p2 != 0.0:
            if not math.isfinite(cmd.p2) or cmd.p2 < 0:
                return denied(f"Fold: transition time {cmd.p2!r} must be a positive number")
            duration = cmd.p2
        run = self.running.get(MAV_CMD_FOLD)
        if run is not None and morph.state is FoldState.MOVING:
            if run.config == config and run.src_system == cmd.src_system:
                # a retransmission of the running command: idempotent
                return Ack(IN_PROGRESS, progress=int(morph.progress * 100))
            return Ack(TEMPORARILY_REJECTED, "Fold: a transition is already running")
        if morph.current_config == config and morph.state is not FoldState.MOVING:
            c.text(cmd.t_us, f"Arms: already in {CONFIG_BY_ID[config].name}", 6)
            return ok()
        refusal = c.fold(cmd.t_us, config, duration)
        if refusal is not None:
            return from_refusal(refusal)
        self.running[MAV_CMD_FOLD] = _Running(MAV_CMD_FOLD, cmd.link, cmd.src_system,
                                              cmd.src_component, config,
                                              cmd.t_us + PROGRESS_US)
        return Ack(IN_PROGRESS, progress=0)

