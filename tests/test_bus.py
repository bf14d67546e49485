"""The vehicle side of the Zenoh state bus, with real sessions on loopback (one port per test,
every session closed)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from _bus_helpers import SyntheticSamples, client_of, vehicle_bus, wait_for

from autopilot import wire
from gcs_scripts.link.ports import free_port
from gcs_scripts.link.zenoh_config import open_session
from gcs_scripts.runs.capture import Capture, fetch_schema
from gcs_scripts.runs.rundir import open_run
from sitl.bus import (
    BusError,
    BusOptions,
    StateBus,
    add_bus_arguments,
    bus_from_args,
    bus_options_from_args,
    session_config,
)

ROOT = Path(__file__).resolve().parents[1]


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args(list(argv))


# --- options -----------------------------------------------------------------------------------


def test_default_session_is_a_loopback_peer_without_scouting() -> None:
    options = bus_options_from_args(_parse(), instance=2)
    assert options == BusOptions(mode="peer", listen=("tcp/127.0.0.1:7449",), connect=())
    config = options.config()
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7449"]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False


def test_options_join_a_router_or_switch_the_bus_off() -> None:
    args = _parse("--zenoh-mode", "client", "--zenoh-connect", "tcp/10.0.0.5:7447")
    assert bus_options_from_args(args, 0) == BusOptions("client", (), ("tcp/10.0.0.5:7447",))
    args = _parse("--zenoh-listen", "tcp/0.0.0.0:8000", "--zenoh-connect", "tcp/10.0.0.5:7447")
    assert bus_options_from_args(args, 0) == BusOptions(
        "peer", ("tcp/0.0.0.0:8000",), ("tcp/10.0.0.5:7447",)
    )
    assert bus_from_args(_parse("--no-zenoh"), sysid=1, instance=0) is None
    bus = bus_from_args(_parse(), sysid=3, instance=2)
    assert isinstance(bus, StateBus) and not bus.is_open  # opening is the caller's `with`


def test_inconsistent_options_are_refused_with_a_reason() -> None:
    with pytest.raises(BusError, match="needs --zenoh-connect"):
        bus_options_from_args(_parse("--zenoh-mode", "client"), 0)
    with pytest.raises(BusError, match="does not apply"):
        bus_options_from_args(
            _parse("--zenoh-mode", "client", "--zenoh-connect", "tcp/a:1", "--zenoh-listen", "x"),
            0,
        )
    with pytest.raises(BusError, match="unknown"):
        session_config("bogus")


def test_a_port_in_use_is_a_clear_error_and_leaves_nothing_open() -> None:
    port = free_port(tcp=True)
    with vehicle_bus(port):
        second = vehicle_bus(port)
        with pytest.raises(BusError, match=r"Address already in use.*--zenoh-listen"):
            second.open()
        assert not second.is_open


def test_a_bad_endpoint_is_a_clear_error() -> None:
    bus = StateBus(BusOptions(listen=("tcp/127.0.0.1",)), 1)
    with pytest.raises(BusError, match="invalid socket address"):
        bus.open()


# --- schema and records --------------------------------------------------------------------------


def _plain_dtype(layout: dict) -> np.dtype:
    """What a tool that does not import morphquad does with a topic's schema entry."""
    return np.dtype(
        {
            "names": [f["name"] for f in layout["fields"]],
            "formats": [
                (f["type"], f["count"]) if f["count"] > 1 else f["type"] for f in layout["fields"]
            ],
            "offsets": [f["offset"] for f in layout["fields"]],
            "itemsize": layout["size"],
        }
    )


def test_the_schema_served_on_the_bus_decodes_every_topic() -> None:
    """A tool that knows only Zenoh and the schema decodes a sample of every topic."""
    port = free_port(tcp=True)
    source = SyntheticSamples()
    with vehicle_bus(port) as bus, open_session(client_of(port)) as tool:
        sub = tool.declare_subscriber("morphquad/1/*", zenoh.handlers.FifoChannel(1000))
        schema = fetch_schema(tool, sysid=1, timeout_s=20)
        assert schema == wire.schema()
        wait_for(lambda: bus.subscribed, what="the subscription to reach the vehicle")
        sent = {}
        for k in range(1000):  # ticks 1..1000 hold every topic at least once
            for topic, payload in source.records((k + 1) * 1000).items():
                sent.setdefault(topic, payload)
                bus.publish({topic: payload})
        bus.flush()
        got: dict[str, bytes] = {}
        deadline = time.monotonic() + 20
        while len(got) < len(wire.TOPICS) and time.monotonic() < deadline:
            sample = sub.handler.try_recv()
            if sample is None:
                time.sleep(0.01)
                continue
            topic = str(sample.key_expr).rsplit("/", 1)[-1]
            got.setdefault(topic, sample.payload.to_bytes())
    assert set(got) == set(wire.TOPICS)
    for topic, layout in schema["topics"].items():
        dt = _plain_dtype(layout)
        first = np.frombuffer(got[topic], dtype=dt)[0]
        expected = np.frombuffer(sent[topic], dtype=wire.RECORDS[topic])[0]
        assert first["seq"] == 0
        assert first["t_us"] == expected["t_us"]
        for name in dt.names:
            np.testing.assert_array_equal(first[name], expected[name])
    state = np.frombuffer(got["state"], _plain_dtype(schema["topics"]["state"]))
    np.testing.assert_allclose(state["pos"][0], SyntheticSamples.expected_pos(1000))
    event = np.frombuffer(got["event"], _plain_dtype(schema["topics"]["event"]))
    assert event["text"][0] == b"synthetic" and event["kind"][0] == wire.EVENT_MODE


def test_the_schema_is_put_once_at_start_for_tools_already_listening() -> None:
    """A tool that listens before the vehicle starts gets the schema without asking."""
    port = free_port(tcp=True)
    tool_options = client_of(port).__class__(listen=(f"tcp/127.0.0.1:{port}",))
    with open_session(tool_options) as tool:
        sub = tool.declare_subscriber("morphquad/7/schema", zenoh.handlers.FifoChannel(10))
        with StateBus(BusOptions(connect=(f"tcp/127.0.0.1:{port}",)), sysid=7):
            sample = None
            deadline = time.monotonic() + 10
            while sample is None and time.monotonic() < deadline:
                sample = sub.handler.try_recv()
                time.sleep(0.01)
    assert sample is not None, "the schema put did not arrive"
    assert json.loads(sample.payload.to_bytes()) == wire.schema()


def test_fast_ticks_are_coalesced_into_whole_records_in_order() -> None:
    """Unpaced, several ticks go out per message, always whole records, never reordered."""
    port = free_port(tcp=True)
    source = SyntheticSamples()
    payloads: list[bytes] = []
    with vehicle_bus(port) as bus, open_session(client_of(port)) as tool:
        sub = tool.declare_subscriber("morphquad/1/state", zenoh.handlers.FifoChannel(100000))
        wait_for(lambda: bus.subscribed, what="the subscription")
        for k in range(5000):
            bus.publish(source.records((k + 1) * 1000))
        bus.flush()
        size = wire.RECORDS["state"].itemsize
        deadline = time.monotonic() + 20
        while sum(len(p) for p in payloads) < 5000 * size and time.monotonic() < deadline:
            sample = sub.handler.try_recv()
            if sample is None:
                time.sleep(0.005)
            else:
                payloads.append(sample.payload.to_bytes())
        stats = bus.stats
    assert all(len(p) % size == 0 for p in payloads)
    records = np.frombuffer(b"".join(payloads), wire.RECORDS["state"])
    np.testing.assert_array_equal(records["seq"], np.arange(5000))
    np.testing.assert_array_equal(records["t_us"], np.arange(1, 5001) * 1000)
    assert len(payloads) < 5000  # coalesced: fewer messages than ticks
    assert stats.records["state"] == 5000 and stats.put_failures == 0


def test_the_vehicle_can_wait_for_a_subscriber_before_it_starts() -> None:
    port = free_port(tcp=True)
    with vehicle_bus(port) as bus:
        assert bus.wait_for_subscriber(0.2) is False  # nobody there
        with open_session(client_of(port)) as tool:
            sub = tool.declare_subscriber("morphquad/1/**", zenoh.handlers.FifoChannel(10))
            assert bus.wait_for_subscriber(30.0) is True
            assert bus.subscribed
            sub.undeclare()


def test_a_failed_put_is_counted_not_raised() -> None:
    bus = vehicle_bus(free_port(tcp=True)).open()
    try:
        bus._session.close()  # the transport dies under the loop's feet
        rec = np.zeros(1, wire.RECORDS["state"]).tobytes()
        bus.publish({"state": rec})
        bus.flush()
        assert bus.stats.put_failures == 1
        assert bus.stats.last_error
    finally:
        bus.close()
    assert not bus.is_open
    bus.close()  # idempotent
    bus.publish({"state": rec})  # a closed bus ignores samples rather than failing the loop


# --- the SITL loop with the bus ------------------------------------------------------------------


@pytest.mark.slow
def test_sitl_loop_at_full_speed_is_captured_whole_and_byte_exact(tmp_path) -> None:
    """The SITL's loop in its own process, unpaced, with the bus: the capture holds every
    sample, and its bytes are those the offline recorder writes for the same ticks."""
    from gcs_scripts.bench.state_bus import bench_vehicle, start_bench_vehicle
    from sitl.offline import Recorder

    ticks = 3000
    port = free_port(tcp=True)
    child = start_bench_vehicle(port, ticks * 1e-3, 0.0, tmp_path / "child.npz", cwd=ROOT)
    try:
        with Capture(tmp_path / "run", zenoh_options=client_of(port), schema_timeout_s=60) as cap:
            out, _ = child.communicate(timeout=120)
            wait_for(
                lambda: (
                    cap.samples.get("state", 0) >= ticks + 1
                    and cap.samples.get("estimate", 0) >= ticks
                ),
                what="all samples at the capture",
            )
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 0
    assert json.loads(out.splitlines()[-1])["put_failures"] == 0
    manifest = cap.manifest
    assert manifest["lost_total"] == 0
    assert manifest["samples"]["state"] == ticks + 1

    # the same vehicle, recorded offline in this process
    loop, builder = bench_vehicle()
    offline = {t: bytearray() for t in wire.TOPICS}
    recorder = Recorder(builder, lambda topic, data: offline[topic].extend(data))
    t0 = loop.t_us
    offline["state"] += builder.state(t0)
    loop.attachments.append(recorder)
    loop.run_until(t0 + ticks * 1000)
    recorder.flush()
    run = open_run(tmp_path / "run")
    for topic in ("state", "reference", "control", "estimate"):
        captured = (tmp_path / "run" / "streams" / f"{topic}.bin").read_bytes()
        assert captured == bytes(offline[topic]), topic
    np.testing.assert_array_equal(run.stream("state")["t_us"], t0 + np.arange(ticks + 1) * 1000)
    assert run.lost_samples("state") == 0


@pytest.mark.slow
def test_seq_counts_every_tick_so_a_late_subscriber_sees_the_hole_as_a_gap() -> None:
    """Publishing pauses while nobody subscribes, but every sequence number keeps counting
    the ticks (and the timing samples, and the events): a subscriber that joins late, or one
    that is not matched yet, finds the samples it missed as a gap in ``seq``."""
    from sitl.build import mavlink_vehicle
    from sitl.bus import MATCH_CHECK_TICKS

    port = free_port(tcp=True)
    sim = mavlink_vehicle()
    with vehicle_bus(port) as bus:
        sim.publish_on(bus, lambda: (0, 0, 0.0, 1.0, 0))
        loop = sim.loop
        loop.run_until(10 * MATCH_CHECK_TICKS * 1000)  # nobody listens
        with open_session(client_of(port)) as tool:
            # state declared last: the vehicle takes declarations in order, so once it has
            # matched state it has the other two
            got: dict[str, list[bytes]] = {"timing": [], "control": [], "state": []}
            subs = [tool.declare_subscriber(wire.zenoh_key(1, t),
                                            lambda s, t=t: got[t].append(s.payload.to_bytes()))
                    for t in got]
            wait_for(lambda: bus.subscribed, what="the subscriber matched")
            t_sub = loop.t_us
            loop.run_until(t_sub + 4 * MATCH_CHECK_TICKS * 1000)
            bus.flush()
            wait_for(lambda: len(got["timing"]) >= MATCH_CHECK_TICKS // 10, what="samples")
            time.sleep(0.3)
            for s in subs:
                s.undeclare()
    state = np.frombuffer(b"".join(got["state"]), dtype=wire.RECORDS["state"])
    control = np.frombuffer(b"".join(got["control"]), dtype=wire.RECORDS["control"])
    timing = np.frombuffer(b"".join(got["timing"]), dtype=wire.RECORDS["timing"])
    assert state.size >= 2 * MATCH_CHECK_TICKS
    assert int(state["t_us"][0]) > 9 * MATCH_CHECK_TICKS * 1000  # it joined late
    # the state after tick k is stamped k ms and numbered k, whoever was listening before
    np.testing.assert_array_equal(state["seq"], state["t_us"] // 1000)
    np.testing.assert_array_equal(control["seq"], control["t_us"] // 1000)
    np.testing.assert_array_equal(timing["seq"], timing["t_us"] // 10_000 - 1)


@pytest.mark.parametrize("world", ["paper", "realistic"])
def test_the_ekf_topic_carries_the_estimate_only_when_the_ekf_flies(world: str) -> None:
    """morphquad/<id>/ekf: the on-board EKF's estimate and covariance diagonal, one record a
    tick, decoded by its schema; the paper world (exact state) publishes none."""
    from sitl.build import mavlink_vehicle
    from sitl.config import load_config

    port = free_port(tcp=True)
    sim = mavlink_vehicle(load_config(None, world))
    with vehicle_bus(port) as bus, open_session(client_of(port)) as tool:
        got: dict[str, list[bytes]] = {"ekf": [], "state": []}
        subs = [tool.declare_subscriber(wire.zenoh_key(1, t),
                                        lambda s, t=t: got[t].append(s.payload.to_bytes()))
                for t in got]
        sim.publish_on(bus, lambda: (0, 0, 0.0, 1.0, 0))
        wait_for(lambda: bus.subscribed, what="the subscriber matched")
        sim.loop.run_until(sim.loop.t_us + 3_000_000)
        bus.flush()
        wait_for(lambda: len(got["state"]) > 0, what="state samples")
        time.sleep(0.3)
        for s in subs:
            s.undeclare()
    ekf = np.frombuffer(b"".join(got["ekf"]), dtype=wire.dtype_from_schema(
        wire.schema()["topics"]["ekf"]))
    if world == "paper":
        assert ekf.size == 0
        return
    assert ekf.size >= 1000
    np.testing.assert_array_equal(np.diff(ekf["seq"].astype(np.int64)), 1)
    last = ekf[-1]
    assert np.all(last["var"] > 0.0) and np.all(np.isfinite(last["var"]))
    sim_ekf = sim.autopilot.ekf
    np.testing.assert_array_equal(last["var"], np.diag(sim_ekf.P))
    np.testing.assert_array_equal(last["pos"], sim_ekf.out[0:3])
    truth = sim.plant.state[0:3]
    assert np.linalg.norm(last["pos"] - truth) < 3.0 * np.sqrt(last["var"][0:3].sum()) + 0.5
