"""The SITL at --speed max in compiled stretches (sitl.batched) against the per-tick loop: the
same flight, flown over MAVLink on real UDP sockets with a Zenoh subscriber on the bus, gives
the same datagrams to the ground station and the same records on every topic, byte for byte.

Both vehicles get the same commands at the same simulated times (a datagram sent before the
loop reaches a poll is read at that poll), and their wall-clock heartbeat follows simulated time
so that the two runs can be compared at all."""

from __future__ import annotations

import math
import socket
from collections import defaultdict

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from autopilot import wire
from autopilot.mavlink.link import API_PROFILE, GCS_PROFILE
from gcs_scripts.link.ports import free_port
from gcs_scripts.link.zenoh_config import open_session
from sitl.batched import BatchedSitl
from sitl.build import mavlink_vehicle
from sitl.bus import StateBus
from sitl.process import MAX_SPEED_POLL_TICKS
from sitl.udp import MavlinkEndpoint, UdpPort
from tests._bus_helpers import client_of, vehicle_bus, wait_for

NAN = math.nan
#: (simulated time [us], command sent just before the loop reaches it): ATTITUDE every 7 ms
#: (off the 10 ms grid of the polls: stretches end where telemetry is due), take off to 2 m,
#: fold to Y in flight (the compiled stretches hand the end of the transition back), land.
SCRIPT = (
    (100_000, mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               mav.MAVLINK_MSG_ID_ATTITUDE, 7000, 0, 0, 0, 0,
                                               0)),
    (100_000, mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, NAN,
                                               NAN, NAN, 2.0)),
    (100_000, mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0,
                                               0, 0, 0, 0, 0)),
    (6_000_000, mav.MAVLink_command_long_message(1, 1, wire.MAV_CMD_FOLD, 0, 2, 0, 0, 0, 0, 0, 0)),
    (9_000_000, mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_NAV_LAND, 0, 0, 0, 0, NAN,
                                                 NAN, NAN, 0)),
)
END_US = 16_000_000


class _Bus(StateBus):
    """The real bus, keeping a copy of every payload it publishes."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.published: dict[str, bytearray] = defaultdict(bytearray)

    def publish(self, records) -> None:  # noqa: ANN001 (Mapping[str, bytes])
        for topic, payload in records.items():
            self.published[topic] += payload
        super().publish(records)


def _fly(batched: bool) -> tuple[list[bytes], dict[str, bytes], BatchedSitl | None]:
    """The scripted flight: every datagram the ground station got, every record published."""
    sim = mavlink_vehicle()
    loop = sim.loop
    sim.mavlink.wall_clock = lambda: loop.t_us * 1e-6
    sim.mavlink.telemetry.boot_epoch_us = 0  # SYSTEM_TIME: the same epoch for both
    ground = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    endpoint = MavlinkEndpoint(sim.mavlink, poll_every=MAX_SPEED_POLL_TICKS)
    ports = []
    for sock, profile in zip(ground, (GCS_PROFILE, API_PROFILE), strict=True):
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        ports.append(UdpPort(("127.0.0.1", 0), sock.getsockname()))
        endpoint.add(profile, profile, ports[-1])
    loop.attachments.append(endpoint)
    port = free_port(tcp=True)
    got: list[bytes] = []

    def read() -> None:
        for sock in ground:
            while True:
                try:
                    got.append(sock.recv(65536))
                except BlockingIOError:
                    break

    encoder = mav.MAVLink(None, 255, 190)
    try:
        with _Bus(vehicle_bus(port).options, 1) as bus, open_session(client_of(port)) as tool:
            sub = tool.declare_subscriber(wire.zenoh_key(1, "state"), lambda _s: None)
            wait_for(lambda: bus.subscribed, what="the subscriber matched")
            sim.publish_on(bus, lambda: (0, 0, 0.0, 0.0, 0))
            driver = BatchedSitl(sim, endpoint, bus) if batched else None
            for t_us, msg in (*SCRIPT, (END_US, None)):
                if driver is not None:
                    driver.run_to(t_us)
                else:
                    loop.run_until(t_us)
                read()
                if msg is not None:
                    ground[1].sendto(msg.pack(encoder), ports[1].local)
            read()
            sub.undeclare()
            published = {t: bytes(b) for t, b in bus.published.items()}
    finally:
        endpoint.close()
        for sock in ground:
            sock.close()
    return got, published, driver


@pytest.fixture(scope="module")
def flights() -> tuple:
    return _fly(batched=False), _fly(batched=True)


def test_the_batched_sitl_sends_the_per_tick_sitls_datagrams(flights: tuple) -> None:
    (per_tick, _, _), (batched, _, driver) = flights
    assert len(per_tick) > 1000
    assert batched == per_tick
    # it did fly in compiled stretches: most ticks, several per call
    assert driver.compiled_ticks > 0.97 * END_US / 1000  # the polls and decisions too
    assert driver.compiled_ticks > 3 * driver.stretches


def test_the_batched_sitl_publishes_the_per_tick_sitls_records(flights: tuple) -> None:
    (_, per_tick, _), (_, batched, _) = flights
    assert set(per_tick) == {"state", "reference", "control", "estimate", "event", "timing"}
    for topic in per_tick:
        assert batched[topic] == per_tick[topic], topic
    state = np.frombuffer(per_tick["state"], dtype=wire.RECORDS["state"])
    np.testing.assert_array_equal(state["t_us"], np.arange(1, END_US // 1000 + 1) * 1000)


def test_the_script_flew_folded_and_landed(flights: tuple) -> None:
    """The comparison is worth something only if the flight did what the script asks."""
    (_, records, _), _ = flights
    state = np.frombuffer(records["state"], dtype=wire.RECORDS["state"])
    events = np.frombuffer(records["event"], dtype=wire.RECORDS["event"])
    assert state["pos"][:, 2].max() > 1.8
    assert state["pos"][-1, 2] < 0.05
    texts = b" ".join(events["text"]).decode()
    assert "armed" in texts and "Landing detected" in texts
    reference = np.frombuffer(records["reference"], dtype=wire.RECORDS["reference"])
    assert reference["config"][-1] == wire.CONFIG_BY_NAME["Y"].id


def test_a_vehicle_on_its_ekf_falls_back_to_per_tick() -> None:
    assert BatchedSitl.why_not(mavlink_vehicle(estimator="ekf")) == \
        "the autopilot flies on its EKF"
    assert BatchedSitl.why_not(mavlink_vehicle()) is None
