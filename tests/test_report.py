"""The report: eq. (84) on synthetic runs with known errors, figures, tables and the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _report_synth import make_run, records

from gcs_scripts.cli import main
from gcs_scripts.report import tables
from gcs_scripts.report.figures import (
    COMPARISON_FIGURES,
    FIGURES,
    configuration_segments,
    envelope_indices,
    write_comparison_figures,
    write_figures,
)
from gcs_scripts.report.metrics import compute_metrics, tracking, wrap_pi, write_metrics
from gcs_scripts.report.report import collect_results, write_report
from gcs_scripts.runs.rundir import RunDirError, RunWriter, open_run, stream_path

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _strict(text: str) -> dict:
    def refuse(name: str) -> None:
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


# --- metrics -----------------------------------------------------------------------------------


def test_constant_errors_give_exact_mse_and_msi(tmp_path: Path) -> None:
    n = 3000
    run = open_run(make_run(tmp_path / "run", n, pos_err=(0.1, 0.0, -0.2),
                            att_err=(0.02, -0.03, 0.0), u=(10.0, 0.1, -0.2, 0.05)))
    m = compute_metrics(run)
    assert m["mse_x"] == pytest.approx(0.01, rel=1e-9)
    assert m["mse_y"] == pytest.approx(0.0, abs=1e-20)
    assert m["mse_z"] == pytest.approx(0.04, rel=1e-9)
    assert m["mse_position"] == pytest.approx(0.05, rel=1e-9)
    assert m["mse_roll"] == pytest.approx(4e-4, rel=1e-9)
    assert m["mse_pitch"] == pytest.approx(9e-4, rel=1e-9)
    assert m["mse_yaw"] == pytest.approx(0.0, abs=1e-20)
    assert m["mse_attitude"] == pytest.approx(1.3e-3, rel=1e-9)
    assert [m[f"msi_u{i}"] for i in range(1, 5)] == pytest.approx([100.0, 0.01, 0.04, 0.0025])
    assert m["msi"] == pytest.approx(100.0525, rel=1e-12)
    assert m["n_samples"] == n - 1  # the join drops the first reference and the last state
    assert m["t_start_s"] == 0.001 and m["t_end_s"] == pytest.approx((n - 1) / 1000)
    assert m["duration_s"] == pytest.approx((n - 2) / 1000)
    assert m["max_position_error"] == pytest.approx(math.sqrt(0.05), rel=1e-9)
    assert m["rms_position_error"] == pytest.approx(math.sqrt(0.05), rel=1e-9)


def test_yaw_error_is_wrapped(tmp_path: Path) -> None:
    """Desired yaw 3.1 rad, actual 3.2 rad reported as 3.2 - 2π: the error is 0.1, not 6.18."""
    run = open_run(make_run(tmp_path / "run", 500, yaw_d=3.1, att_err=(0.0, 0.0, 0.1)))
    assert run.stream("state")["euler"][:, 2].max() < 0  # the state really crossed ±π
    m = compute_metrics(run)
    assert m["mse_yaw"] == pytest.approx(0.01, rel=1e-9)
    assert np.allclose(wrap_pi(np.array([2 * np.pi - 0.1, -2 * np.pi + 0.1, 0.3])),
                       [-0.1, 0.1, 0.3])


def test_mse_uses_the_state_of_the_same_time_not_the_next(tmp_path: Path) -> None:
    """With zero offsets the errors vanish only if state(t) meets reference(t): pairing the
    state after tick k with the reference of tick k (one tick apart) would not."""
    run = open_run(make_run(tmp_path / "run", 2000, pos_err=(0.0, 0.0, 0.0)))
    assert compute_metrics(run)["mse_position"] < 1e-24
    state, ref = run.stream("state"), run.stream("reference")
    wrong = np.mean(np.sum((state["pos"] - ref["pos"]) ** 2, axis=1))  # row k with row k
    assert wrong > 1e-8


def test_write_metrics_writes_strict_json_with_null_for_a_crash(tmp_path: Path) -> None:
    recs = records(100)
    recs["state"]["pos"][60:] = np.nan  # the plant blew up
    w = RunWriter(tmp_path / "run")
    for topic, r in recs.items():
        w.write(topic, r)
    run = open_run(w.close({}))
    metrics = write_metrics(run)
    assert math.isnan(metrics["mse_position"])
    on_disk = _strict((run.path / "metrics.json").read_text())
    assert on_disk["mse_position"] is None and on_disk["msi"] == pytest.approx(metrics["msi"])


def test_metrics_refuse_runs_without_common_samples(tmp_path: Path) -> None:
    recs = records(100)
    recs["state"]["t_us"] += 500  # a writer that stamped at half ticks
    w = RunWriter(tmp_path / "run")
    for topic, r in recs.items():
        w.write(topic, r)
    run = open_run(w.close({}))
    with pytest.raises(RunDirError, match="share no t_us"):
        compute_metrics(run)


# --- figures -----------------------------------------------------------------------------------


def _assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert len(data) > 10_000, (path, len(data))


@pytest.mark.slow
def test_write_figures_produces_pngs(tmp_path: Path) -> None:
    run = open_run(make_run(tmp_path / "run", 3000, configs=(1, 2, 3, 4, 5, 6)))
    paths = write_figures(run, tmp_path / "figs", max_points=500)
    assert [p.stem for p in paths] == list(FIGURES)
    for p in paths:
        _assert_png(p)
    again = write_figures(run, tmp_path / "again", max_points=500)
    assert again[6].read_bytes() == paths[6].read_bytes()  # deterministic


def test_configuration_segments_letter_the_schedule(tmp_path: Path) -> None:
    run = open_run(make_run(tmp_path / "run", 600, configs=(1, 2, 3, 4, 5, 6)))
    tr = tracking(run)
    segs = configuration_segments(tr.t_s, tr.reference["config"])
    assert [s[2] for s in segs] == ["X", "Y", "YI", "H", "T", "O"]
    assert segs[1][0] == pytest.approx(0.1)  # Y from tick 100
    assert configuration_segments(tr.t_s[:5], np.zeros(5, np.uint8))[0][2] == "–"


def test_envelope_keeps_extremes_of_chattering() -> None:
    n = 100_000
    y = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)  # sign chattering at every sample
    y[54_321] = 7.0
    idx = envelope_indices(y, 1000)
    assert idx.size <= 1002
    assert y[idx].max() == 7.0 and y[idx].min() == -1.0
    assert np.sum(y[idx] == 1.0) > 100 and np.sum(y[idx] == -1.0) > 100  # still a band
    assert np.all(np.diff(idx) > 0) and idx[0] == 0 and idx[-1] == n - 1
    assert np.array_equal(envelope_indices(y[:10], 1000), np.arange(10))


def test_comparison_figures_overlay_two_runs(tmp_path: Path) -> None:
    st = open_run(make_run(tmp_path / "st", 1500, pos_err=(0.01, 0.0, 0.0)))
    bs = open_run(make_run(tmp_path / "bs", 1500, pos_err=(0.1, 0.05, 0.0),
                           manifest={"controller": "backstepping"}))
    paths = write_comparison_figures({"st": st, "backstepping": bs}, tmp_path / "cmp",
                                     max_points=500)
    assert [p.stem for p in paths] == list(COMPARISON_FIGURES)
    for p in paths:
        _assert_png(p)


# --- tables ------------------------------------------------------------------------------------


MEASURED = {
    "square": {"st": {"mse_position": 4.6e-4, "mse_attitude": 0.002, "msi": 116.61},
               "backstepping": {"mse_position": 0.063, "mse_attitude": 0.004, "msi": 116.66}},
    "circle": {"st": {"mse_position": 4.4e-4, "mse_attitude": 0.001, "msi": 116.6}},
}


def test_text_table_has_paper_numbers_and_ratios() -> None:
    text = tables.format_text({"offline": MEASURED})
    for number in ("0.0014", "0.0409", "0.0048", "0.0210", "115.5037", "115.6780",
                   "0.0210", "0.2109", "0.0051", "0.0101", "130.3683", "143.0445"):
        assert number in text
    assert "29.2x" in text and "10.0x" in text  # the paper's classical/st ratios
    assert f"{0.063 / 4.6e-4:.1f}x" in text  # the measured one
    assert "4.600e-04" in text and "116.6100" in text
    assert "square (paper Table 5)" in text and "circle (paper Table 6)" in text
    header, paper_st, offline_st = (text.splitlines()[i] for i in (1, 3, 5))
    msi_end = header.index("MSI") + len("MSI")  # numbers right-aligned under their heading
    assert paper_st.index("115.5037") + 8 == msi_end == offline_st.index("116.6100") + 8


def test_table_takes_extra_sources_and_markdown() -> None:
    sitl = {"square": {"st": {"mse_position": 5e-4, "mse_attitude": 0.002, "msi": 116.7}}}
    data = tables.comparison_data({"offline": MEASURED, "SITL flight": sitl})
    json.dumps(data, allow_nan=False)
    square = next(b for b in data["scenarios"] if b["scenario"] == "square")
    assert [(r["source"], r["controller"]) for r in square["rows"]] == [
        ("paper", "st"), ("paper", "backstepping"), ("offline", "st"),
        ("offline", "backstepping"), ("SITL flight", "st")]
    assert square["rows"][1]["mse_position_ratio"] == pytest.approx(0.0409 / 0.0014)
    assert square["rows"][4]["mse_position_ratio"] is None  # no classical run to compare
    md = tables.format_markdown({"offline": MEASURED, "SITL flight": sitl})
    assert "| source | controller | MSE_position | MSE_attitude | MSI |" in md
    assert "| SITL flight | st | 5.000e-04 | 0.0020 | 116.7000 |  |" in md
    assert "| paper | backstepping | 0.0409 | 0.0210 | 115.6780 | 29.2x |" in md


def test_table_tolerates_missing_and_nan_values() -> None:
    text = tables.format_text({"offline": {"square": {"st": {"mse_position": float("nan")}}}},
                              paper=False)
    assert not [ln for ln in text.splitlines() if ln.startswith("paper")]
    assert text.count("—") == 3


# --- report and CLI ----------------------------------------------------------------------------


def test_write_report_and_collect_results(tmp_path: Path) -> None:
    root = make_run(tmp_path / "run", 800, pos_err=(0.1, 0.0, 0.0))
    metrics = write_report(root, figures=False)
    assert metrics["mse_x"] == pytest.approx(0.01)
    assert _strict((root / "metrics.json").read_text()) == pytest.approx(metrics)
    assert not (root / "figures").exists()
    bs = make_run(tmp_path / "bs", 800, pos_err=(0.3, 0.0, 0.0),
                  manifest={"controller": "backstepping"})
    results = collect_results([root, bs])
    assert tables.mse_ratio(results["square"], "backstepping") == pytest.approx(9.0)


def test_cli_report_good_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = make_run(tmp_path / "run", 1200, pos_err=(0.1, 0.0, 0.0))
    assert main(["report", str(root)]) == 0
    out = capsys.readouterr().out
    assert "MSE_pos    0.01 m²   (paper 0.0014)" in out and "samples    1199" in out
    assert _strict((root / "metrics.json").read_text())["mse_x"] == pytest.approx(0.01)
    pngs = sorted((root / "figures").glob("*.png"))
    assert len(pngs) == len(FIGURES)
    _assert_png(pngs[0])


def test_cli_report_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = make_run(tmp_path / "run", 300, pos_err=(0.0, 0.2, 0.0))
    assert main(["report", str(root), "--no-figures", "--json"]) == 0
    printed = _strict(capsys.readouterr().out)
    assert printed["mse_y"] == pytest.approx(0.04) and printed["n_samples"] == 299
    assert not (root / "figures").exists()


def test_cli_report_bad_dirs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["report", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "morphquad report: error:" in err and "not a run directory" in err
    root = make_run(tmp_path / "run", 50)
    stream_path(root, "reference").unlink()
    assert main(["report", str(root), "--no-figures"]) == 1
    assert "stream file of topic 'reference' is missing" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["report"])  # no DIR: a usage error
    assert exc.value.code == 2


def test_cli_report_truncated_capture_warns_and_succeeds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = make_run(tmp_path / "run", 200, manifest={"kind": "capture"})
    with open(stream_path(root, "control"), "ab") as f:
        f.write(b"\0" * 7)
    assert main(["report", str(root), "--no-figures"]) == 0
    captured = capsys.readouterr()
    assert "warning:" in captured.err and "7 trailing bytes" in captured.err
    assert "samples    199" in captured.out


def test_cli_report_compare_prints_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    st = make_run(tmp_path / "st", 400, pos_err=(0.01, 0.0, 0.0))
    bs = make_run(tmp_path / "bs", 400, pos_err=(0.1, 0.0, 0.0),
                  manifest={"controller": "backstepping"})
    assert main(["report", str(st), "--compare", str(bs), "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "square (paper Table 5)" in out and "29.2x" in out and "100.0x" in out
