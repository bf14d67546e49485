"""flight.ulg, the PX4 log of a run, judged by PX4's own reader (pyulog's ``ULog``, its
``ulog_info`` and ``ulog2csv`` commands): written by ``morphquad sim``, by ``morphquad
capture`` (a real Zenoh session on loopback) and by ``morphquad report --ulog``; its topics
hold the run's streams in PX4's frames, at the streams' rates."""

from __future__ import annotations

import csv
import io
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _bus_helpers import PacedPublisher, SyntheticSamples, client_of, vehicle_bus, wait_for
from pyulog import ULog

from autopilot import frames, wire
from gcs_scripts.analysis.flight_log import (
    ARMING_STATE_ARMED,
    ULOG_NAME,
    log_messages,
    servo_control,
)
from gcs_scripts.analysis.ulog import _CHUNK_BYTES, LogMessage, Topic, TopicSamples, write_ulog
from gcs_scripts.cli import main
from gcs_scripts.link.ports import free_port
from gcs_scripts.runs.capture import Capture
from gcs_scripts.runs.rundir import open_run

BIN = Path(sys.executable).parent
f32 = np.float32


@pytest.fixture(scope="module")
def square(sim_square_run: Path):
    """(run, parsed flight.ulg, {topic: data dict}) of the sim fixture's square flight."""
    log = ULog(str(sim_square_run / ULOG_NAME))
    data = {d.name: d.data for d in log.data_list}
    return open_run(sim_square_run), log, data


@pytest.mark.slow
def test_sim_writes_a_flight_ulg_that_pyulog_reads_whole(square) -> None:
    run, log, data = square
    assert not log.file_corruption
    assert log.msg_info_dict["sys_name"] == "morphquad"
    assert log.msg_info_dict["morphquad_scenario"] == "square"
    assert {d.multi_id for d in log.data_list} == {0}
    state, ref, ctl = (run.stream(t) for t in ("state", "reference", "control"))
    for topic, stream in (
        ("vehicle_local_position", state), ("vehicle_attitude", state),
        ("vehicle_angular_velocity", state), ("morphquad_arms", state),
        ("morphquad_rotors", state), ("vehicle_local_position_setpoint", ref),
        ("actuator_servos", ref), ("morphquad_configuration", ref),
        ("vehicle_attitude_setpoint", ctl), ("actuator_motors", ctl),
        ("morphquad_control", ctl), ("morphquad_estimate", run.stream("estimate")),
    ):
        np.testing.assert_array_equal(data[topic]["timestamp"], stream["t_us"], err_msg=topic)
    # the truth at 1 kHz: one sample per simulated millisecond
    assert set(np.diff(data["vehicle_local_position"]["timestamp"])) == {1000}
    assert log.start_timestamp == 0 and log.last_timestamp == state["t_us"][-1]


@pytest.mark.slow
def test_local_position_is_the_state_stream_in_ned_to_float32_precision(square) -> None:
    """x north = ENU y, y east = ENU x, z down = -ENU z: each value is the float64 state
    rounded once to float32 (PX4's type), so the comparison is exact equality."""
    run, _, data = square
    lp, state = data["vehicle_local_position"], run.stream("state")
    pos, vel = state["pos"], state["vel"]
    for name, values in (("x", pos[:, 1]), ("y", pos[:, 0]), ("z", -pos[:, 2]),
                         ("vx", vel[:, 1]), ("vy", vel[:, 0]), ("vz", -vel[:, 2])):
        np.testing.assert_array_equal(lp[name], values.astype(f32), err_msg=name)
    np.testing.assert_array_equal(lp["timestamp_sample"], state["t_us"])
    assert lp["xy_valid"].all() and lp["z_valid"].all()
    assert lp["ref_lat"][0] == wire.DEFAULT_HOME[0] and lp["ref_lon"][0] == wire.DEFAULT_HOME[1]


@pytest.mark.slow
def test_global_position_is_the_state_on_the_map_at_10_hz(square) -> None:
    """Back through the tangent plane around home, lat/lon give the state's east/north to a
    micrometre; alt (float32, as PX4's) its height to float32 precision."""
    run, _, data = square
    gp, state = data["vehicle_global_position"], run.stream("state")
    assert set(np.diff(gp["timestamp"])) == {100_000}
    assert gp["lat_lon_valid"].all() and gp["alt_valid"].all()
    plane = frames.TangentPlane(*wire.DEFAULT_HOME)
    rows = np.searchsorted(state["t_us"], gp["timestamp"])
    np.testing.assert_array_equal(state["t_us"][rows], gp["timestamp"])
    for i in range(0, len(rows), 20):
        east, north, up = plane.to_local(gp["lat"][i], gp["lon"][i], float(gp["alt"][i]))
        x, y, z = state["pos"][rows[i]]
        assert (east, north) == pytest.approx((x, y), abs=1e-6)
        assert up == pytest.approx(z, abs=1e-4)


@pytest.mark.slow
def test_attitude_rates_and_heading_are_px4s_frames(square) -> None:
    """Quaternion FRD->NED (w, x, y, z) as MAVLink's ATTITUDE_QUATERNION carries it, rates
    FRD, heading NED: checked on sampled ticks against the scalar conversions of
    autopilot.frames (float32 precision)."""
    run, _, data = square
    state = run.stream("state")
    att, rates, lp = (data[t] for t in ("vehicle_attitude", "vehicle_angular_velocity",
                                        "vehicle_local_position"))
    for k in np.linspace(0, len(state) - 1, 25).astype(int):
        roll, pitch, yaw = state["euler"][k]
        q = [att[f"q[{i}]"][k] for i in range(4)]
        np.testing.assert_allclose(q, frames.quat_ned_frd(roll, pitch, yaw), atol=2e-7)
        xyz = [rates[f"xyz[{i}]"][k] for i in range(3)]
        np.testing.assert_allclose(xyz, frames.flu_to_frd(state["rates"][k]), rtol=1e-6,
                                   atol=1e-9)
        heading = frames.euler_enu_to_ned(roll, pitch, yaw)[2]
        assert lp["heading"][k] == pytest.approx(heading, abs=2e-7)


@pytest.mark.slow
def test_arms_servos_motors_and_the_configuration_topic(square) -> None:
    run, _, data = square
    state, ref, ctl = (run.stream(t) for t in ("state", "reference", "control"))
    for i in range(4):
        np.testing.assert_array_equal(data["morphquad_arms"][f"sigma[{i}]"], state["sigma"][:, i])
        np.testing.assert_array_equal(data["morphquad_rotors"][f"omega[{i}]"],
                                      state["omega"][:, i])
        servo = data["actuator_servos"][f"control[{i}]"]
        # the servo travel -1..1 maps back onto the arm set points with wire.arm_angle
        np.testing.assert_allclose([wire.arm_angle(v) for v in servo[::997]],
                                   ref["sigma"][::997, i], atol=1e-6)
        np.testing.assert_array_equal(data["actuator_motors"][f"control[{i}]"],
                                      (ctl["omega_cmd"][:, i] / 500.0).astype(f32))
    assert np.isnan(data["actuator_servos"]["control[4]"]).all()
    assert np.isnan(data["actuator_motors"]["control[11]"]).all()
    assert set(data["morphquad_configuration"]["configuration"]) == {1, 2, 3, 4, 5, 6}
    np.testing.assert_array_equal(data["morphquad_configuration"]["configuration"], ref["config"])
    np.testing.assert_array_equal(servo_control(np.array([0.0, np.pi / 2, np.pi])), [-1, 0, 1])


@pytest.mark.slow
def test_vehicle_status_says_armed_in_a_mission_at_each_change_and_10_hz(square) -> None:
    run, _, data = square
    status = data["vehicle_status"]
    assert set(status["nav_state"]) == {3}  # NAVIGATION_STATE_AUTO_MISSION
    assert set(status["arming_state"]) == {ARMING_STATE_ARMED}
    assert set(np.diff(status["timestamp"])) == {100_000}
    assert len(status["timestamp"]) == len(run.stream("reference")) // 100


@pytest.mark.slow
def test_parameters_and_logged_messages_are_the_runs(square) -> None:
    run, log, _ = square
    params = run.manifest["parameters"]
    assert set(log.initial_parameters) == set(params)
    for name, value in params.items():
        assert log.initial_parameters[name] == pytest.approx(value, rel=1e-7), name
    events = run.stream("event")
    got = [(m.timestamp, m.log_level_str(), m.message) for m in log.logged_messages]
    assert got == [(int(e["t_us"]), "INFO", e["text"].decode()) for e in events]
    assert any("fold to O done" in text for _, _, text in got)


@pytest.mark.slow
def test_ulog_info_and_ulog2csv_read_it(sim_square_run: Path, square, tmp_path: Path) -> None:
    run, _, _ = square
    ulg = sim_square_run / ULOG_NAME
    info = subprocess.run([BIN / "ulog_info", ulg], capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    assert "corruption" not in info.stdout
    assert "vehicle_local_position (0, " in info.stdout and "60001" in info.stdout
    out = subprocess.run([BIN / "ulog2csv", "-o", tmp_path, "-m", "vehicle_local_position", ulg],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    (table,) = tmp_path.glob("*vehicle_local_position_0.csv")
    rows = list(csv.DictReader(io.StringIO(table.read_text())))
    assert len(rows) == len(run.stream("state"))
    k = len(rows) // 2
    assert float(rows[k]["x"]) == pytest.approx(run.stream("state")["pos"][k, 1], rel=1e-6)


@pytest.mark.slow
def test_report_regenerates_the_same_ulog_for_an_older_run(sim_square_run: Path,
                                                           tmp_path: Path) -> None:
    older = tmp_path / "older"
    shutil.copytree(sim_square_run, older)
    (older / ULOG_NAME).unlink()
    assert main(["report", str(older), "--no-figures", "--ulog"]) == 0
    assert (older / ULOG_NAME).read_bytes() == (sim_square_run / ULOG_NAME).read_bytes()


def test_capture_writes_flight_ulg_of_what_it_received(tmp_path: Path) -> None:
    """A real Zenoh capture of a 1 kHz publisher: its flight.ulg holds every state sample."""
    port = free_port(tcp=True)
    out = tmp_path / "run"
    with vehicle_bus(port) as bus:
        with Capture(out, zenoh_options=client_of(port)) as cap:
            wait_for(lambda: bus.subscribed, what="the capture's subscription")
            publisher = PacedPublisher(bus, SyntheticSamples(), seconds=1.0, rate_hz=1000.0)
            publisher.start()
            publisher.join(timeout=60)
            wait_for(lambda: cap.samples.get("estimate", 0) >= 1000, what="the last samples")
    state = open_run(out).stream("state")
    lp = ULog(str(out / ULOG_NAME)).get_dataset("vehicle_local_position").data
    np.testing.assert_array_equal(lp["timestamp"], state["t_us"])
    np.testing.assert_array_equal(lp["x"], state["pos"][:, 1].astype(f32))
    np.testing.assert_array_equal(lp["z"], (-state["pos"][:, 2]).astype(f32))


# --- the format writer ------------------------------------------------------------------------


POINT = Topic("point", (("uint64_t", "timestamp", 0), ("float", "xy", 2), ("char", "tag", 4),
                        ("int16_t", "n", 0)))


def test_the_writer_lays_out_the_documented_format(tmp_path: Path) -> None:
    records = np.zeros(3, POINT.dtype)
    records["timestamp"] = [2000, 1000, 3000]  # out of order: the file is in time order
    records["xy"] = [[1, 2], [3, 4], [5, 6]]
    records["tag"] = [b"ab", b"cd", b"ef"]
    records["n"] = [-1, 0, 1]
    path = write_ulog(tmp_path / "t.ulg", [(POINT, records)], info={"sys_name": "x", "n": 3},
                      params={"P_F": 1.5, "P_I": 7}, logs=[LogMessage(1500, 4, "careful")])
    raw = path.read_bytes()
    assert raw[:8] == b"ULog\x01\x12\x35\x01"
    assert struct.unpack("<Q", raw[8:16])[0] == 1000  # the earliest timestamp
    assert struct.unpack("<HB", raw[16:19]) == (40, ord("B")) and raw[19:59] == bytes(40)
    log = ULog(str(path))
    assert not log.file_corruption
    assert log.message_formats["point"].fields == [
        ("uint64_t", 0, "timestamp"), ("float", 2, "xy"), ("char", 4, "tag"), ("int16_t", 0, "n")]
    data = log.get_dataset("point").data
    np.testing.assert_array_equal(data["timestamp"], [1000, 2000, 3000])
    np.testing.assert_array_equal(data["xy[1]"], [4, 2, 6])
    np.testing.assert_array_equal(data["n"], [0, -1, 1])
    assert log.msg_info_dict == {"sys_name": "x", "n": 3}
    assert log.initial_parameters == {"P_F": 1.5, "P_I": 7}
    (msg,) = log.logged_messages
    assert (msg.timestamp, msg.log_level_str(), msg.message) == (1500, "WARNING", "careful")
    # the logged message sits between the data messages of t = 1000 and t = 2000
    first = raw.index(struct.pack("<Q", 1000), 16)
    assert first < raw.index(b"careful") < raw.index(struct.pack("<Q", 2000))


def test_columns_and_records_give_the_same_file(tmp_path: Path) -> None:
    """A topic given as columns (a value for all samples, a field left out is 0) is the same
    bytes as the records of its dtype, over more samples than one block of the fill."""
    n = 10_003
    t = np.random.default_rng(1).permutation(n).astype(np.uint64) * 1000
    xy = np.column_stack([np.arange(n) * 0.5, np.arange(n) * -0.25])
    records = np.zeros(n, POINT.dtype)
    records["timestamp"], records["xy"], records["n"] = t, xy, 7
    columns = TopicSamples(POINT, t, {"xy": xy, "n": 7})
    a = write_ulog(tmp_path / "a.ulg", [(POINT, records)], logs=[LogMessage(2000, 6, "hi")])
    b = write_ulog(tmp_path / "b.ulg", [columns], logs=[LogMessage(2000, 6, "hi")])
    assert a.read_bytes() == b.read_bytes()
    data = ULog(str(b)).get_dataset("point").data
    assert set(data["n"].tolist()) == {7} and data["xy[0]"][-1] == xy[np.argmax(t), 0]


def _data_section(topics: list[TopicSamples], logs: list[LogMessage]) -> bytes:
    """The data and logged messages as the format describes them, one message at a time:
    each sample a packed record of its topic's dtype behind its header (size, 'D', msg id),
    all in time order, equal times in the order of the topics, then of the logs."""
    messages = []
    for msg_id, s in enumerate(topics):
        records = np.zeros(len(s.t_us), s.topic.dtype)
        records["timestamp"] = s.t_us
        for name, value in s.columns.items():
            records[name] = value
        head = struct.pack("<HBH", 2 + records.dtype.itemsize, ord("D"), msg_id)
        messages += [(int(r["timestamp"]), head + r.tobytes()) for r in records]
    for m in logs:
        body = struct.pack("<BQ", ord("0") + m.level, m.t_us) + m.text.encode()
        messages.append((m.t_us, struct.pack("<HB", len(body), ord("L")) + body))
    return b"".join(raw for _, raw in sorted(messages, key=lambda m: m[0]))  # stable


def test_every_message_is_the_formats_bytes_in_time_order(tmp_path: Path) -> None:
    """The writer's bytes against the format's, message by message, over more than one chunk
    of its fill: topics given as record arrays (their fields read in place) and as columns
    (cast, strided, out of order, one value for all, left out), equal times across topics
    and logs, logs out of order, a topic without samples."""
    rng = np.random.default_rng(3)
    n = 7_001
    t = (np.arange(n, dtype=np.uint64) // 2) * 1000  # a repeated time every other sample
    records = np.zeros(n, POINT.dtype)
    records["timestamp"], records["xy"] = t, rng.normal(size=(n, 2))
    records["tag"], records["n"] = b"rec", rng.integers(-99, 99, n)
    wide = rng.normal(size=(n, 5))  # float64, strided columns, cast to float32
    shuffled = rng.permutation(n)
    columns = TopicSamples(POINT, t[shuffled] + 500, {"xy": wide[shuffled, 1:3], "n": 3})
    vector = Topic("vector", (("uint64_t", "timestamp", 0), ("double", "v", 3),
                              ("bool", "ok", 0), ("uint8_t", "k", 0)))
    m = len(t[::10])
    vectors = TopicSamples(vector, t[::10], {"v": wide[::10, :3], "ok": wide[::10, 4] > 0,
                                             "k": np.arange(m) % 256})
    empty = TopicSamples(vector, np.zeros(0, np.uint64), {})
    as_columns = TopicSamples(POINT, t, {k: records[k] for k in ("xy", "tag", "n")})
    topics = [as_columns, columns, vectors, empty]
    logs = [LogMessage(3000, 4, "later"), LogMessage(1000, 6, "equal time"),
            LogMessage(1000, 3, "equal time, second")]
    path = write_ulog(tmp_path / "x.ulg", [(POINT, records), columns, vectors, empty], logs=logs)
    expected = _data_section(topics, logs)
    raw = path.read_bytes()
    assert len(expected) > _CHUNK_BYTES  # more than one chunk of the fill
    assert raw.endswith(expected)
    log = ULog(str(path))
    assert not log.file_corruption and log.get_dataset("vector").data["k"].size == m


@pytest.mark.parametrize("bad, words", [
    (lambda: Topic("t", (("float", "x", 0),)), "first field must be uint64_t timestamp"),
    (lambda: Topic("t", (("uint64_t", "timestamp", 0), ("float128", "x", 0))), "unknown type"),
    (lambda: write_ulog("/nonexistent-dir/x.ulg", [(POINT, np.zeros(1, "<u8"))]), "dtype"),
    (lambda: write_ulog("/nonexistent-dir/x.ulg", [], logs=[LogMessage(0, 9, "x")]), "0..7"),
    (lambda: write_ulog("/nonexistent-dir/x.ulg",
                        [TopicSamples(POINT, np.zeros(1, "<u8"), {"nope": 1})]), "no field 'nope'"),
    (lambda: write_ulog("/nonexistent-dir/x.ulg", [], info={"two words": 1}), "word"),
])
def test_the_writer_refuses_what_the_format_cannot_hold(bad, words) -> None:
    with pytest.raises(ValueError, match=words):
        bad()


def test_events_are_graded_as_the_operator_sees_them() -> None:
    events = np.zeros(3, wire.RECORDS["event"])
    events["kind"] = [wire.EVENT_TEXT, wire.EVENT_CRASH, wire.EVENT_MODE]
    events["value"] = [4, 0, 3]
    events["text"] = [b"low battery", b"crashed", b"mode"]
    assert [(m.level, m.text) for m in log_messages(events)] == [
        (4, "low battery"), (2, "crashed"), (6, "mode")]


def test_sim_no_ulog_writes_none(tmp_path: Path) -> None:
    out = tmp_path / "circle"
    assert main(["sim", "circle", "--out", str(out), "--no-figures", "--no-ulog"]) == 0
    assert (out / "metrics.json").is_file() and not (out / ULOG_NAME).exists()
