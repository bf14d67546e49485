"""The vehicle's MAVLink component: system id N, component 1, on any number of links.

It owns the protocol services (commands, parameters, missions, telemetry) and routes every
valid message addressed to us to one of them; the host (the SITL process, or a test) gives it
the bytes that arrived (``receive``), calls ``tick`` after every simulation step, and calls
``wall_heartbeat`` now and then with the wall clock so that heartbeats go out at least once per
wall second however fast or slow the simulation runs.

Per tick, when nothing is due, ``tick`` is one integer comparison.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Sequence

from autopilot.events import DEBUG, Event
from autopilot.io import GroundTruth
from autopilot.mavlink import ftp, identity
from autopilot.mavlink.commands import Ack, CommandService
from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import Link
from autopilot.mavlink.missions import MissionService
from autopilot.mavlink.params import ParamService, identity_specs
from autopilot.mavlink.service_handlers import ServiceHandlers
from autopilot.mavlink.signing import LinkSigning, Signing, refusal_report, setup_signing_refusal
from autopilot.mavlink.telemetry import Telemetry
from autopilot.modes.commander import Commander
from autopilot.params import ParamTable
from autopilot.wire import EVENT_ARMING, EVENT_MISSION_ITEM, EVENT_MODE, px4_mode_parts

#: Period of the housekeeping (parameter streaming, upload retries, command progress) [us]
#: while any of these runs, and otherwise (mission progress and home changes).
HOUSEKEEPING_US, IDLE_HOUSEKEEPING_US = 10_000, 100_000
#: Longest STATUSTEXT chunk (the field is 50 characters).
_CHUNK = 50
#: Complaints about streamed messages (setpoints) are repeated at most this often [s wall].
_THROTTLE_S = 1.0


class MavlinkVehicle(ServiceHandlers):
    """The vehicle's MAVLink component: its links, its services, and the routing of every
    message to the handler of its type."""

    def __init__(
        self,
        autopilot,
        commander: Commander,
        sysid: int = 1,
        wall_clock: Callable[[], float] = time.monotonic,
        boot_epoch_us: int | None = None,
        version: str = "0.1.0",
        #: the simulator's parameter tables (SIM_*: the SITL registers them), served last
        world_params: Sequence[ParamTable] = (),
        #: the simulator's truth (a SITL's), sent as SIM_STATE; None: no SIM_STATE
        truth: GroundTruth | None = None,
    ) -> None:
        if not 1 <= sysid <= 254:
            raise ValueError(f"system id {sysid} outside 1..254")
        self.autopilot = autopilot
        self.commander = commander
        self.sysid = sysid
        self.version = version
        self.wall_clock = wall_clock
        self.boot_epoch_us = boot_epoch_us if boot_epoch_us is not None else \
            int(time.time() * 1e6)
        self.links: list[Link] = []
        self.identity_params = ParamTable(identity_specs(sysid))
        self.params = ParamService([autopilot.params, commander.p, self.identity_params,
                                    *world_params], self.links, self.text)
        self.missions = MissionService(self._mission_changed, self.text,
                                       lambda: self.commander.link_time_scale)
        self.telemetry = Telemetry(commander, autopilot, self.links, lambda: self.load_permille,
                                   sysid, self.boot_epoch_us,
                                   lambda: int(self.identity_params["BAT1_N_CELLS"]), truth)
        self.commands = CommandService(commander, autopilot.morphing, self.telemetry, self.text,
                                       sysid)
        self.load_permille = 0  #: the host's loop load, reported in SYS_STATUS
        self.signing = Signing(lambda: self.identity_params["MAV_SIGN_CFG"] >= 1)
        self.signing.on_change = self._signing_changed
        self._refused_reported = 0
        self._next_due = 0
        self._next_housekeeping = 0
        self._last_housekeeping = -HOUSEKEEPING_US
        self._last_hb_wall: dict[int, float] = {}
        self._sent_mission: tuple[int, int, int] | None = None
        self._sent_home = -1
        self._throttle: dict[str, float] = {}
        self._flood_wall = -1e9  #: wall time of the last flood report
        self._flood_counts: dict[str, int] = {}  #: rx_over_budget per link at that report
        self._text_id = 0
        self._duplicate_warned = False
        self.t_us = 0
        autopilot.events.subscribe(self._on_event)
        self._dispatch: dict[str, Callable] = {
            "HEARTBEAT": self._heartbeat,
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "COMMAND_CANCEL": self._command_cancel,
            "SET_MODE": self._set_mode,
            "PARAM_REQUEST_LIST": self._param_request_list,
            "PARAM_REQUEST_READ": self._param_request_read,
            "PARAM_SET": self._param_set,
            "MISSION_COUNT": self._mission_count,
            "MISSION_ITEM_INT": self._mission_item_int,
            "MISSION_ITEM": self._mission_item,
            "MISSION_REQUEST_LIST": self._mission_request_list,
            "MISSION_REQUEST_INT": self._mission_request_int,
            "MISSION_REQUEST": self._mission_request,
            "MISSION_ACK": self._mission_ack,
            "MISSION_CLEAR_ALL": self._mission_clear_all,
            "MISSION_SET_CURRENT": self._mission_set_current,
            "MISSION_WRITE_PARTIAL_LIST": self._mission_partial,
            "SET_POSITION_TARGET_LOCAL_NED": self._setpoint_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._setpoint_global,
            "SET_ATTITUDE_TARGET": self._attitude_target,
            "MANUAL_CONTROL": self._manual_control,
            "PING": self._ping,
            "TIMESYNC": self._timesync,
            "FILE_TRANSFER_PROTOCOL": self._file_transfer,
            "SETUP_SIGNING": self._setup_signing,
        }

    # =========================================================================================
    # host interface

    def add_link(self, name: str, profile: str, write: Callable[[bytes], None]) -> Link:
        link = Link(name, profile, self.sysid, write)
        link.on_pending = self._flush_soon
        if self.signing.key is not None:
            link.signing = LinkSigning(self.signing, len(self.links))
        self.links.append(link)
        self.telemetry.add_link(link, self.t_us)
        self._next_due = self.t_us
        return link

    @property
    def time_scale(self) -> float:
        """Factor on link-loss timeouts: the simulation's speed over wall time."""
        return self.commander.link_time_scale

    @time_scale.setter
    def time_scale(self, value: float) -> None:
        self.commander.link_time_scale = max(1.0, float(value))

    def receive(self, link: Link, data: bytes, t_us: int) -> None:
        """Handle one datagram that arrived on ``link``."""
        self.t_us = t_us
        msgs = link.parse(data, t_us)
        if not msgs:  # garbage, or a flood over budget: nothing to answer
            return
        for msg in msgs:
            self._handle(link, msg, t_us)
        self.flush()
        # whatever it started (a parameter list, an upload, a fold) is served from the next
        # tick, but the streams keep their pace (HOUSEKEEPING_US) however often one is asked
        self._next_housekeeping = min(self._next_housekeeping,
                                      max(t_us + 1, self._last_housekeeping + HOUSEKEEPING_US))
        self._next_due = 0

    def tick(self, t_us: int) -> None:
        """After each simulation step: send what is due."""
        if t_us >= self._next_due:
            self._service(t_us)

    @property
    def next_due_us(self) -> int:
        """The first simulation time at which ``tick`` has something to send."""
        return self._next_due

    def wall_heartbeat(self) -> None:
        """Send a heartbeat on every link that has not had one for a wall second (and the
        news of frames signing refused and the flood report, at most as often)."""
        now = self.wall_clock()
        for link in self.links:
            if now - self._last_hb_wall.get(id(link), -1e9) >= 1.0:
                self._send_heartbeat(link, now)
        refused = sum(link.stats.rx_refused for link in self.links)
        if refused != self._refused_reported and \
                now - self._throttle.get("refused", -1e9) >= _THROTTLE_S:
            self._throttle["refused"] = now
            self._refused_reported = refused
            self.text(None, refusal_report(self.links), mavlink.MAV_SEVERITY_WARNING)
        if now - self._flood_wall >= _THROTTLE_S:
            self._report_flood(now)
        self.flush()

    def _signing_changed(self, key: bytes | None) -> None:
        for i, link in enumerate(self.links):
            link.signing = None if key is None else LinkSigning(self.signing, i)

    @property
    def rx_over_budget(self) -> int:
        """Frames dropped by the flood budgets of all links, since the start."""
        return sum(link.stats.rx_over_budget for link in self.links)

    def _report_flood(self, now: float) -> None:
        """A STATUSTEXT to every link naming the flooded links and what they dropped since
        the last one (at most one a second)."""
        counts = {link.name: link.stats.rx_over_budget for link in self.links}
        new = {name: n - self._flood_counts.get(name, 0) for name, n in counts.items()}
        flooded = ", ".join(f"{name} {n}" for name, n in new.items() if n > 0)
        if flooded:
            self._flood_wall, self._flood_counts = now, counts
            self.text(None, f"Flood: over budget, dropped {flooded}",
                      mavlink.MAV_SEVERITY_WARNING)

    def flush(self) -> None:
        """Write every link's queued frames."""
        for link in self.links:
            link.flush()

    def _flush_soon(self) -> None:
        self._next_due = 0  # the next tick services (and flushes) whatever is due
    def build_message(self, msg_id: int, t_us: int) -> mavlink.MAVLink_message | None:
        """One message of the telemetry set, built now (REQUEST_MESSAGE); None if unknown."""
        return self.telemetry.build(msg_id, t_us)

    def text(self, link: Link | None, text: str, severity: int = mavlink.MAV_SEVERITY_INFO
             ) -> None:
        """STATUSTEXT to ``link`` (None: every link), in 50-character chunks if longer."""
        raw = text.encode("ascii", errors="replace")
        targets = self.links if link is None else [link]
        if len(raw) <= _CHUNK:
            msgs = [mavlink.MAVLink_statustext_message(severity, raw, 0, 0)]
        else:
            self._text_id = self._text_id % 65535 + 1
            chunks = [raw[i : i + _CHUNK] for i in range(0, len(raw), _CHUNK)]
            if len(chunks[-1]) == _CHUNK:
                chunks.append(b"")  # the receiver needs a NUL-terminated last chunk
            msgs = [mavlink.MAVLink_statustext_message(severity, ch, self._text_id, k)
                    for k, ch in enumerate(chunks)]
        for lk in targets:
            for m in msgs:
                lk.send(m)

    # =========================================================================================
    # periodic work

    def _service(self, t_us: int) -> None:
        self.t_us = t_us
        if t_us >= self._next_housekeeping:
            self._last_housekeeping = t_us
            busy = self.params.streaming() or self.commands.running or self.missions.upload
            # on its grid (the telemetry's is 10 ms): a host that runs many ticks between its
            # services (sitl.batched) stops at fewer distinct times
            period = HOUSEKEEPING_US if busy else IDLE_HOUSEKEEPING_US
            self._next_housekeeping = (t_us // period + 1) * period
            self._housekeeping(t_us)
        view = None
        due = self._next_housekeeping
        for link in self.links:
            nxt, view = self.telemetry.send_due(link, t_us, view)
            if nxt < due:
                due = nxt
        self.flush()
        self._next_due = due

    def _housekeeping(self, t_us: int) -> None:
        for link in self.links:
            self.params.service(link)
        self.commands.service(t_us)
        self.missions.service(t_us)
        c = self.commander
        m = c.mission
        state = (m.seq, m.state, len(m.items))
        if state != self._sent_mission:
            self._sent_mission = state
            msg = self.telemetry.build(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, t_us)
            for link in self.links:
                link.send(msg)
        if c.home_version != self._sent_home:
            self._sent_home = c.home_version
            msg = self.telemetry.build(mavlink.MAVLINK_MSG_ID_HOME_POSITION, t_us)
            for link in self.links:
                link.send(msg)

    def _send_heartbeat(self, link: Link, wall_now: float | None = None) -> None:
        c = self.commander
        link.send(identity.heartbeat(c.custom_mode, c.main, c.armed, c.in_failsafe, c.crashed))
        self._last_hb_wall[id(link)] = self.wall_clock() if wall_now is None else wall_now

    def _on_event(self, ev: Event) -> None:
        if ev.kind in (EVENT_MODE, EVENT_ARMING):
            for link in self.links:  # the change shows at once, not at the next 1 Hz beat
                self._send_heartbeat(link)
        if ev.kind == EVENT_MISSION_ITEM:
            msg = mavlink.MAVLink_mission_item_reached_message(int(ev.value))
            for link in self.links:
                link.send(msg)
        if ev.severity < DEBUG and ev.text:
            self.text(None, ev.text, ev.severity)

    def _throttled_text(self, key: str, link: Link, text: str) -> None:
        now = self.wall_clock()
        if now - self._throttle.get(key, -1e9) >= _THROTTLE_S:
            self._throttle[key] = now
            self.text(link, text, mavlink.MAV_SEVERITY_WARNING)

    # =========================================================================================
    # message handlers

    def _handle(self, link: Link, msg, t_us: int) -> None:
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if src_sys == self.sysid and src_comp == mavlink.MAV_COMP_ID_AUTOPILOT1:
            if msg.get_type() == "HEARTBEAT" and not self._duplicate_warned:
                self._duplicate_warned = True
                self.text(link, f"Another vehicle uses system id {self.sysid} on {link.name}",
                          mavlink.MAV_SEVERITY_WARNING)
            link.stats.rx_ignored += 1
            return
        handler = self._dispatch.get(msg.get_type())
        if handler is None:
            link.stats.rx_ignored += 1
            return
        try:
            handler(link, msg, t_us)
        except (ValueError, OverflowError, TypeError, IndexError, KeyError, struct.error) as exc:
            # a field the checks did not anticipate: refuse, tell, keep flying
            link.stats.rx_ignored += 1
            self._throttled_text(f"exc:{msg.get_type()}", link,
                                 f"{msg.get_type()} refused: {exc}")

    def _heartbeat(self, link: Link, msg, t_us: int) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS:
            self.commander.gcs_heartbeat(t_us)

    def _addressed_command(self, link: Link, msg) -> bool:
        """Whether a COMMAND_LONG/INT is ours to execute; one for another component of this
        system is refused with an ACK (never silence), one for another system ignored."""
        if msg.target_system not in (0, self.sysid):
            link.stats.rx_ignored += 1
            return False
        if msg.target_component not in (0, mavlink.MAV_COMP_ID_AUTOPILOT1):
            self.commands.ack(link, msg.command,
                              Ack(mavlink.MAV_RESULT_DENIED,
                                  f"Command {msg.command}: no component "
                                  f"{msg.target_component} on system {self.sysid}"),
                              msg.get_srcSystem(), msg.get_srcComponent())
            return False
        return True

    def _command_long(self, link: Link, msg, t_us: int) -> None:
        if self._addressed_command(link, msg):
            self.commands.command_long(link, msg, t_us)

    def _command_int(self, link: Link, msg, t_us: int) -> None:
        if self._addressed_command(link, msg):
            self.commands.command_int(link, msg, t_us)

    def _command_cancel(self, link: Link, msg, t_us: int) -> None:
        if self._targets_us(link, msg):
            self.commands.cancel(link, msg.command, msg.get_srcSystem(), msg.get_srcComponent(),
                                 t_us)

    def _set_mode(self, link: Link, msg, t_us: int) -> None:
        if msg.target_system != self.sysid:
            link.stats.rx_ignored += 1
            return
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.text(link, "SET_MODE: only custom (PX4) modes are supported",
                      mavlink.MAV_SEVERITY_WARNING)
            return
        main, sub = px4_mode_parts(msg.custom_mode)
        refusal = self.commander.set_mode(t_us, main, sub)
        if refusal is not None:
            self.text(link, refusal.reason, mavlink.MAV_SEVERITY_WARNING)

    def _ping(self, link: Link, msg, t_us: int) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            link.send(mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                   msg.get_srcComponent()))

    def _timesync(self, link: Link, msg, t_us: int) -> None:
        if msg.tc1 == 0:  # a request; answer with our (simulation) clock in ns
            link.send(mavlink.MAVLink_timesync_message(t_us * 1000, msg.ts1))

    def _setup_signing(self, link: Link, msg, t_us: int) -> None:
        refusal = setup_signing_refusal(msg, self.sysid, self.commander.armed,
                                        link.peer_is_local, self.signing.key is not None)
        if refusal is not None:
            self.text(link, refusal, mavlink.MAV_SEVERITY_WARNING)
            return
        self.signing.set_key(bytes(msg.secret_key), msg.initial_timestamp)
        # the key itself is never printed or logged
        self.text(None, "Signing key set" if self.signing.key else "Signing disabled",
                  mavlink.MAV_SEVERITY_NOTICE)

    def _file_transfer(self, link: Link, msg, t_us: int) -> None:
        if msg.target_system in (0, self.sysid) and msg.target_component in (0, 1):
            link.send(mavlink.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), ftp.nak(msg.payload)))
