"""Flood budgets (issue 13): a flood on one link is dropped undecoded past that link's budget,
counted (link stats, STATUSTEXT at most once a wall second, the stop summary, the Zenoh
``timing`` record), while a client on another link, and the flooder itself at the budgeted
rate, still get answers. The speed figures of a flood are ``morphquad bench --only flood``'s,
never asserted here."""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np
import pytest
from _sitl_process import sitl

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot import wire  # noqa: E402
from autopilot.mavlink.budget import (  # noqa: E402
    ANSWERS_BURST,
    ANSWERS_PER_TICK,
    INPUT_BURST,
    FloodBudget,
)
from gcs_scripts.bench.flood import _flood_frame, flood  # noqa: E402
from gcs_scripts.link.ports import free_port  # noqa: E402
from gcs_scripts.link.zenoh_config import ClientOptions, open_session  # noqa: E402
from sitl.build import mavlink_vehicle  # noqa: E402


def _frames(msgs: list, src: int = 250) -> list[bytes]:
    enc = M.MAVLink(None, src, 190)
    return [bytes(m.pack(enc)) for m in msgs]


def _request(sysid: int = 1, msg_id: int = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION):
    return M.MAVLink_command_long_message(sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id,
                                          0, 0, 0, 0, 0, 0)


class _Wire:
    """What a link of the vehicle wrote, decoded."""

    def __init__(self) -> None:
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.msgs: list = []

    def write(self, data: bytes) -> None:
        self.msgs.extend(self.parser.parse_buffer(data) or [])

    def of(self, name: str) -> list:
        return [m for m in self.msgs if m.get_type() == name]


def test_buckets_pass_a_burst_then_the_refill_rate() -> None:
    b = FloodBudget(input_per_tick=2, input_burst=10, answers_per_tick=0.5, answers_burst=4)
    b.refill(0)
    admitted = [b.admit(M.MAVLINK_MSG_ID_COMMAND_LONG) for _ in range(20)]
    assert admitted.count("") == 4 and admitted[4:10] == ["budget: answers"] * 6
    assert admitted[10:] == ["budget: input"] * 10  # every frame looked at costs input
    b.refill(10_000)  # ten ticks later: 20 input tokens (capped at 10), 5 answers (cap 4)
    assert [b.admit(M.MAVLINK_MSG_ID_COMMAND_LONG) for _ in range(5)].count("") == 4
    assert b.admit(M.MAVLINK_MSG_ID_HEARTBEAT) == ""  # not a request: input budget only


def test_a_flooded_link_is_bounded_and_counted_while_another_link_is_answered() -> None:
    sim = mavlink_vehicle()
    vehicle = sim.mavlink
    assert vehicle is not None
    wall = [1000.0]
    vehicle.wall_clock = lambda: wall[0]
    flooded, other = _Wire(), _Wire()
    lf = vehicle.add_link("gcs", "gcs", flooded.write)
    lo = vehicle.add_link("api", "api", other.write)
    sim.loop.run_until(50_000)
    flood_dgram = _frames([_request()])[0]
    legit = _frames([_request()], src=245)[0]
    ticks = 500
    for k in range(ticks):
        t = sim.loop.t_us
        for _ in range(20):  # 20 000 requests per second of simulated time
            vehicle.receive(lf, flood_dgram, t)
        if k % 50 == 0:
            vehicle.receive(lo, legit, t)
        sim.loop.tick()
        if k % 100 == 0:
            wall[0] += 0.25
            vehicle.wall_heartbeat()
    sent = 20 * ticks
    acked = [a for a in flooded.of("COMMAND_ACK") if a.command == M.MAV_CMD_REQUEST_MESSAGE]
    bound = ANSWERS_BURST + ANSWERS_PER_TICK * ticks + 1
    assert 0 < len(acked) <= bound, (len(acked), bound)  # the flooder: answered, at the rate
    assert lf.stats.rx_over_budget == sent - lf.stats.rx_messages > sent - bound - INPUT_BURST
    assert set(lf.stats.by_reason) <= {"budget: answers", "budget: input"}
    assert lo.stats.rx_over_budget == 0
    legit_acks = [a for a in other.of("COMMAND_ACK") if a.target_system == 245]
    assert len(legit_acks) == ticks // 50  # every legitimate request answered
    assert vehicle.rx_over_budget == lf.stats.rx_over_budget
    # told on every link, at most once per wall second (1.25 s of wall time passed here)
    for w in (flooded, other):
        texts = [m.text for m in w.of("STATUSTEXT") if m.text.startswith("Flood")]
        assert 1 <= len(texts) <= 2 and "gcs" in texts[0] and "api" not in texts[0], texts


@pytest.mark.slow
def test_a_flood_of_a_real_process_is_counted_and_the_other_link_still_answered() -> None:
    zport = free_port(tcp=True)
    with sitl("--zenoh-listen", f"tcp/127.0.0.1:{zport}", speed="1", zenoh=True) as v:
        api = mavutil.mavlink_connection(f"udpin:127.0.0.1:{v.api}", source_system=245,
                                         source_component=190)
        timing: list[bytes] = []
        session = open_session(ClientOptions(connect=(f"tcp/127.0.0.1:{zport}",)))
        try:
            sub = session.declare_subscriber(wire.zenoh_key(v.sysid, "timing"),
                                             lambda s: timing.append(s.payload.to_bytes()))
            assert api.wait_heartbeat(timeout=60) is not None
            stop = threading.Event()
            flooder = threading.Thread(target=flood, args=(
                ("127.0.0.1", v.gcs_local), _flood_frame("REQUEST_MESSAGE", v.sysid), 20_000,
                3.0, stop), daemon=True)
            flooder.start()
            asked = answered = 0
            flood_texts = []
            t_end = time.monotonic() + 3.0
            next_ask = time.monotonic() + 0.5
            while time.monotonic() < t_end:
                if time.monotonic() >= next_ask:
                    next_ask += 0.2
                    api.mav.send(_request(v.sysid))
                    asked += 1
                msg = api.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True,
                                     timeout=0.05)
                if msg is None:
                    continue
                if msg.get_type() == "STATUSTEXT":
                    if msg.text.startswith("Flood"):
                        flood_texts.append(msg.text)
                elif (msg.command == M.MAV_CMD_REQUEST_MESSAGE and msg.target_system == 245
                      and msg.result == M.MAV_RESULT_ACCEPTED):
                    answered += 1
            stop.set()
            flooder.join(timeout=10)
            time.sleep(0.5)
            del sub
        finally:
            session.close()
            api.close()
        code = v.stop()
        out = v.output()
    assert code == 0, out
    assert asked >= 10 and answered >= asked - 1, (asked, answered)
    assert flood_texts and len(flood_texts) <= 4, flood_texts  # at most once a second
    summary = v.vehicle.status["summary"]
    assert summary["mavlink_rx_over_budget"] > 10_000, summary
    assert "over the flood budget" in out
    records = np.frombuffer(b"".join(timing), dtype=wire.RECORDS["timing"])
    assert records.size and int(records["mav_over_budget"].max()) > 10_000


def test_the_loopback_flooder_is_bounded() -> None:
    recv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    recv.bind(("127.0.0.1", 0))
    try:
        t0 = time.monotonic()
        sent = flood(recv.getsockname(), b"x", 1000, 0.3, threading.Event())
        assert sent <= 300 and time.monotonic() - t0 < 2.0
    finally:
        recv.close()
