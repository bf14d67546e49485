"""Run directories: the writer's layout, the reader's validation and errors, the join on t_us."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from _report_synth import make_run, records

from autopilot import wire
from gcs_scripts.runs.rundir import (
    RunDirError,
    RunWriter,
    TruncatedStreamWarning,
    open_run,
    stream_path,
)

# --- writer ------------------------------------------------------------------------------------


def test_writer_layout_and_round_trip(tmp_path: Path) -> None:
    recs = records(500)
    w = RunWriter(tmp_path / "run")
    w.write("state", recs["state"][:200])  # numpy, many records
    w.write("state", recs["state"][200:].tobytes())  # raw bytes of whole records (Zenoh payload)
    for i in range(500):  # one record per call, as the loop does
        w.write("reference", recs["reference"][i : i + 1])
    w.write("control", recs["control"][0])  # a single np.void record
    w.write("control", recs["control"][1:])
    assert w.close({"kind": "sim", "scenario": "square"}) == tmp_path / "run"

    root = tmp_path / "run"
    assert json.loads((root / "schema.json").read_text()) == wire.schema()
    for topic in wire.TOPICS:
        assert stream_path(root, topic).is_file()
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["kind"] == "sim" and manifest["complete"] is True
    assert manifest["record_version"] == wire.RECORD_VERSION
    assert manifest["samples"] == {"state": 500, "reference": 500, "control": 500,
                                   "estimate": 0, "ekf": 0, "timing": 0, "event": 0}
    assert manifest["created"].endswith("Z")
    assert not [p for p in root.iterdir() if p.name.endswith(".tmp")]

    run = open_run(root)
    for topic in ("state", "reference", "control"):
        assert run.stream(topic).tobytes() == recs[topic].tobytes()
    assert run.stream("event").size == 0


def test_writer_run_is_the_directory_it_wrote(tmp_path: Path) -> None:
    """``run()`` is the closed directory as ``open_run`` reads it, its streams the bytes
    written (a read-only memoryview kept until it is written, a writable buffer copied at
    once: the caller may reuse it), mapped read-only from the files."""
    recs = records(300)
    w = RunWriter(tmp_path / "run", {"kind": "sim"})
    state = recs["state"].copy()
    w.write("state", memoryview(state).toreadonly().cast("B"))  # the compiled path's rows
    reference = bytearray(recs["reference"].tobytes())
    w.write("reference", reference)
    reference[:] = bytes(len(reference))  # reused by the caller after write(): already copied
    w.write("control", recs["control"][:100])
    w.write("control", recs["control"][100:].tobytes())
    with pytest.raises(ValueError, match="closed writer"):
        w.run()
    w.close({"kind": "sim"})
    run, read = w.run(), open_run(tmp_path / "run", require=())
    assert run.manifest == read.manifest and run.schema == read.schema
    for topic in wire.TOPICS:
        assert run.stream(topic).tobytes() == read.stream(topic).tobytes()
    for topic in ("state", "reference", "control"):
        assert run.stream(topic).tobytes() == recs[topic].tobytes()
    assert not run.stream("state").flags.writeable


def test_writer_refuses_bad_input(tmp_path: Path) -> None:
    w = RunWriter(tmp_path / "run")
    size = wire.RECORDS["state"].itemsize
    with pytest.raises(ValueError, match=f"not a whole number of {size}-byte records"):
        w.write("state", b"\0" * (size + 3))
    with pytest.raises(ValueError, match="dtype"):
        w.write("state", np.zeros(2, wire.RECORDS["control"]))
    with pytest.raises(ValueError, match="unknown topic 'nope'"):
        w.write("nope", b"")
    w.close({})
    with pytest.raises(ValueError, match="closed"):
        w.write("state", np.zeros(1, wire.RECORDS["state"]))
    with pytest.raises(RunDirError, match="already holds a run"):
        RunWriter(tmp_path / "run")


def test_manifest_is_strict_json_with_numpy_values(tmp_path: Path) -> None:
    w = RunWriter(tmp_path / "run")
    w.close({"seed": np.int64(7), "parameters": {"KAPPA_Z": np.float32(1.0), "bad": float("nan")},
             "gains": np.array([1.0, 2.0])})

    def refuse(name: str) -> None:
        raise AssertionError(f"non-standard JSON constant {name}")

    m = json.loads((tmp_path / "run" / "manifest.json").read_text(), parse_constant=refuse)
    assert m["seed"] == 7 and m["parameters"] == {"KAPPA_Z": 1.0, "bad": None}
    assert m["gains"] == [1.0, 2.0]


KILLED_WRITER = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    from autopilot import wire
    from gcs_scripts.runs.rundir import RunWriter
    w = RunWriter(sys.argv[1], {"kind": "capture"}, flush_interval_s=0.0)
    rec = np.zeros(1, wire.RECORDS["state"])
    for k in range(int(sys.argv[2])):
        rec["t_us"] = k * 1000
        rec["seq"] = k
        w.write("state", rec)
    os.kill(os.getpid(), signal.SIGKILL)  # no close(), no atexit, no buffers flushed
    """
)


def test_records_survive_sigkill(tmp_path: Path) -> None:
    """A writer killed by a signal keeps what it had flushed, and the early manifest makes the
    directory readable."""
    root = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(root), "300"],
                          timeout=60, capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    run = open_run(root, require=("state",))
    assert run.manifest["complete"] is False
    assert np.array_equal(run.stream("state")["seq"], np.arange(300))


# --- reader errors -----------------------------------------------------------------------------


def test_error_not_found_and_not_directory(tmp_path: Path) -> None:
    with pytest.raises(RunDirError, match="no such directory"):
        open_run(tmp_path / "missing")
    (tmp_path / "file").write_text("x")
    with pytest.raises(RunDirError, match=r"file: not a directory"):
        open_run(tmp_path / "file")


def test_error_no_manifest(tmp_path: Path) -> None:
    with pytest.raises(RunDirError, match=r"not a run directory \(no manifest.json\)"):
        open_run(tmp_path)


def test_error_bad_manifest(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", 10)
    (root / "manifest.json").write_text("{not json")
    with pytest.raises(RunDirError, match="manifest.json: manifest is not valid JSON"):
        open_run(root)


def test_error_missing_schema(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", 10)
    (root / "schema.json").unlink()
    with pytest.raises(RunDirError, match=r"no schema.json \(record schema missing\)"):
        open_run(root)


def test_error_unknown_record_version(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", 10)
    schema = json.loads((root / "schema.json").read_text())
    schema["version"] = wire.RECORD_VERSION + 1
    (root / "schema.json").write_text(json.dumps(schema))
    with pytest.raises(RunDirError, match=f"record version {wire.RECORD_VERSION + 1} is not known"):
        open_run(root)


def test_error_missing_stream(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", 10)
    stream_path(root, "control").unlink()
    missing = r"control\.bin: stream file of topic 'control' is missing"
    with pytest.raises(RunDirError, match=missing):
        open_run(root)
    run = open_run(root, require=())  # the others are still readable
    assert run.stream("state").size == 10
    with pytest.raises(RunDirError, match="topic 'nope' is not in schema.json"):
        run.stream("nope")


def test_truncated_stream_loads_whole_records_and_warns(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", 50)
    with open(stream_path(root, "state"), "ab") as f:
        f.write(b"\x01" * 10)  # a capture cut mid-record
    with pytest.warns(TruncatedStreamWarning, match="'state' ends with 10 trailing bytes"):
        run = open_run(root)
    assert run.stream("state").size == 50
    assert np.array_equal(run.stream("state")["seq"], np.arange(50))


def test_decodes_with_the_directory_schema_not_the_in_process_one(tmp_path: Path) -> None:
    """A writer with another layout (an extra field, other offsets) is read by its own schema."""
    root = make_run(tmp_path / "run", 20)
    old = wire.RECORDS["state"]
    newer = np.dtype([("t_us", "<u8"), ("seq", "<u4"), ("battery", "<f4"),
                      *[(n, old.fields[n][0]) for n in old.names[2:]]])
    recs = np.zeros(20, newer)
    recs["t_us"] = np.arange(20) * 1000 + 1000
    recs["seq"] = np.arange(20)
    recs["battery"] = 12.5
    recs["pos"] = [1.0, 2.0, 3.0]
    schema = json.loads((root / "schema.json").read_text())
    schema["topics"]["state"] = {
        "size": newer.itemsize,
        "fields": [{"name": n, "offset": newer.fields[n][1],
                    "type": (newer.fields[n][0].base).str,
                    "count": int(np.prod(newer.fields[n][0].shape))} for n in newer.names],
    }
    (root / "schema.json").write_text(json.dumps(schema))
    recs.tofile(stream_path(root, "state"))
    run = open_run(root)
    assert run.stream("state").dtype.itemsize == newer.itemsize != old.itemsize
    assert np.all(run.stream("state")["battery"] == 12.5)
    assert np.all(run.stream("state")["pos"] == [1.0, 2.0, 3.0])
    with pytest.raises(RunDirError, match="topic 'state' has no field 'nope'"):
        run.field("state", "nope")


# --- join --------------------------------------------------------------------------------------


def test_join_pairs_state_k_plus_1_with_reference_k(tmp_path: Path) -> None:
    n = 100
    run = open_run(make_run(tmp_path / "run", n, pos_err=(0.0, 0.0, 0.0)))
    assert run.stream("state")["t_us"][0] == 1000 and run.stream("reference")["t_us"][0] == 0
    j = run.join()
    # reference/control of ticks 1..n-1 beside the state after ticks 0..n-2
    assert np.array_equal(j["t_us"], np.arange(1, n) * 1000)
    for topic in ("state", "reference", "control"):
        assert np.array_equal(j[topic]["t_us"], j["t_us"])
    assert np.array_equal(j["state"]["seq"], np.arange(0, n - 1))
    assert np.array_equal(j["reference"]["seq"], np.arange(1, n))
    assert np.allclose(j["state"]["pos"], j["reference"]["pos"], atol=1e-12)


def test_join_skips_lost_samples_and_counts_them(tmp_path: Path) -> None:
    recs = records(100)
    keep = np.ones(100, bool)
    keep[[10, 11, 50]] = False  # three state samples lost on the bus
    w = RunWriter(tmp_path / "run")
    w.write("state", recs["state"][keep])
    w.write("state", recs["state"][20:21])  # and one delivered twice, late
    w.write("reference", recs["reference"])
    w.write("control", recs["control"])
    run = open_run(w.close({}))
    assert run.lost_samples("state") == 3
    j = run.join()
    assert j["t_us"].size == 99 - 3
    assert not np.isin(recs["state"]["t_us"][[10, 11, 50]], j["t_us"]).any()
    assert np.all(np.diff(j["t_us"]) > 0)


def test_join_of_runs_in_order_is_the_sorting_join(tmp_path: Path) -> None:
    """Streams in order with no repeats (every offline run) are joined without a sort and,
    where the rows are consecutive, as views: the same records as the join through
    np.unique, whole or with lost samples."""
    recs = records(60)
    for name, keep in (("whole", slice(None)), ("lost", np.r_[0:10, 13:60])):
        w = RunWriter(tmp_path / name)
        w.write("state", recs["state"][keep])
        w.write("reference", recs["reference"])
        w.write("control", recs["control"])
        run = open_run(w.close({}))
        j = run.join()
        t = np.unique(run.stream("state")["t_us"])
        for topic in ("reference", "control"):
            t = np.intersect1d(t, np.unique(run.stream(topic)["t_us"]))
        assert np.array_equal(j["t_us"], t)
        for topic in ("state", "reference", "control"):
            stream = run.stream(topic)
            expected = stream[np.searchsorted(stream["t_us"], t)]
            assert j[topic].tobytes() == expected.tobytes(), (name, topic)


def test_open_run_accepts_pathlike_strings(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", 5)
    assert open_run(os.fspath(root)).path == root
