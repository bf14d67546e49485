"""An in-process vehicle for the MAVLink and commander tests: the real plant, autopilot,
commander and MAVLink component on the real loop, behind the real UDP endpoint of
``sitl/udp.py`` on loopback, and a pymavlink encoder/decoder on a UDP socket of its own
playing the ground station (real frames and datagrams both ways, no mocks).

The simulation advances only when a test runs it, so a test is deterministic in simulated
time: a datagram sent is handed to the vehicle at once (as the endpoint's next poll would), and
every datagram the vehicle sent is read before a test looks (the vehicle's port counts them;
one missing is an error, not a silent gap).

No test needs a transport without sockets: the frames and their order are the vehicle's, as
it sent them (loopback UDP keeps the order of one socket's datagrams); tests that compare
exact frames build a ``Link`` of their own (``tests/test_mavlink_link.py``).
"""

from __future__ import annotations

import math
import select
import socket
import weakref

import numpy as np
from pymavlink.dialects.v20 import development as mavlink

from autopilot.frames import TangentPlane
from autopilot.mavlink.vehicle import MavlinkVehicle
from autopilot.modes import Commander
from autopilot.modes.settings import nav_params
from autopilot.vehicle import Autopilot
from autopilot.wire import DEFAULT_HOME
from sitl.build import ground_truth, world_params
from sitl.config import SimConfig
from sitl.loop import SimLoop
from sitl.plant import Plant
from sitl.udp import MavlinkEndpoint, UdpPort

NAN = math.nan
HOME = DEFAULT_HOME
LOOPBACK = "127.0.0.1"
#: longest wait for a datagram already sent on loopback [wall s]; none is normally needed
DATAGRAM_WAIT_S = 5.0
#: ticks between reads of the client's socket while the loop runs (its buffer never fills)
READ_EVERY_TICKS = 20


class _Sink:
    def write(self, data: bytes) -> None:  # pymavlink wants a file; frames are taken by pack
        pass


class _Port(UdpPort):
    """The vehicle's real UDP port, counting its writes: each one sends a datagram to the
    ground station (the default remote) and to every other peer."""

    writes = 0

    def write(self, data: bytes) -> None:
        self.writes += 1
        super().write(data)


class _Inbox:
    """The ground station's UDP socket, read every few ticks while the loop runs."""

    def __init__(self, port: _Port) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.port = port  #: the vehicle's socket, whose write count says what is on the way
        port.remote = self.sock.getsockname()
        self.datagrams: list[bytes] = []
        self.count = 0
        self._ticks = 0

    def poll(self, t_us: int) -> None:
        pass

    def after_tick(self, t_us: int) -> None:
        self._ticks += 1
        if self._ticks % READ_EVERY_TICKS == 0:
            self.read(wait=False)

    def read(self, wait: bool = True) -> None:
        """Take every datagram the vehicle sent (wait: all of them, however late)."""
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                missing = self.port.writes - self.count
                if not wait or missing <= 0:
                    return
                ready, _, _ = select.select([self.sock], [], [], DATAGRAM_WAIT_S)
                assert ready, f"{missing} datagrams of the vehicle never arrived"
                continue
            self.datagrams.append(data)
            self.count += 1


class Harness:
    """One vehicle on one link (``profile`` gcs or api), and a client with sysid 255/190."""

    def __init__(self, profile: str = "gcs", sysid: int = 1, config: SimConfig | None = None,
                 nav: dict[str, float] | None = None, wall_clock=None,
                 estimator: str = "exact", sensors=None) -> None:
        """``sensors(plant, inputs)`` builds the world's sensors (default: the paper's)."""
        self.plant = Plant(config or SimConfig())
        self.autopilot = Autopilot(sigma0=self.plant.state[16:20].copy(), estimator=estimator)
        table = nav_params()
        table.update(nav or {})
        self.commander = Commander(self.autopilot, table, TangentPlane(*HOME))
        self.autopilot.guidance = self.commander
        kwargs = {} if wall_clock is None else {"wall_clock": wall_clock}
        self.vehicle = MavlinkVehicle(self.autopilot, self.commander, sysid,
                                      world_params=world_params(self.plant),
                                      truth=ground_truth(self.plant), **kwargs)
        self.sysid = sysid
        self.port = _Port((LOOPBACK, 0), None)  #: the vehicle's socket
        self.inbox = _Inbox(self.port)  #: the ground station's
        self.endpoint = MavlinkEndpoint(self.vehicle)
        self.link = self.endpoint.add("test", profile, self.port)
        weakref.finalize(self, _close, self.endpoint, self.inbox.sock)
        self.loop = SimLoop(self.plant, self.autopilot, [self.endpoint, self.inbox],
                            sensors=None if sensors is None
                            else sensors(self.plant, self.autopilot.sensors))
        self.client = mavlink.MAVLink(_Sink(), 255, 190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.received: list = []
        self._cursor = 0

    @property
    def out(self) -> list[bytes]:
        """The datagrams the vehicle sent that no ``new()`` has parsed yet, every one of them."""
        self.inbox.read()
        return self.inbox.datagrams

    # -- sending ------------------------------------------------------------------------------

    def frame(self, msg) -> bytes:
        data = msg.pack(self.client)
        self.client.seq = (self.client.seq + 1) % 256
        return data

    def send(self, msg) -> None:
        self.send_bytes(self.frame(msg))

    def send_bytes(self, data: bytes) -> None:
        """One datagram to the vehicle, handed to it now (at the current simulated time)."""
        self.inbox.sock.sendto(data, self.port.local)
        ready, _, _ = select.select([self.port.sock], [], [], DATAGRAM_WAIT_S)
        assert ready, "the datagram did not reach the vehicle's socket"
        self.endpoint.receive(self.loop.t_us)

    def command(self, command: int, *params: float, target_component: int = 1) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(self.sysid, target_component, command, 0,
                                                       *p))

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0,
                    z=0.0) -> None:
        self.send(mavlink.MAVLink_command_int_message(self.sysid, 1, frame, command, 0, 0, p1,
                                                      p2, p3, p4, x, y, z))

    # -- time and receiving -------------------------------------------------------------------

    def run(self, seconds: float) -> None:
        self.loop.run_until(self.loop.t_us + int(round(seconds * 1e6)))

    def _drain(self) -> None:
        for data in self.out:
            msgs = self.parser.parse_buffer(data) or []
            self.received.extend(m for m in msgs if m.get_type() != "BAD_DATA")
            assert all(m.get_type() != "BAD_DATA" for m in msgs), "vehicle sent bad frames"
        self.out.clear()

    def new(self, *types: str) -> list:
        """Messages received since the last call (of the given types, if any)."""
        self._drain()
        msgs = self.received[self._cursor:]
        self._cursor = len(self.received)
        return [m for m in msgs if not types or m.get_type() in types]

    def wait_for(self, types: str | tuple[str, ...], pred=lambda m: True, timeout: float = 10.0,
                 step: float = 0.01):
        """Run until a message of ``types`` satisfying ``pred`` arrives; None on timeout
        (simulated seconds)."""
        types = (types,) if isinstance(types, str) else types
        end = self.loop.t_us + int(timeout * 1e6)
        while True:
            for m in self.new():
                if m.get_type() in types and pred(m):
                    return m
            if self.loop.t_us >= end:
                return None
            self.run(step)

    def acks(self, command: int) -> list:
        return [m for m in self.new("COMMAND_ACK") if m.command == command]

    def ack(self, command: int, *params: float, **kw):
        """Send a COMMAND_LONG and return its first ACK (sent at once)."""
        self.new()
        self.command(command, *params, **kw)
        found = [m for m in self.new("COMMAND_ACK") if m.command == command]
        assert found, f"no COMMAND_ACK for {command}"
        return found[0]

    def texts(self) -> list[str]:
        self._drain()
        return [m.text for m in self.received if m.get_type() == "STATUSTEXT"]

    # -- flight helpers -----------------------------------------------------------------------

    @property
    def pos(self) -> np.ndarray:
        return self.plant.state[0:3].copy()

    def take_off(self, alt: float = 2.5, settle: float = 1.0) -> None:
        self.run(0.1)
        ack = self.ack(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, alt)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, self.texts()
        ack = self.ack(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, self.texts()
        t = 0.0
        while self.commander.mode_name == "Takeoff" and t < 30:
            self.run(0.1)
            t += 0.1
        assert self.commander.mode_name == "Hold", self.texts()
        self.run(settle)

    def set_mode(self, main: int, sub: int = 0):
        return self.ack(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        main, sub)

    def close(self) -> None:
        """Close the sockets now (otherwise when the harness is collected)."""
        _close(self.endpoint, self.inbox.sock)


def _close(endpoint: MavlinkEndpoint, sock: socket.socket) -> None:
    if sock.fileno() != -1:
        endpoint.close()
        sock.close()
