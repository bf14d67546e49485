"""``morphquad fly`` in both worlds: compare's choice of worlds and gains, the tables of each
world one after the other (the code ``sim compare`` writes them with), a SITL flight that
crashes as a row saying when after arming and why, and the square's mission with every fold
in the realistic world."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from autopilot.wire import CONFIG_BY_NAME, EVENT_FOLD_DONE
from gcs_scripts.flights import fly
from gcs_scripts.report import tables
from gcs_scripts.runs.rundir import open_run

FLOWN = {"mse_position": 0.002, "mse_attitude": 0.004, "msi": 116.0}


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    fly.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("argv, reason", [
    (["square", "--world", "both", "--spawn"], "--world both flies compare only"),
    (["compare"], "compare: needs --spawn"),
    (["circle", "--world", "realistic"], "--world needs --spawn"),
])
def test_refusals_are_one_line_and_fly_nothing(tmp_path: Path, capsys, argv: list[str],
                                               reason: str) -> None:  # noqa: ANN001
    out = tmp_path / "r"
    assert fly.run(_args(*argv, "--out", str(out))) == 2
    err = capsys.readouterr().err
    assert reason in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_the_worlds_tables_follow_each_other_and_each_world_has_its_data(tmp_path: Path) -> None:
    crashed = {**FLOWN, tables.CRASH_KEY: "at 12.5 s: hit the ground at 7.1 m/s"}
    worlds = [("paper", "paper", {"SITL flight": {"square": {"st": FLOWN}}}),
              ("realistic", "robust", {"SITL flight": {"square": {"st": crashed}}})]
    text = tables.write_comparisons(tmp_path, worlds)
    paper_at = text.index("square (paper Table 5)")
    assert paper_at < text.index("square, realistic world, robust gains")
    st_real = [line for line in text.splitlines() if line.startswith("SITL flight  st")][-1]
    assert "CRASHED at 12.5 s: hit the ground at 7.1 m/s" in st_real
    assert (tmp_path / "comparison.txt").read_text().strip() == text.strip()
    assert "CRASHED at 12.5 s" in (tmp_path / "comparison.md").read_text()
    assert json.loads((tmp_path / "comparison.json").read_text())["world"] is None
    realistic = json.loads((tmp_path / "comparison-realistic.json").read_text())
    assert (realistic["world"], realistic["gains"]) == ("realistic", "robust")
    assert realistic["scenarios"][0]["rows"][0]["mse_position"] is None  # no partial numbers


@pytest.mark.slow
def test_a_sitl_flight_that_crashes_is_a_row_with_the_time_after_arming_and_the_cause(
        tmp_path: Path, capsys) -> None:  # noqa: ANN001
    """st with the paper's gains on the square in the realistic world crashes (the rotors' lag,
    docs/gains.md: offline at 18.9 s): the flight ends there, its report says so, the command
    says when after the arming and why and exits 1, and so does its row of the realistic
    world's table, with no numbers of the partial flight."""
    out = tmp_path / "square-st"
    status = fly.run(_args("square", "--spawn", "--speed", "max", "--world", "realistic",
                           "--gains", "paper", "--no-figures", "--timeout", "120",
                           "--out", str(out)))
    printed = capsys.readouterr().out
    assert status == 1
    written = json.loads((out / "metrics.json").read_text())
    assert written["crashed"] is True and written["crash_reason"]
    window = json.loads((out / "manifest.json").read_text())["window_us"]
    assert window[1] / 1e6 == pytest.approx(written["crash_time_s"], abs=1e-6)  # ends there
    after_s = written["crash_time_s"] - window[0] / 1e6
    assert 0.0 < after_s < 60.0  # within the square, not the whole flight
    crash = f"at {after_s:.1f} s: {written['crash_reason']}"
    assert fly.crash_after_arming(written, window) == crash
    assert f"[CRASHED {crash}]" in printed
    text = tables.write_comparisons(tmp_path, [
        ("realistic", "paper", {"SITL flight": {"square": {
            "st": {**written, tables.CRASH_KEY: crash}, "backstepping": FLOWN}}})])
    st_line = next(line for line in text.splitlines() if line.startswith("SITL flight  st"))
    assert st_line.endswith(f"CRASHED {crash}") and "—" in st_line  # no partial numbers


@pytest.mark.slow
def test_the_square_mission_flies_every_fold_in_the_realistic_world(tmp_path: Path) -> None:
    """``fly square --spawn --world realistic --gains robust``: the mission through X..O on the
    EKF, landed. Its MSE_position is the GNSS error's (1 m per horizontal axis, which the EKF
    cannot remove: the same square on the exact state, offline, 1e-4 m^2); measured 0.99 and
    1.04 m^2, bound 2.0 (a 1.4 m RMS error)."""
    out = tmp_path / "square"
    assert fly.run(_args("square", "--spawn", "--speed", "max", "--world", "realistic",
                         "--gains", "robust", "--no-figures", "--timeout", "120",
                         "--out", str(out))) == 0
    run = open_run(out)
    assert run.manifest["world"] == "realistic" and run.manifest["gains"] == "robust"
    events = run.stream("event")
    done = [int(v) for v in events[events["kind"] == EVENT_FOLD_DONE]["value"]]
    assert done == [CONFIG_BY_NAME[c].id for c in ("Y", "YI", "H", "T", "O")]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["crashed"] is False and metrics["mse_position"] < 2.0, metrics
