"""The DataFrame API (``gcs_scripts.analysis.open_run``) and ``morphquad export``: every field of
every topic of a real ``morphquad sim`` run directory comes out as named SI columns, and goes
through Parquet and CSV files and back unchanged; a bad directory is one clear line, exit 1,
and nothing written. docs/analysis.md's code runs here, so it cannot rot."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gcs_scripts.analysis import RunFrames, open_run, open_runs
from gcs_scripts.analysis.dataframes import INDEX, KEYS, columns_of
from gcs_scripts.analysis.export import write_tables
from gcs_scripts.cli import main
from gcs_scripts.runs import rundir

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def frames(sim_square_run: Path) -> RunFrames:
    return open_run(sim_square_run)


def _expected_columns(frames: RunFrames, topic: str) -> dict[str, np.ndarray]:
    """Every column a topic's frame must have, computed from the raw records."""
    records = frames.run.stream(topic)
    out: dict[str, np.ndarray] = {}
    for field in records.dtype.names:
        values = records[field]
        if field in KEYS:
            out[field] = values
        elif values.dtype.kind == "S":
            out[field] = np.array([v.rstrip(b"\0").decode() for v in values], dtype=object)
        else:
            count = int(np.prod(values.shape[1:], dtype=int))
            names, scale = columns_of(topic, field, count)
            flat = values.reshape(len(records), count)
            for i, name in enumerate(names):
                out[name] = flat[:, i] * scale
    return out


@pytest.mark.slow
def test_every_field_of_every_topic_is_a_named_si_column(frames: RunFrames) -> None:
    assert set(frames.topics) == {"state", "reference", "control", "estimate", "ekf", "timing",
                                  "event"}
    for topic in frames.topics:
        frame = frames[topic]
        expected = _expected_columns(frames, topic)
        assert list(frame.columns) == list(expected), topic
        for name, values in expected.items():
            np.testing.assert_array_equal(frame[name].to_numpy(), values, err_msg=name)
        np.testing.assert_array_equal(frame.index.to_numpy(), frame["t_us"].to_numpy() * 1e-6)
        assert frame.index.name == INDEX
    state = frames.state
    assert {"x_m", "vz_m_s", "yaw_rad", "p_rad_s", "sigma4_rad", "omega1_rad_s"} <= set(state)
    np.testing.assert_array_equal(state.y_m.to_numpy(), frames.run.stream("state")["pos"][:, 1])
    assert {"u1_N", "u4_Nm", "servo2_V", "roll_d_rad"} <= set(frames.control)
    assert {"v2_z_m_s2", "v2_yaw_rad_s2", "integral_x_s"} <= set(frames.estimate)
    # a paper-world run flies on the exact state: its EKF topic is there, named, and empty
    assert {"x_m", "var_vz_m2_s2", "var_accel_bias_z_m2_s4"} <= set(frames.ekf)
    assert len(frames.ekf) == 0
    assert list(frames.event.text[:2]) == ["armed", "fold to Y started"]
    assert frames.manifest["scenario"] == "square"


def test_an_unnamed_field_of_a_newer_schema_still_becomes_columns() -> None:
    assert columns_of("state", "pos", 3) == (("x_m", "y_m", "z_m"), 1.0)
    assert columns_of("state", "wind", 3) == (("wind_0", "wind_1", "wind_2"), 1.0)
    assert columns_of("new_topic", "gain", 1) == (("gain",), 1.0)
    assert columns_of("timing", "lag_us", 1) == (("lag_s",), 1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export_round_trips_every_topic(frames: RunFrames, fmt: str, tmp_path: Path,
                                        capsys) -> None:
    out = tmp_path / "tables"
    assert main(["export", str(frames.path), "--format", fmt, "--out", str(out)]) == 0
    assert "wrote 7 tables" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{t}.{fmt}" for t in frames.topics)
    for topic in frames.topics:
        frame = frames[topic]
        if fmt == "parquet":
            back = pd.read_parquet(out / f"{topic}.parquet")
            pd.testing.assert_frame_equal(back, frame, check_exact=True)
        else:
            back = pd.read_csv(out / f"{topic}.csv", index_col=INDEX, keep_default_na=False)
            assert list(back.columns) == list(frame.columns)
            assert len(back) == len(frame)
            np.testing.assert_array_equal(back.index.to_numpy(), frame.index.to_numpy())
            for name in frame.columns:
                want = frame[name].to_numpy()
                got = back[name].to_numpy(dtype=object if want.dtype.kind == "O" else want.dtype)
                np.testing.assert_array_equal(got, want, err_msg=f"{topic}.{name}")


@pytest.mark.slow
def test_export_defaults_into_the_run_directory(sim_square_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(sim_square_run, run)
    assert main(["export", str(run)]) == 0
    assert (run / "tables" / "state.parquet").is_file()


def _broken_runs(good: Path, root: Path) -> dict[str, Path]:
    missing_stream = root / "missing-stream"
    shutil.copytree(good, missing_stream)
    (missing_stream / "streams" / "control.bin").unlink()
    bad_schema = root / "bad-schema"
    shutil.copytree(good, bad_schema)
    schema = json.loads((bad_schema / "schema.json").read_text())
    schema["version"] = 99
    (bad_schema / "schema.json").write_text(json.dumps(schema))
    not_a_run = root / "not-a-run"
    not_a_run.mkdir()
    return {"no such directory": root / "nothing-here", "not a run directory": not_a_run,
            "control.bin": missing_stream, "record version 99": bad_schema}


def test_a_bad_directory_is_one_clear_line_and_nothing_written(sim_square_run: Path,
                                                               tmp_path: Path, capsys) -> None:
    for words, bad in _broken_runs(sim_square_run, tmp_path).items():
        out = tmp_path / f"out-{bad.name}"
        assert main(["export", str(bad), "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("morphquad export: ") and words in err
        assert not out.exists(), bad
        assert not (bad / "tables").exists()


@pytest.mark.slow
def test_a_failed_write_leaves_no_partial_file(frames: RunFrames, tmp_path: Path,
                                               monkeypatch) -> None:
    """Disk full on the fourth table: no table at all lands in OUTDIR."""
    out = tmp_path / "tables"
    out.mkdir()
    calls = []
    real = pd.DataFrame.to_parquet

    def failing(self, path, *args, **kwargs):
        calls.append(path)
        if len(calls) == 4:
            raise OSError(28, "No space left on device", str(path))
        return real(self, path, *args, **kwargs)

    monkeypatch.setattr(pd.DataFrame, "to_parquet", failing)
    with pytest.raises(OSError):
        write_tables(frames, out, "parquet")
    assert list(out.iterdir()) == []


def test_open_runs_finds_every_run_of_a_compare_directory(sim_square_run: Path,
                                                          tmp_path: Path) -> None:
    for name in ("square-st", "square-copy"):
        shutil.copytree(sim_square_run, tmp_path / name, ignore=shutil.ignore_patterns("*.ulg"))
    runs = open_runs(tmp_path)
    assert sorted(runs) == ["square-copy", "square-st"]
    assert all(len(r.state) == 60_001 for r in runs.values())
    with pytest.raises(rundir.RunDirError, match="no run directory"):
        open_runs(tmp_path / "square-st" / "streams")


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def test_the_worked_analysis_in_docs_analysis_md_runs(sim_square_run: Path, tmp_path: Path,
                                                      capsys) -> None:
    """Its code blocks, in order, in one namespace, next to ``runs/square`` (the sim run)."""
    blocks = _python_blocks(ROOT / "docs" / "analysis.md")
    assert len(blocks) >= 2
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "square").symlink_to(sim_square_run)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        namespace: dict = {}
        for block in blocks:
            exec(compile(block, "docs/analysis.md", "exec"), namespace)  # noqa: S102
    finally:
        os.chdir(cwd)
    printed = capsys.readouterr().out
    assert "X" in printed and "O" in printed
    metrics = json.loads((sim_square_run / "metrics.json").read_text())
    # the doc's RMS of the whole flight is the report's
    assert namespace["rms"] == pytest.approx(metrics["rms_position_error"], rel=1e-9)
