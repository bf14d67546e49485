"""The commands that ask for messages: REQUEST_MESSAGE, SET/GET_MESSAGE_INTERVAL, the
autopilot and protocol versions, the home position. Each is ACKed before the message it
answers with goes out (the order tools wait for).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from autopilot.mavlink import identity
from autopilot.mavlink.acks import ACKED, UNSUPPORTED, Ack, Command, denied, finite, ok
from autopilot.mavlink.dialect import mavlink
from autopilot.mavlink.link import Link

if TYPE_CHECKING:
    from autopilot.mavlink.telemetry import Telemetry

#: MESSAGE_INTERVAL carries message ids as uint16 (every id this vehicle streams is below).
MAX_MSG_ID = 2**16


class MessageCommands:
    """The message-request handlers of ``CommandService`` (entered in its ``handlers``)."""

    telemetry: Telemetry
    sysid: int
    ack: Callable[[Link, int, Ack, int, int], None]

    def request_message(self, cmd: Command) -> Ack:
        if not finite(cmd.p1) or not 0 <= cmd.p1 < MAX_MSG_ID or cmd.p1 != int(cmd.p1):
            return denied(f"Request message: invalid message id {cmd.p1!r}")
        msg = self.telemetry.build(int(cmd.p1), cmd.t_us)
        if msg is None:
            return Ack(UNSUPPORTED)
        self.ack(cmd.link, cmd.command, ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(msg)
        return ACKED

    def set_message_interval(self, cmd: Command) -> Ack:
        if not finite(cmd.p1, cmd.p2) or not 0 <= cmd.p1 < MAX_MSG_ID or cmd.p1 != int(cmd.p1):
            return denied("Set message interval: message id and interval must be numbers")
        reason = self.telemetry.set_interval(cmd.link, int(cmd.p1), cmd.p2, cmd.t_us)
        return ok() if reason is None else denied(reason)

    def get_message_interval(self, cmd: Command) -> Ack:
        if not finite(cmd.p1) or not 0 <= cmd.p1 < MAX_MSG_ID or cmd.p1 != int(cmd.p1):
            return denied("Get message interval: invalid message id")
        interval = self.telemetry.interval_of(cmd.link, int(cmd.p1))
        self.ack(cmd.link, cmd.command, ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(mavlink.MAVLink_message_interval_message(int(cmd.p1), interval))
        return ACKED

    def request_autopilot_version(self, cmd: Command) -> Ack:
        self.ack(cmd.link, cmd.command, ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(identity.autopilot_version(self.sysid))
        return ACKED

    def request_protocol_version(self, cmd: Command) -> Ack:
        self.ack(cmd.link, cmd.command, ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(identity.protocol_version())
        return ACKED

    def get_home_position(self, cmd: Command) -> Ack:
        self.ack(cmd.link, cmd.command, ok(), cmd.src_system, cmd.src_component)
        cmd.link.send(self.telemetry.build(mavlink.MAVLINK_MSG_ID_HOME_POSITION, cmd.t_us))
        return ACKED
