"""The metrics beyond eq. (84): raw and filtered attitude, chattering, saturation, peaks,
applied controls and the flight's outcome, each on a synthetic run with a known answer; and
the raw/filtered claim of the issue on the real square."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _report_synth import TICK_US, records

from autopilot import wire
from autopilot.airframe import Airframe, frame_at
from autopilot.allocation import SAT_CLIPPED, SAT_ILL_CONDITIONED, SAT_YAW
from autopilot.controllers import make_controller
from autopilot.controllers.base import D_ATT, D_RAW, D_UX, D_UY
from autopilot.params import ParamTable
from autopilot.reference import REF_LEN
from autopilot.vehicle import onboard_specs
from autopilot.wire import CONFIG_BY_NAME
from gcs_scripts.report import tables
from gcs_scripts.report.metrics import (
    HF_CUTOFF_HZ,
    METRIC_KEYS,
    OUTCOME_KEYS,
    compute_metrics,
    flight_metrics,
    high_frequency_part,
    total_variation_rate,
    write_metrics,
)
from gcs_scripts.runs.rundir import RunWriter, open_run

N = 2000  #: 2 s at 1 kHz: whole periods of 1 Hz and 50 Hz


def _write(path: Path, recs: dict[str, np.ndarray], manifest: dict | None = None,
           events: np.ndarray | None = None) -> Path:
    w = RunWriter(path)
    for topic, r in recs.items():
        w.write(topic, r)
    if events is not None:
        w.write("event", events)
    info = {"kind": "sim", "scenario": "square", "controller": "st", "seed": 0}
    info.update(manifest or {})
    return w.close(info)


def _run(tmp_path: Path, edit=None, manifest: dict | None = None, events=None):
    """A synthetic run (tests/_report_synth.py) of N joined samples (the control of tick 0 has
    no state beside it), its records changed by ``edit``."""
    recs = records(N + 1)
    if edit is not None:
        edit(recs)
    return open_run(_write(tmp_path / "run", recs, manifest, events))


def test_every_metric_key_is_computed_and_the_paper_ones_come_first(tmp_path: Path) -> None:
    m = compute_metrics(_run(tmp_path))
    assert list(m) == list(METRIC_KEYS)
    assert METRIC_KEYS[:3] == ("mse_position", "mse_attitude", "msi")
    assert m["mse_attitude_filtered"] == m["mse_attitude"]  # the paper-table column, renamed


# --- raw (eq. 60) and filtered attitude --------------------------------------------------------


def _raw_tilt_state(recs: dict[str, np.ndarray], ux: float, uy: float, err: float) -> None:
    """ux, uy of every tick, the filtered att_d elsewhere, and the state at eq. (60)'s angles
    (yaw_d 0: phi_d = asin(-uy), theta_d = asin(ux / cos phi_d)) plus ``err`` in roll."""
    ctl, st = recs["control"], recs["state"]
    ctl["ux"], ctl["uy"] = ux, uy
    phi_d = math.asin(-uy)
    theta_d = math.asin(ux / math.cos(phi_d))
    ctl["att_d"][:, 0] = phi_d + 0.01  # a filter lagging by 0.01 rad in roll
    ctl["att_d"][:, 1] = theta_d
    st["euler"][:, 0] = phi_d + err
    st["euler"][:, 1] = theta_d
    st["euler"][:, 2] = 0.0


def test_raw_attitude_error_is_against_eq60_and_the_filtered_against_att_d(
        tmp_path: Path) -> None:
    run = _run(tmp_path, lambda r: _raw_tilt_state(r, 0.1, -0.05, 0.003))
    m = compute_metrics(run)
    assert m["mse_attitude_raw"] == pytest.approx(0.003**2, rel=1e-9)
    assert m["mse_attitude_filtered"] == pytest.approx((0.003 - 0.01) ** 2, rel=1e-9)
    assert m["max_attitude_error_raw"] == pytest.approx(0.003, rel=1e-9)
    assert m["max_attitude_error"] == pytest.approx(0.007, rel=1e-9)


def test_raw_tilt_is_limited_by_the_flights_tilt_limit(tmp_path: Path) -> None:
    # ux = 0.8 asks 53 deg of pitch; CTL_TILT_MAX 20 deg holds it at 20 deg.
    def edit(r: dict[str, np.ndarray]) -> None:
        r["control"]["ux"], r["control"]["uy"] = 0.8, 0.0
        r["state"]["euler"] = 0.0

    m = compute_metrics(_run(tmp_path, edit, {"parameters": {"CTL_TILT_MAX": 20.0}}))
    assert m["mse_attitude_raw"] == pytest.approx(math.radians(20.0) ** 2, rel=1e-9)


def test_a_controller_without_a_filter_has_raw_equal_to_filtered(tmp_path: Path) -> None:
    m = compute_metrics(_run(tmp_path, lambda r: _raw_tilt_state(r, 0.1, -0.05, 0.003),
                             {"controller": "pid"}))
    assert m["mse_attitude_raw"] == m["mse_attitude_filtered"]


def test_an_unknown_controller_has_no_raw_attitude_metric(tmp_path: Path) -> None:
    run = _run(tmp_path, manifest={"controller": "not-installed-here"})
    assert math.isnan(write_metrics(run)["mse_attitude_raw"])
    on_disk = json.loads((run.path / "metrics.json").read_text())
    assert on_disk["mse_attitude_raw"] is None and on_disk["mse_position"] is not None


# The kernel's two laws and the PID (dob runs on its compiled tick only, with the kernel's step).
@pytest.mark.parametrize("name", ["st", "backstepping", "pid"])
def test_the_recomputed_raw_tilt_is_the_controllers_own(name: str) -> None:
    """A step of each controller with a large position error: the angles it computed before
    any filter (diag D_RAW) are what ``unfiltered_tilt`` recomputes from its recorded
    control record (ux, uy, att_d), bit for bit."""
    af = Airframe()
    x = np.zeros(24)
    x[16:20] = CONFIG_BY_NAME["X"].sigma
    x[0], x[1], x[2], x[8] = 0.8, -0.5, 2.0, 0.4  # off the reference, yawed
    ref = np.zeros(REF_LEN)
    ref[2], ref[9] = 2.0, 1.1
    _, J, _ = frame_at(x[16:20], af)
    params = ParamTable(onboard_specs())
    ctl = make_controller(name, params, af.packed())
    rec = np.zeros(3, wire.RECORDS["control"])
    for i in range(rec.size):  # the filter starts at the raw angles, then lags them
        ctl.compute(1e-3, x, ref, J, 0.0, False, np.zeros(4))
        rec[i]["ux"], rec[i]["uy"] = ctl.diag[D_UX], ctl.diag[D_UY]
        rec[i]["att_d"] = ctl.diag[D_ATT:D_ATT + 3]
        x[0] += 0.05
    raw = type(ctl).unfiltered_tilt(rec, dict(params.items()))
    assert np.array_equal(raw[-1], ctl.diag[D_RAW:D_RAW + 2])
    assert np.all(np.abs(raw[-1]) > 1e-3)  # a real tilt, not zeros compared with zeros


# --- chattering --------------------------------------------------------------------------------


def test_total_variation_of_a_bang_bang_signal() -> None:
    t = np.arange(N) * 1e-3
    x = np.where(np.arange(N) % 2 == 0, 0.02, -0.02)  # U4 bang-bang at +-0.02 N m every tick
    assert total_variation_rate(x[:, None], t)[0] == pytest.approx(0.04 / 1e-3, rel=1e-12)
    assert total_variation_rate(np.ones((N, 1)), t)[0] == 0.0
    assert math.isnan(total_variation_rate(x[:1, None], t[:1])[0])


def test_high_frequency_part_of_two_sines() -> None:
    t = np.arange(N) * 1e-3
    slow, fast = 0.3 * np.sin(2 * np.pi * 1.0 * t), 0.04 * np.sin(2 * np.pi * 50.0 * t)
    rms, share = high_frequency_part(np.stack([slow + fast + 5.0, slow], axis=1), 1e-3)
    assert HF_CUTOFF_HZ == 10.0
    assert rms[0] == pytest.approx(0.04 / math.sqrt(2.0), rel=1e-9)
    assert share[0] == pytest.approx(0.04**2 / (0.04**2 + 0.3**2), rel=1e-9)
    assert rms[1] == pytest.approx(0.0, abs=1e-12) and share[1] == pytest.approx(0.0, abs=1e-12)
    rms_c, share_c = high_frequency_part(np.full((N, 1), 3.0), 1e-3)
    assert rms_c[0] == 0.0 and share_c[0] == 0.0


@pytest.mark.parametrize("width", [1, 2, 3, 4, 7, 8, 16])
def test_the_reductions_give_numpys_bits(width: int) -> None:
    from gcs_scripts.report.reductions import column_means, column_sums, row_sums

    rng = np.random.default_rng(width)
    for n in (1, 2, 9, 60001):
        a = rng.normal(size=(n, width)) * 1e3
        for x in (a, a**2, a[:, ::-1], a[::3], np.asfortranarray(a)):
            assert np.array_equal(column_sums(x), np.sum(x, axis=0))
            assert np.array_equal(column_means(x), np.mean(x, axis=0))
            assert np.array_equal(row_sums(x), np.sum(x, axis=1))
    # and of a flight's (N, 3) squares, whose pairwise sum would differ in the last bits
    x = (rng.normal(size=(60000, 3)) * 0.1) ** 2
    assert not np.array_equal(np.ascontiguousarray(x.T).sum(axis=1), column_sums(x))


def test_chattering_metrics_of_a_run(tmp_path: Path) -> None:
    k = np.arange(N + 1)

    def edit(r: dict[str, np.ndarray]) -> None:
        r["control"]["u"][:, 3] = np.where(k % 2 == 0, 0.02, -0.02)  # U4: bang-bang
        r["control"]["u"][:, 1] = 0.1 + 0.01 * np.sin(2 * np.pi * 50.0 * k * 1e-3)
        r["control"]["omega_cmd"][:, 0] = 400.0 + np.where(k % 2 == 0, 5.0, -5.0)

    m = compute_metrics(_run(tmp_path, edit))
    span = (N - 1) * 1e-3
    assert m["tv_u4"] == pytest.approx(0.04 * (N - 1) / span, rel=1e-12)
    assert m["tv_u3"] == 0.0  # constant -0.2
    assert m["tv_rotor"] == pytest.approx(10.0 * (N - 1) / span / 4, rel=1e-12)  # 1 of 4
    assert m["max_rotor_step"] == 10.0
    assert m["hf_rms_u2"] == pytest.approx(0.01 / math.sqrt(2.0), rel=1e-9)
    assert m["hf_share_u2"] == pytest.approx(1.0, rel=1e-9)
    assert m["hf_rms_u4"] == pytest.approx(0.02, rel=1e-9)  # all of it at 500 Hz
    assert m["hf_rms_rotor"] == pytest.approx(5.0 / 4, rel=1e-9)
    assert m["hf_share_u3"] == pytest.approx(0.0, abs=1e-12)  # rounding of the mean only


# --- saturation, applied controls --------------------------------------------------------------


def test_saturation_share_counts_cut_demands_not_a_damped_inverse(tmp_path: Path) -> None:
    def edit(r: dict[str, np.ndarray]) -> None:
        sat = r["control"]["saturation"]
        sat[0] = SAT_YAW  # tick 0: no state beside it, not a sample
        sat[1:101] = SAT_YAW
        sat[101:151] = SAT_CLIPPED | SAT_ILL_CONDITIONED
        sat[151:400] = SAT_ILL_CONDITIONED  # not a saturation

    assert compute_metrics(_run(tmp_path, edit))["saturation_share"] == pytest.approx(150 / N)


def test_msi_applied_is_from_the_rotor_commands_through_the_believed_airframe(
        tmp_path: Path) -> None:
    # X configuration, four equal speeds: U1 = 4 b w^2, the torques cancel.
    af = Airframe(b=3.0e-5)

    def edit(r: dict[str, np.ndarray]) -> None:
        r["control"]["omega_cmd"] = 400.0
        r["control"]["u"] = (99.0, 1.0, 1.0, 1.0)  # demanded: not what the rotors make
        r["control"]["saturation"][: (N + 1) // 2] = SAT_CLIPPED  # the first half of the flight

    m = compute_metrics(_run(tmp_path, edit, {"sim_config": {"airframe": vars(af)}}))
    applied, demanded = (4 * 3.0e-5 * 400.0**2) ** 2, 99.0**2 + 3.0
    # Where nothing was cut, the mixer inverted M exactly: the applied U is the demanded one.
    cut = (N + 1) // 2 - 1  # the flagged ticks beside a state (tick 0 has none)
    assert m["msi_applied"] == pytest.approx((cut * applied + (N - cut) * demanded) / N,
                                             rel=1e-9)
    assert m["msi"] == pytest.approx(demanded, rel=1e-12)


# --- outcome -----------------------------------------------------------------------------------


def test_outcome_from_the_manifest_result(tmp_path: Path) -> None:
    crashed = {"result": {"crashed": True, "sim_s": 26.3, "crash_reason": "hit the ground"}}
    m = flight_metrics(_run(tmp_path, manifest=crashed))
    assert (m["crashed"], m["crash_time_s"], m["crash_reason"]) == (True, 26.3, "hit the ground")
    ok = flight_metrics(open_run(_write(tmp_path / "ok", records(N),
                                        {"result": {"crashed": False, "sim_s": 2.0}})))
    assert (ok["crashed"], ok["crash_time_s"], ok["crash_reason"]) == (False, None, None)
    assert set(OUTCOME_KEYS) <= set(m)


def test_outcome_from_the_event_stream_of_a_capture(tmp_path: Path) -> None:
    ev = np.zeros(2, wire.RECORDS["event"])
    ev["t_us"] = (500 * TICK_US, 1234 * TICK_US)
    ev["kind"] = (wire.EVENT_MODE, wire.EVENT_CRASH)
    ev["text"] = (b"mode", b"Crash: flipped over")
    m = flight_metrics(_run(tmp_path, events=ev))
    assert (m["crashed"], m["crash_time_s"], m["crash_reason"]) == (
        True, 1.234, "Crash: flipped over")
    assert tables.crash_text(m) == "at 1.2 s: Crash: flipped over"
    assert tables.crash_text({**m, "crashed": False}) is None


# --- the claim on the real square (one flight pair of the shared fixture) ---------------


@pytest.mark.slow  # its fixture flies the six offline runs (~8 s, shared with test_offline)
def test_st_tracks_its_filtered_angles_better_but_the_raw_eq60_ones_worse(
        offline_flights) -> None:
    st = offline_flights["square", "st"].metrics
    bs = offline_flights["square", "backstepping"].metrics
    # Filtered (the paper's MSE_attitude): st 1.8e-6 vs classical 2.8e-5.
    assert st["mse_attitude_filtered"] < bs["mse_attitude_filtered"]
    # Raw eq. (60): st 6.0e-5 vs classical 2.86e-5, st is worse.
    assert st["mse_attitude_raw"] > bs["mse_attitude_raw"]
    assert st["mse_attitude_raw"] > 10 * st["mse_attitude_filtered"]
    # Chattering: st's yaw torque switches all flight, classical's hardly moves.
    assert st["tv_u4"] > 1000 * bs["tv_u4"]
    assert st["hf_share_u4"] > 0.5 > bs["hf_share_u4"]


# --- the tables ---------------------------------------------------------------------------------


def test_the_second_table_holds_the_measured_rows_metrics_beyond_eq84(tmp_path: Path) -> None:
    m = flight_metrics(_run(tmp_path, lambda r: _raw_tilt_state(r, 0.1, -0.05, 0.003)))
    m["saturation_share"] = 0.25
    text = tables.format_text({"offline": {"square": {"st": m}}})
    first, second = text.split("\n\n")[:2]
    assert first.startswith("square (paper Table 5)") and "MSE_att_raw" not in first
    assert second.startswith("square (paper Table 5), beyond eq. (84)")
    header, _, row = second.splitlines()[1:4]
    assert header.split()[:4] == ["source", "controller", "MSE_att_raw", "MSE_att_filt"]
    assert not [ln for ln in second.splitlines() if ln.startswith("paper")]  # none of its own
    assert row.split()[:3] == ["offline", "st", f"{m['mse_attitude_raw']:.3e}"]
    assert "25.00 %" in row
    md = tables.format_markdown({"offline": {"square": {"st": m}}})
    assert "**square (paper Table 5), beyond eq. (84)**" in md
    data = tables.comparison_data({"offline": {"square": {"st": m}}})
    assert data["scenarios"][0]["rows"][2]["tv_u4"] == m["tv_u4"]


def test_a_crashed_flights_second_row_has_no_numbers_of_its_partial_flight(
        tmp_path: Path) -> None:
    m = flight_metrics(_run(tmp_path, manifest={
        "result": {"crashed": True, "sim_s": 26.3, "crash_reason": "hit the ground"}}))
    text = tables.format_text({"offline": {"square": {"st": m, "backstepping": {
        **m, "crashed": False}}}}, paper=False)
    first, second = text.split("\n\n")[:2]
    assert "CRASHED at 26.3 s: hit the ground" in first
    st_row = next(line for line in second.splitlines() if line.split()[1:2] == ["st"])
    assert set(st_row.split()[2:]) == {"—"}


def test_the_reports_summary_shows_them_and_the_crash(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from gcs_scripts.cli import main

    run = _run(tmp_path, lambda r: _raw_tilt_state(r, 0.1, -0.05, 0.003), {
        "result": {"crashed": True, "sim_s": 1.5, "crash_reason": "hit the ground"}})
    assert main(["report", str(run.path), "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "MSE_att    raw 9e-06 rad² (against eq. (60)'s angles" in out
    assert "chatter    TV U2/U3/U4 0/0/0 N·m/s" in out
    assert "saturated  0.00 % of the ticks" in out
    assert "CRASHED    at 1.5 s: hit the ground" in out
