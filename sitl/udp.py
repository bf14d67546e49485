"""UDP transport of the vehicle's MAVLink links, and the loop attachment that drives them.

Each link has one non-blocking UDP socket, bound on loopback by default (binding beyond it is
an explicit option). It sends to its default remote (PX4 SITL's 14550 / 14540+N, where QGC,
MAVProxy and MAVSDK listen) and to every address that writes to it, so a client that sends
first from any port gets the replies ("replies to whoever writes"). Datagrams are read with at
most one readiness check per poll (an epoll with zero timeout: no exception per empty read),
and only every few ticks when the loop runs faster than real time (on the ticks whose number
is a multiple of ``poll_every``: the same simulated times however the ticks are driven).
"""

from __future__ import annotations

import errno
import select
import socket
import time
from dataclasses import dataclass

from autopilot.mavlink.link import MAX_DATAGRAM, Link
from autopilot.mavlink.vehicle import MavlinkVehicle
from sitl.loop import TICK_US

#: A client that wrote to us and then fell silent this long [wall s] stops getting telemetry.
PEER_TIMEOUT_S = 30.0
#: Datagrams read per socket per poll at most (a flood cannot starve the loop: beyond this
#: the kernel drops them; what is read past the link's flood budget is dropped unparsed).
MAX_READS_PER_POLL = 64
#: Check the wall clock for the >= 1 Hz heartbeat every this many ticks.
WALL_CHECK_TICKS = 64


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT`` or ``PORT`` -> (host, port); ValueError with the reason."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = default_host, text
    try:
        number = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: port {port!r} is not a number") from None
    if not 0 <= number <= 65535:
        raise ValueError(f"{text!r}: port {number} outside 0..65535")
    return host or default_host, number


@dataclass
class PortStats:
    tx_datagrams: int = 0
    tx_errors: int = 0
    rx_datagrams: int = 0
    peers_seen: int = 0


class UdpPort:
    """A non-blocking UDP socket for one MAVLink link."""

    def __init__(self, bind: tuple[str, int], remote: tuple[str, int] | None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setblocking(False)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind(bind)
        except OSError:
            self.sock.close()
            raise
        self.local = self.sock.getsockname()
        self.remote = remote
        self.peers: dict[tuple[str, int], float] = {}
        self.stats = PortStats()

    def fileno(self) -> int:
        return self.sock.fileno()

    def write(self, data: bytes) -> None:
        """Send to the default remote and to every live peer; never raises."""
        targets = list(self.peers)
        if self.remote is not None and self.remote not in self.peers:
            targets.append(self.remote)
        for addr in targets:
            try:
                self.sock.sendto(data, addr)
                self.stats.tx_datagrams += 1
            except OSError:
                # nobody listening (ICMP refused), buffer full: telemetry is best effort
                self.stats.tx_errors += 1

    def read(self, limit: int = MAX_READS_PER_POLL) -> list[tuple[bytes, tuple[str, int]]]:
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN):
                    continue
                break
            out.append((data, addr))
        self.stats.rx_datagrams += len(out)
        return out

    def saw(self, addr: tuple[str, int], now: float) -> None:
        if addr not in self.peers:
            self.stats.peers_seen += 1
        self.peers[addr] = now

    def forget(self, addr: tuple[str, int]) -> None:
        if self.peers.pop(addr, None) is not None:
            self.stats.peers_seen -= 1

    def expire(self, now: float) -> None:
        for addr, seen in list(self.peers.items()):
            if now - seen > PEER_TIMEOUT_S:
                del self.peers[addr]

    def close(self) -> None:
        self.sock.close()


class MavlinkEndpoint:
    """Attachment of ``sitl.loop.SimLoop``: takes what arrived on the ports before the tick,
    sends the telemetry that is due after it, and keeps the heartbeat going on the wall clock.
    """

    def __init__(self, vehicle: MavlinkVehicle, poll_every: int = 1) -> None:
        self.vehicle = vehicle
        self.ports: list[tuple[UdpPort, Link]] = []
        self.poll_every = max(1, poll_every)
        self._poller = select.epoll()
        self._by_fd: dict[int, tuple[UdpPort, Link]] = {}
        #: ticks between checks of the wall clock for the >= 1 Hz heartbeat
        self.wall_check_every = WALL_CHECK_TICKS

    def add(self, name: str, profile: str, port: UdpPort) -> Link:
        link = self.vehicle.add_link(name, profile, port.write)
        self.ports.append((port, link))
        self._by_fd[port.fileno()] = (port, link)
        self._poller.register(port.fileno(), select.EPOLLIN)
        return link

    def poll(self, t_us: int) -> None:
        """The start of the tick from ``t_us``: on the ticks whose number is a multiple of
        ``wall_check_every``, the wall-clock heartbeat; of ``poll_every``, the sockets."""
        tick = t_us // TICK_US
        if tick % self.wall_check_every == 0:
            self.vehicle.wall_heartbeat()
        if tick % self.poll_every == 0:
            self.receive(t_us)

    def next_poll_us(self, t_us: int) -> int:
        """The start of the first tick at or after ``t_us`` at which ``poll`` does anything
        (a driver that runs ticks without polls stops there)."""
        tick = -(-t_us // TICK_US)
        return TICK_US * min(-(-tick // n) * n for n in (self.poll_every, self.wall_check_every))

    def receive(self, t_us: int) -> None:
        """Hand what has arrived on the ports to the vehicle, as of simulation time ``t_us``."""
        events = self._poller.poll(0)
        if not events:
            return
        now = time.monotonic()
        for fd, _ev in events:
            port, link = self._by_fd[fd]
            datagrams = port.read()
            for k, (data, addr) in enumerate(datagrams):
                if link.over_budget(t_us, len(datagrams) - k):  # a flood: read, counted, dropped
                    break
                # the sender gets the replies to this very datagram; it stays a peer only if
                # the datagram held valid MAVLink
                new = addr not in port.peers
                port.saw(addr, now)
                before = link.stats.rx_messages
                link.peer_is_local = addr[0].startswith("127.")  # loopback (IPv4 sockets)
                self.vehicle.receive(link, data, t_us)
                if new and link.stats.rx_messages == before:
                    port.forget(addr)

    def after_tick(self, t_us: int) -> None:
        self.vehicle.tick(t_us)

    def expire_peers(self) -> None:
        now = time.monotonic()
        for port, _link in self.ports:
            port.expire(now)

    def close(self) -> None:
        self.vehicle.flush()
        self._poller.close()
        for port, _link in self.ports:
            port.close()
