"""Three ``morphquad sitl --instance N`` on one machine, all sending ground-station telemetry
to one port (as they would to one QGroundControl): each answers on its own API port with its
own system id; a ground station on the shared port tells them apart by source address and
system id; a command addressed to one is ignored by the others; a mission flown by vehicle 2
moves vehicle 2 only (positions of all three watched on their Zenoh state streams)."""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from contextlib import ExitStack

import numpy as np
import pytest
import zenoh
from _sitl_process import heartbeat_on, sitl

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot import frames, wire  # noqa: E402
from gcs_scripts.link.ports import free_port  # noqa: E402
from gcs_scripts.link.zenoh_config import ClientOptions  # noqa: E402

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

M = mavutil.mavlink
NAN = math.nan
WALL = 90.0


class StateWatch:
    """Every state record of every vehicle on a Zenoh session: per system id, the first and
    last position, the largest distance from the first, the highest point and the time span."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.first: dict[int, np.ndarray] = {}
        self.last: dict[int, np.ndarray] = {}
        self.max_shift: dict[int, float] = {}
        self.max_up: dict[int, float] = {}
        self.t_us: dict[int, list[int]] = {}
        self.dtype = wire.RECORDS["state"]

    def __call__(self, sample: zenoh.Sample) -> None:
        sysid = int(str(sample.key_expr).split("/")[1])
        recs = np.frombuffer(sample.payload.to_bytes(), dtype=self.dtype)
        if not len(recs):
            return
        pos = recs["pos"]
        with self.lock:
            first = self.first.setdefault(sysid, pos[0].copy())
            shift = float(np.max(np.linalg.norm(pos - first, axis=1)))
            self.max_shift[sysid] = max(self.max_shift.get(sysid, 0.0), shift)
            self.max_up[sysid] = max(self.max_up.get(sysid, -1e9), float(pos[:, 2].max()))
            self.last[sysid] = pos[-1].copy()
            span = self.t_us.setdefault(sysid, [int(recs["t_us"][0]), 0])
            span[1] = int(recs["t_us"][-1])


def _heartbeat_sysid(port: int) -> int | None:
    hb = heartbeat_on(port, WALL)
    return None if hb is None else hb.get_srcSystem()


class SharedGcsPort:
    """A raw UDP socket on the shared ground-station port, as QGroundControl holds it: it
    learns each vehicle's address from what arrives and writes to each one there."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.5)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.sender = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.sender.WIRE_PROTOCOL_VERSION = "2.0"
        self.address: dict[int, tuple[str, int]] = {}

    def close(self) -> None:
        self.sock.close()

    def receive(self, until, timeout: float = WALL) -> list:
        """Messages until ``until(messages so far)`` is true (or the timeout)."""
        got: list = []
        end = time.monotonic() + timeout
        while time.monotonic() < end and not until(got):
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for m in self.parser.parse_buffer(data) or ():
                if m.get_srcComponent() == 1:
                    self.address[m.get_srcSystem()] = addr
                got.append(m)
        return got

    def command(self, to_sysid: int, target_system: int, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        msg = self.sender.command_long_encode(target_system, 1, command, 0, *p)
        self.sock.sendto(msg.pack(self.sender), self.address[to_sysid])


def _upload(conn, sysid: int, items: list) -> int:
    conn.mav.mission_count_send(sysid, 1, len(items), 0)
    end = time.monotonic() + WALL
    while time.monotonic() < end:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True,
                            timeout=1.0)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            return m.type
        conn.mav.send(items[m.seq])
    raise AssertionError("mission upload timed out")


def _fly_mission(api_port: int, sysid: int) -> None:
    """Vehicle ``sysid``: take off to 2 m, fly 2 m north, land there (pymavlink, API port)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{api_port}", source_system=255,
                                      source_component=190, dialect="common")
    try:
        assert conn.wait_heartbeat(timeout=WALL) is not None
        origin = frames.TangentPlane(*wire.DEFAULT_HOME)

        def item(seq: int, command: int, north: float, up: float):
            lat, lon, _ = origin.to_global(0.0, north, 0.0)
            return conn.mav.mission_item_int_encode(
                sysid, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, int(seq == 0), 1,
                0, 0, 0, NAN, round(lat * 1e7), round(lon * 1e7), up, 0)

        items = [item(0, M.MAV_CMD_NAV_TAKEOFF, 0.0, 2.0),
                 item(1, M.MAV_CMD_NAV_WAYPOINT, 2.0, 2.0),
                 item(2, M.MAV_CMD_NAV_LAND, 2.0, 0.0)]
        assert _upload(conn, sysid, items) == M.MAV_MISSION_ACCEPTED
        ready = M.MAV_SYS_STATUS_PREARM_CHECK  # armable (its EKF converged), as QGC waits
        assert conn.recv_match(type="SYS_STATUS", blocking=True, timeout=WALL, condition=(
            f"SYS_STATUS.onboard_control_sensors_health & {ready}")) is not None
        for command, params in ((M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                          wire.PX4_MAIN_AUTO,
                                                          wire.PX4_AUTO_MISSION)),
                                (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,))):
            conn.mav.command_long_send(sysid, 1, command, 0, *params,
                                       *[0.0] * (7 - len(params)))
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=WALL,
                                  condition=f"COMMAND_ACK.command=={command}")
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        armed_seen, end = False, time.monotonic() + WALL
        while time.monotonic() < end:  # flown to the end: armed, then disarmed after landing
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if hb is None or hb.get_srcComponent() != 1:
                continue
            armed = bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            armed_seen |= armed
            if armed_seen and not armed:
                return
        raise AssertionError("the mission did not end with a landing")
    finally:
        conn.close()


def test_three_instances_are_independent_vehicles() -> None:
    gcs = free_port()
    zport = free_port(tcp=True, count=3)
    gcs_port = SharedGcsPort(gcs)
    watch = StateWatch()
    with ExitStack() as stack:
        stack.callback(gcs_port.close)
        # the helper gives each vehicle its own GCS port; the later --gcs wins: one for all
        vehicles = [stack.enter_context(sitl("--gcs", f"127.0.0.1:{gcs}", "--zenoh-listen",
                                             f"tcp/127.0.0.1:{zport + i}", instance=i,
                                             zenoh=True))
                    for i in range(3)]
        endpoints = tuple(f"tcp/127.0.0.1:{zport + i}" for i in range(3))
        session = stack.enter_context(zenoh.open(ClientOptions(connect=endpoints).config()))
        stack.enter_context(session.declare_subscriber("morphquad/*/state", watch))

        # each answers on its own API port with its own system id
        for i, v in enumerate(vehicles):
            assert _heartbeat_sysid(v.api) == i + 1
        # one ground-station port hears all three, each from its own address
        gcs_port.receive(lambda _got: len(gcs_port.address) == 3)
        assert set(gcs_port.address) == {1, 2, 3}
        assert len(set(gcs_port.address.values())) == 3

        # a command is answered by the vehicle it is addressed to, and only by it: vehicle 1
        # gets one for system 2, then one of its own; it answers in order, so its answer to
        # the second (the event waited for) comes after any answer it gave the first
        gcs_port.command(1, 2, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        gcs_port.command(1, 1, M.MAV_CMD_GET_HOME_POSITION)
        gcs_port.command(2, 2, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

        def acks(got: list, command: int) -> set[int]:
            return {m.get_srcSystem() for m in got
                    if m.get_type() == "COMMAND_ACK" and m.command == command}

        got = gcs_port.receive(lambda got: 1 in acks(got, M.MAV_CMD_GET_HOME_POSITION)
                               and 2 in acks(got, M.MAV_CMD_REQUEST_MESSAGE))
        assert acks(got, M.MAV_CMD_GET_HOME_POSITION) == {1}
        assert acks(got, M.MAV_CMD_REQUEST_MESSAGE) == {2}

        # a mission flown by vehicle 2 moves vehicle 2 only
        _fly_mission(vehicles[1].api, 2)
        time.sleep(0.5)  # the last samples arrive
        with watch.lock:
            assert set(watch.first) == {1, 2, 3}
            assert watch.max_up[2] > 1.5
            # the truth (Zenoh state) where it landed, 2 m north: the default (realistic) world
            # flies on the GNSS-aided estimate, about 1 m RMS off the truth (README; 1.3 m seen)
            assert math.dist(watch.last[2][:2], (0.0, 2.0)) < 2.0
            for other in (1, 3):
                assert watch.max_shift[other] < 0.01, (other, watch.max_shift)
                # and they were running all along: their clocks covered the flight
                assert watch.t_us[other][1] - watch.t_us[other][0] > 5_000_000
        for i, v in enumerate(vehicles):
            assert v.process.poll() is None, f"vehicle {i + 1} ended:\n{v.output()}"
