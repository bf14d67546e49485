"""A manifest's window_us restricts the metrics to the scenario's part of a longer capture."""

from pathlib import Path

import pytest
from _report_synth import make_run

from gcs_scripts.report.metrics import compute_metrics
from gcs_scripts.runs.rundir import RunDirError, open_run


def test_window_keeps_only_the_samples_inside_it(tmp_path: Path) -> None:
    whole = compute_metrics(open_run(make_run(tmp_path / "a", 2000)))
    part = compute_metrics(open_run(make_run(tmp_path / "b", 2000,
                                             manifest={"window_us": [500_000, 1_499_000]})))
    assert whole["n_samples"] == 1999 and part["n_samples"] == 1000
    assert part["t_start_s"] == 0.5 and part["t_end_s"] == pytest.approx(1.499)
    assert part["mse_x"] == pytest.approx(0.01)  # the constant 0.1 m error, in or out


def test_empty_window_is_a_clear_error(tmp_path: Path) -> None:
    run = open_run(make_run(tmp_path / "c", 100, manifest={"window_us": [10_000_000, 11e6]}))
    with pytest.raises(RunDirError, match="window_us"):
        compute_metrics(run)
