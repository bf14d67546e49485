"""``morphquad sim`` through the command's own entry point (gcs_scripts.cli.main, and once as a
subprocess): what a run directory holds, and how bad input is refused (status 2, a message
listing the valid choices or naming the field)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot import wire
from gcs_scripts.cli import main
from gcs_scripts.runs.rundir import stream_path


def sim(*args: str) -> int:
    """``morphquad sim ARGS``; argparse's exit (status 2 for bad usage) becomes the status."""
    try:
        return main(["sim", *args])
    except SystemExit as exc:
        return int(exc.code)


@pytest.fixture(scope="module")
def circle_st(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path]:
    out = tmp_path_factory.mktemp("cli") / "circle-st"
    return sim("circle", "--controller", "st", "--out", str(out), "--no-figures"), out


def test_sim_writes_a_complete_run_directory(circle_st) -> None:
    status, out = circle_st
    assert status == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kind"] == "sim" and manifest["complete"] is True
    assert manifest["scenario"] == "circle" and manifest["controller"] == "st"
    assert manifest["result"]["crashed"] is False
    assert manifest["result"]["ticks"] == 40_000
    assert manifest["result"]["path"] == "compiled"
    assert manifest["samples"]["state"] == 40_001
    assert json.loads((out / "schema.json").read_text()) == wire.schema()
    for topic in wire.TOPICS:
        assert stream_path(out, topic).is_file()
    for topic in ("state", "reference", "control", "estimate"):
        size = stream_path(out, topic).stat().st_size
        assert size == manifest["samples"][topic] * wire.RECORDS[topic].itemsize
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("mse_position", "mse_attitude", "msi", "mse_x", "mse_y", "mse_z",
                "mse_roll", "mse_pitch", "mse_yaw", "msi_u1", "msi_u4"):
        assert isinstance(metrics[key], float), key
    assert metrics["n_samples"] == 40_000
    assert not (out / "figures").exists()  # --no-figures


@pytest.mark.slow
def test_sim_streams_are_the_offline_runs_bytes(circle_st, offline_flights) -> None:
    """The command and run_offline fly the same loop: the same bytes, the same metrics."""
    _, out = circle_st
    flight = offline_flights["circle", "st"]
    for topic in wire.TOPICS:
        assert stream_path(out, topic).read_bytes() == \
            stream_path(flight.path, topic).read_bytes(), topic
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mse_position"] == flight.metrics["mse_position"]


def test_sim_refuses_to_overwrite_a_run(circle_st, capsys) -> None:
    _, out = circle_st
    capsys.readouterr()
    assert sim("circle", "--out", str(out), "--no-figures") == 1
    assert "already holds a run" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["triangle"], ["triangle", "square", "circle", "compare"]),
        (["square", "--controller", "lqr"], ["lqr", "st", "backstepping", "pid"]),
        (["square", "--bogus"], ["--bogus"]),
        ([], ["scenario"]),
        (["square", "--seed", "one"], ["--seed", "one"]),
        (["square", "--set", "CTL_KAP_YAW=1e9"], ["CTL_KAP_YAW", "outside"]),
        (["square", "--set", "CTL_KAP_YAW=nan"], ["CTL_KAP_YAW", "finite"]),
        (["square", "--set", "NO_SUCH=1"], ["NO_SUCH"]),
        (["square", "--set", "CTL_KAP_X"], ["NAME=VALUE"]),
        (["square", "--set", "CTL_KAP_X=fast"], ["CTL_KAP_X", "not a number"]),
    ],
)
def test_bad_usage_exits_2_listing_the_valid_choices(args, words, capsys, tmp_path) -> None:
    out = tmp_path / "never"
    assert sim(*args, "--out", str(out)) == 2
    err = capsys.readouterr().err
    for word in words:
        assert word in err, (word, err)
    assert not (out / "manifest.json").exists()


def test_a_negative_seed_exits_2(capsys, tmp_path) -> None:
    assert sim("square", "--seed", "-1", "--out", str(tmp_path / "r")) == 2
    assert "--seed" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("toml", "field"),
    [
        ("[airframe]\nm_body = -1.0\n", "airframe.m_body"),
        ("[airframe]\nb = nan\n", "airframe.b"),
        ("[d1]\nkind = \"gusty\"\n", "gusty"),
        ("[airframe]\nheft = 2\n", "heft"),
        ("[airframe]\nk_df_x = 1e4\n",
         "airframe.k_df_x = 10000 is outside its physical range [0, 1] N s/m"),
    ],
)
def test_a_bad_params_file_exits_2_naming_the_field(toml, field, capsys, tmp_path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    out = tmp_path / "r"
    assert sim("square", "--params", str(path), "--out", str(out)) == 2
    err = capsys.readouterr().err
    assert field in err and str(path) in err
    assert not out.exists()


def test_a_missing_params_file_exits_2(capsys, tmp_path) -> None:
    assert sim("square", "--params", str(tmp_path / "nope.toml")) == 2
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.slow
def test_the_console_command_refuses_a_bad_controller_as_a_process(tmp_path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "sim", "circle", "--controller", "lqr",
         "--out", str(tmp_path / "r")],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "lqr" in proc.stderr and "st" in proc.stderr and "backstepping" in proc.stderr
    assert not (tmp_path / "r").exists()
