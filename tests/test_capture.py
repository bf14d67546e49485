"""``morphquad capture`` and the ``Capture`` API: real Zenoh sessions and real pymavlink links on
loopback, real run directories; every session and process a test starts, it stops."""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from _bus_helpers import (
    PacedPublisher,
    SyntheticSamples,
    client_of,
    vehicle_bus,
    wait_for,
)

from autopilot import wire
from gcs_scripts.link.ports import free_port
from gcs_scripts.link.tlog import TlogTap, TlogWriter
from gcs_scripts.runs.capture import Capture, CaptureError
from gcs_scripts.runs.rundir import open_run
from gcs_scripts.runs.stream_tally import SequenceTally
from sitl.bus import session_config

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


# --- sequence accounting -------------------------------------------------------------------------


def test_tally_counts_gaps_duplicates_restarts_and_wraps() -> None:
    tally = SequenceTally()
    seq = np.array([0, 1, 2, 5, 6, 6, 7, 10], np.uint32)
    assert tally.feed(seq, seq.astype(np.uint64) * 1000) == 4  # 3, 4 and 8, 9
    assert tally.feed(np.array([12], np.uint32), np.array([12000], np.uint64)) == 1  # 11
    assert (tally.samples, tally.lost, tally.duplicates, tally.restarts) == (9, 5, 1, 0)
    assert [g.as_dict() for g in tally.gaps] == [
        {"after_seq": 2, "lost": 2, "t_us": 5000},
        {"after_seq": 7, "lost": 2, "t_us": 10000},
        {"after_seq": 10, "lost": 1, "t_us": 12000},
    ]
    tally.feed(np.array([0, 1], np.uint32), np.array([0, 1000], np.uint64))  # vehicle restarted
    assert (tally.lost, tally.restarts) == (5, 1)
    wrap = SequenceTally()
    wrap.feed(np.array([2**32 - 2, 2**32 - 1, 0, 2], np.uint32), np.zeros(4, np.uint64))
    assert (wrap.lost, wrap.restarts) == (1, 0)


# --- Zenoh capture -------------------------------------------------------------------------------


@pytest.mark.slow
def test_capture_of_a_1khz_publisher_has_every_sample(tmp_path: Path) -> None:
    """A few seconds at 1 kHz, paced like the SITL: nothing lost, every value decodes."""
    port = free_port(tcp=True)
    out = tmp_path / "run"
    log = io.StringIO()
    with vehicle_bus(port) as bus:
        cap = Capture(
            out, zenoh_options=client_of(port), progress=log, manifest={"scenario": "synthetic"}
        )
        with cap:
            wait_for(lambda: bus.subscribed, what="the capture's subscription")
            publisher = PacedPublisher(bus, SyntheticSamples(), seconds=3.0, rate_hz=1000.0)
            publisher.start()
            publisher.join(timeout=60)
            wait_for(lambda: cap.samples.get("estimate", 0) >= 3000, what="the last samples")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "capture" and manifest["complete"] is True
    assert manifest["scenario"] == "synthetic"
    assert manifest["lost_total"] == 0
    assert manifest["lost_samples"] == dict.fromkeys(wire.TOPICS, 0)
    assert manifest["samples"]["state"] == 3000
    assert manifest["samples"]["timing"] == 300 and manifest["samples"]["event"] == 3
    state = manifest["capture"]["streams"]["state"]
    assert (state["first_seq"], state["last_seq"]) == (0, 2999)
    run = open_run(out)
    t = run.stream("state")["t_us"]
    np.testing.assert_array_equal(t, np.arange(1, 3001) * 1000)
    np.testing.assert_allclose(run.stream("state")["pos"], SyntheticSamples.expected_pos(t))
    assert len(run.join()["t_us"]) == 3000
    assert "no samples lost" in log.getvalue()


def test_lost_samples_are_found_by_sequence_number_and_reported(tmp_path: Path) -> None:
    port = free_port(tcp=True)
    log = io.StringIO()
    rec = np.zeros(1, wire.RECORDS["state"])
    skipped = {10, 11, 12, 50}
    with vehicle_bus(port) as bus:
        with Capture(tmp_path / "run", zenoh_options=client_of(port), progress=log) as cap:
            wait_for(lambda: bus.subscribed, what="the capture's subscription")
            for k in range(100):
                if k in skipped:
                    continue  # as if the network had dropped them
                rec["seq"], rec["t_us"] = k, k * 1000
                bus.publish({"state": rec.tobytes()})
            bus.flush()
            wait_for(lambda: cap.samples.get("state", 0) >= 96, what="the samples")
    manifest = cap.manifest
    assert manifest["lost_samples"]["state"] == 4 and manifest["lost_total"] == 4
    gaps = manifest["capture"]["streams"]["state"]["gaps"]
    assert gaps == [
        {"after_seq": 9, "lost": 3, "t_us": 13000},
        {"after_seq": 49, "lost": 1, "t_us": 51000},
    ]
    assert "LOST 4 samples (state 4)" in log.getvalue()
    assert open_run(tmp_path / "run").lost_samples("state") == 4


@pytest.mark.slow
def test_no_vehicle_is_a_clear_error_and_creates_nothing(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cap = Capture(out, zenoh_options=client_of(free_port(tcp=True)), schema_timeout_s=1.5)
    with pytest.raises(CaptureError, match=r"no record schema on morphquad/1/schema.*1.5 s"):
        cap.start()
    assert not out.exists()


def test_a_vehicle_with_another_record_layout_is_refused(tmp_path: Path) -> None:
    port = free_port(tcp=True)
    foreign = dict(wire.schema(), version=99)
    key = wire.zenoh_key(1, wire.SCHEMA_TOPIC)
    config = session_config("peer", [f"tcp/127.0.0.1:{port}"])
    with zenoh.open(config) as vehicle:
        vehicle.declare_queryable(key, lambda q: q.reply(key, json.dumps(foreign)))
        cap = Capture(tmp_path / "run", zenoh_options=client_of(port), schema_timeout_s=20)
        with pytest.raises(CaptureError, match="record version 99"):
            cap.start()
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_capture_waits_for_a_vehicle_that_starts_later(tmp_path: Path) -> None:
    """The capture is started first (as in a script); the vehicle comes up a moment later."""
    import threading

    port = free_port(tcp=True)
    ready = threading.Event()
    done = threading.Event()

    def vehicle() -> None:
        time.sleep(1.0)
        with vehicle_bus(port) as bus:
            ready.set()
            done.wait(30)
            bus.close()

    thread = threading.Thread(target=vehicle, daemon=True)
    thread.start()
    try:
        cap = Capture(tmp_path / "run", zenoh_options=client_of(port), schema_timeout_s=20)
        cap.start()
        assert ready.is_set()
        cap.stop()
    finally:
        done.set()
        thread.join(30)
    assert cap.manifest["complete"] is True


# --- MAVLink tlog --------------------------------------------------------------------------------


def _pymavlink_tool(name: str) -> str:
    script = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    if script is None:
        pytest.fail(f"pymavlink's {name} is not installed next to the interpreter")
    return script


def _mavlogdump() -> str:
    return _pymavlink_tool("mavlogdump.py")


def _read_tlog(path: Path) -> list:
    log = mavutil.mavlink_connection(str(path))
    msgs = []
    try:
        while (m := log.recv_match()) is not None:
            msgs.append(m)
    finally:
        log.close()
    return msgs


@pytest.mark.slow
def test_tlog_of_a_real_pymavlink_exchange_opens_with_pymavlink(tmp_path: Path) -> None:
    """A vehicle-like pymavlink sender and the capture's GCS heartbeat: both directions are in
    the tlog, which mavutil and mavlogdump.py read as they are."""
    zport, uport = free_port(tcp=True), free_port()
    out = tmp_path / "run"
    vehicle = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{uport}", source_system=1, source_component=1
    )
    try:
        with vehicle_bus(zport):
            cap = Capture(
                out,
                zenoh_options=client_of(zport),
                mavlink=f"udpin:127.0.0.1:{uport}",
                mavlink_heartbeat=True,
            )
            with cap:
                t0 = time.monotonic()
                heard_gcs = False
                k = 0
                while time.monotonic() - t0 < 20 and not (heard_gcs and k >= 50):
                    vehicle.mav.heartbeat_send(
                        mavutil.mavlink.MAV_TYPE_QUADROTOR,
                        mavutil.mavlink.MAV_AUTOPILOT_PX4,
                        mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        0,
                        3,
                    )
                    vehicle.mav.attitude_send(k, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0)
                    k += 1
                    m = vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
                    heard_gcs = heard_gcs or (m is not None and m.get_srcSystem() == 255)
                assert heard_gcs, "the capture's GCS heartbeat never reached the vehicle"
                time.sleep(0.3)
    finally:
        vehicle.close()
    mav = cap.manifest["capture"]["mavlink_packets"]
    assert mav["received"] >= 100 and mav["sent"] >= 1
    msgs = _read_tlog(out / "telemetry.tlog")
    assert len(msgs) == mav["received"] + mav["sent"]
    attitude = [m for m in msgs if m.get_type() == "ATTITUDE"]
    assert len(attitude) >= 50 and attitude[0].roll == pytest.approx(0.1)
    assert attitude[0].get_srcSystem() == 1
    gcs = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255]
    assert gcs and gcs[0].type == mavutil.mavlink.MAV_TYPE_GCS
    stamps = [m._timestamp for m in msgs]
    assert min(np.diff(stamps)) > -0.01  # in order (two threads write: within a lock's wait)
    assert abs(stamps[0] - time.time()) < 120  # UNIX time, as tlog readers expect
    dump = subprocess.run(
        [sys.executable, _mavlogdump(), "--types", "ATTITUDE", str(out / "telemetry.tlog")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert dump.returncode == 0, dump.stderr
    assert dump.stdout.count("ATTITUDE") == len(attitude)
    png = tmp_path / "roll.png"
    graph = subprocess.run(
        [sys.executable, _pymavlink_tool("mavgraph.py"), "--output", str(png),
         str(out / "telemetry.tlog"), "ATTITUDE.roll"],
        capture_output=True, text=True, timeout=120, env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert graph.returncode == 0, graph.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_tlog_tap_records_an_existing_connection_both_ways(tmp_path: Path) -> None:
    """A mission script's own connection: what it reads and what it sends go to the tlog."""
    port = free_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1)
    tlog = TlogWriter(tmp_path / "t.tlog")
    tap = TlogTap(gcs, tlog)
    try:
        for k in range(20):
            vehicle.mav.system_time_send(k, k)
        got = 0
        deadline = time.monotonic() + 20
        while got < 20 and time.monotonic() < deadline:
            if gcs.recv_match(type="SYSTEM_TIME", blocking=True, timeout=0.1) is not None:
                got += 1
        gcs.mav.command_long_send(1, 1, wire.MAV_CMD_FOLD, 0, 2, 0, 0, 0, 0, 0, 0)
    finally:
        tap.detach()
        tlog.close()
        gcs.close()
        vehicle.close()
    assert (tap.received, tap.sent) == (20, 1)
    msgs = _read_tlog(tmp_path / "t.tlog")
    assert [m.get_type() for m in msgs].count("SYSTEM_TIME") == 20
    fold = [m for m in msgs if m.get_type() == "COMMAND_LONG"]
    assert len(fold) == 1 and fold[0].command == wire.MAV_CMD_FOLD and fold[0].param1 == 2


# --- the command line ----------------------------------------------------------------------------


def _start_cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs_scripts.cli", "capture", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_cli_capture_stops_cleanly_on_a_signal(tmp_path: Path, signum: int) -> None:
    port = free_port(tcp=True)
    out = tmp_path / "run"
    with vehicle_bus(port) as bus:
        proc = _start_cli("--out", str(out), "--zenoh-connect", f"tcp/127.0.0.1:{port}")
        try:
            wait_for(lambda: bus.subscribed, timeout_s=60, what="the capture process")
            publisher = PacedPublisher(bus, SyntheticSamples(), seconds=1.5, rate_hz=1000.0)
            publisher.start()
            publisher.join(timeout=60)
            time.sleep(0.5)
            proc.send_signal(signum)
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is True
    assert manifest["capture"]["status"] == signal.Signals(signum).name
    assert manifest["samples"]["state"] == 1500 and manifest["lost_total"] == 0
    assert "no samples lost" in err
    assert open_run(out).stream("state").size == 1500


@pytest.mark.slow
def test_cli_capture_for_a_duration_and_without_a_vehicle(tmp_path: Path) -> None:
    port = free_port(tcp=True)
    with vehicle_bus(port):
        proc = _start_cli(
            "--out",
            str(tmp_path / "a"),
            "--zenoh-connect",
            f"tcp/127.0.0.1:{port}",
            "--duration",
            "0.5",
            "--quiet",
        )
        try:
            _, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err
    assert json.loads((tmp_path / "a" / "manifest.json").read_text())["capture"]["status"] == (
        "duration"
    )
    proc = _start_cli(
        "--out",
        str(tmp_path / "b"),
        "--zenoh-connect",
        f"tcp/127.0.0.1:{free_port(tcp=True)}",
        "--schema-timeout",
        "1",
    )
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1
    assert "no record schema" in err and "Traceback" not in err
    assert not (tmp_path / "b").exists()


@pytest.mark.slow
def test_a_killed_capture_keeps_what_it_had_written(tmp_path: Path) -> None:
    """SIGKILL gives no chance to clean up: the streams still hold whole records up to about
    the last flush, and the directory is still a run (its provisional manifest)."""
    port = free_port(tcp=True)
    out = tmp_path / "run"
    with vehicle_bus(port) as bus:
        proc = _start_cli("--out", str(out), "--zenoh-connect", f"tcp/127.0.0.1:{port}")
        try:
            wait_for(lambda: bus.subscribed, timeout_s=60, what="the capture process")
            publisher = PacedPublisher(bus, SyntheticSamples(), seconds=2.0, rate_hz=1000.0)
            publisher.start()
            publisher.join(timeout=60)
            time.sleep(1.0)  # more than the writers' flush interval
            proc.kill()
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is False and manifest["capture"]["status"] == "running"
    state = open_run(out).stream("state")
    assert state.size >= 1000  # at least all but the last second
    np.testing.assert_array_equal(state["seq"], np.arange(state.size))


def test_an_existing_run_is_not_overwritten(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "manifest.json").write_text("{}")
    # no vehicle on that port: the refusal (not "no record schema") shows it came first
    cap = Capture(out, zenoh_options=client_of(free_port(tcp=True)), schema_timeout_s=1)
    with pytest.raises(CaptureError, match="already holds a run"):
        cap.start()
    assert (out / "manifest.json").read_text() == "{}"


def test_capture_as_client_of_a_vehicle_that_is_the_router(tmp_path: Path) -> None:
    """--zenoh-mode router on the vehicle, --zenoh-mode client on the tool (no zenohd)."""
    from gcs_scripts.link.zenoh_config import ClientOptions
    from sitl.bus import BusOptions, StateBus

    port = free_port(tcp=True)
    endpoint = f"tcp/127.0.0.1:{port}"
    with StateBus(BusOptions(mode="router", listen=(endpoint,)), sysid=2) as bus:
        client = ClientOptions(mode="client", connect=(endpoint,))
        with Capture(tmp_path / "run", sysid=2, zenoh_options=client) as cap:
            wait_for(lambda: bus.subscribed, what="the client's subscription")
            source = SyntheticSamples()
            for k in range(200):
                bus.publish(source.records((k + 1) * 1000))
            bus.flush()
            wait_for(lambda: cap.samples.get("estimate", 0) >= 200, what="the samples")
    assert cap.manifest["samples"]["state"] == 200 and cap.manifest["lost_total"] == 0
    assert cap.manifest["sysid"] == 2
    assert cap.manifest["capture"]["zenoh"] == {
        "mode": "client",
        "connect": [endpoint],
        "listen": [],
    }
