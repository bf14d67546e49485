"""The vehicle's UDP endpoint (``sitl/udp.py``) on loopback: the heartbeat on the wall clock
when the simulation runs slower than real time, and the expiry of a client that fell silent.
Time is the run's own: the wall clock the vehicle reads is a function of the simulated time,
and the expiry is judged at a given wall time, so no test waits on the real clock."""

from __future__ import annotations

import select
import socket
import time

from _mav_harness import LOOPBACK, Harness
from pymavlink.dialects.v20 import development as mavlink

from sitl.udp import PEER_TIMEOUT_S, WALL_CHECK_TICKS

#: the wall clock runs this many times faster than the simulation (a vehicle far behind)
SLOW = 10.0


def _heartbeats(h: Harness) -> int:
    return len([m for m in h.new("HEARTBEAT") if m.get_srcComponent() == 1])


def test_heartbeats_go_out_on_the_wall_clock_when_the_simulation_lags() -> None:
    """At 1/10 of real time, 3 simulated seconds are 30 wall seconds: the endpoint's wall check
    (every WALL_CHECK_TICKS ticks = 0.64 wall s here) sends a heartbeat once the last is a wall
    second old, so 30 wall s hold between 30 / (1 + 0.64) and 30 heartbeats, against 3 on
    simulated time alone."""
    h = Harness(wall_clock=lambda: h.loop.t_us * 1e-6 * SLOW)
    h.run(0.5)
    _heartbeats(h)
    h.run(3.0)
    check_s = WALL_CHECK_TICKS * 1e-3 * SLOW
    wall_s = 3.0 * SLOW
    assert wall_s / (1.0 + check_s) <= _heartbeats(h) <= wall_s + 1
    h.close()


def test_without_lag_heartbeats_follow_simulated_time() -> None:
    """Wall time standing still (a fast-forward run seen from its wall clock): 1 Hz simulated."""
    h = Harness(wall_clock=lambda: 0.0)
    h.run(0.5)
    _heartbeats(h)
    h.run(5.0)
    assert _heartbeats(h) in (5, 6)
    h.close()


def _telemetry_to(sock: socket.socket, h: Harness, seconds: float = 0.5) -> int:
    """Datagrams that reached ``sock`` while the vehicle ran ``seconds``."""
    h.run(seconds)
    count = 0
    while True:
        try:
            sock.recv(65536)
        except BlockingIOError:
            return count
        count += 1


def test_a_client_that_fell_silent_expires_and_a_bad_sender_never_becomes_one() -> None:
    h = Harness()
    h.run(0.2)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind((LOOPBACK, 0))
    other.setblocking(False)
    try:
        other.sendto(b"\xfd\x09not mavlink at all", h.port.local)
        assert select.select([h.port.sock], [], [], 5.0)[0]
        h.endpoint.receive(h.loop.t_us)
        assert other.getsockname() not in h.port.peers
        assert _telemetry_to(other, h) == 0
        hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                               0, 0, 0, 3)
        other.sendto(h.frame(hb), h.port.local)
        assert select.select([h.port.sock], [], [], 5.0)[0]  # delivered on loopback
        h.endpoint.receive(h.loop.t_us)
        assert other.getsockname() in h.port.peers
        assert _telemetry_to(other, h) > 0
        # silent for just under the timeout: kept; just over: dropped, the default remote kept
        seen = h.port.peers[other.getsockname()]
        h.port.expire(seen + PEER_TIMEOUT_S - 0.1)
        assert other.getsockname() in h.port.peers
        h.port.peers[other.getsockname()] = time.monotonic() - PEER_TIMEOUT_S - 1.0
        h.endpoint.expire_peers()
        assert other.getsockname() not in h.port.peers
        assert _telemetry_to(other, h) == 0
        h.new()
        before = len(h.received)
        h.run(0.5)
        h.new()
        assert len(h.received) > before  # the ground station still gets its telemetry
    finally:
        other.close()
        h.close()
