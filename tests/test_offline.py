"""The result that matters (issue 2): the paper's two scenarios flown offline by the 1 ms loop,
written as run directories and measured by the report's own eq. (84) code.

The flights are flown once per session (``offline_flights`` in conftest.py): the paper's two
controllers, and the PX4-style PID where the check is not about the paper's numbers.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from autopilot import wire
from gcs_scripts.report.tables import PAPER
from gcs_scripts.runs.rundir import open_run, stream_path
from sitl.config import Disturbance, SimConfig
from sitl.scenarios import CIRCLE, SQUARE

pytestmark = pytest.mark.slow  # its fixture flies the six offline runs (~8 s)

SCENARIOS = ("square", "circle")
#: The paper's Tables 5 and 6: MSE_position of "st" and the classical/st ratio of MSE_position.
PAPER_MSE_POSITION_ST = {"square": 0.0014, "circle": 0.0210}
PAPER_RATIO = {"square": 29.0, "circle": 10.0}


def raw(flight, topic: str) -> np.ndarray:
    """A stream read straight from its file with the in-process record layout."""
    return np.fromfile(stream_path(flight.path, topic), dtype=wire.RECORDS[topic])


def test_the_papers_numbers_in_the_report_are_the_papers() -> None:
    for s in SCENARIOS:
        assert PAPER[s]["st"]["mse_position"] == PAPER_MSE_POSITION_ST[s]
        ratio = PAPER[s]["backstepping"]["mse_position"] / PAPER[s]["st"]["mse_position"]
        assert math.floor(ratio) == PAPER_RATIO[s]


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("controller", ["st", "backstepping", "pid", "dob"])
def test_every_flight_completes_without_crash_or_refused_fold(offline_flights, scenario,
                                                              controller) -> None:
    f = offline_flights[scenario, controller]
    duration = {"square": SQUARE, "circle": CIRCLE}[scenario].duration_s
    assert not f.result.crashed, f.result.crash_reason
    assert f.result.refused_folds == []
    assert f.result.ticks == round(duration * 1000)
    assert f.metrics["n_samples"] == f.result.ticks  # every 1 kHz sample, nothing dropped
    state, ref, ctl = raw(f, "state"), raw(f, "reference"), raw(f, "control")
    assert state.size == f.result.ticks + 1  # the initial state and one per tick
    assert ref.size == ctl.size == f.result.ticks
    assert np.array_equal(state["seq"], np.arange(state.size))
    assert np.all(np.isfinite(state["pos"])) and np.all(state["pos"][:, 2] >= 0.0)
    kinds = raw(f, "event")["kind"]
    assert wire.EVENT_CRASH not in kinds and wire.EVENT_FOLD_FAILED not in kinds


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_st_beats_classical_backstepping_in_position_and_attitude(offline_flights,
                                                                 scenario) -> None:
    st = offline_flights[scenario, "st"].metrics
    bs = offline_flights[scenario, "backstepping"].metrics
    assert st["mse_position"] < bs["mse_position"]
    assert st["mse_attitude"] < bs["mse_attitude"]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_st_position_error_at_or_below_the_papers(offline_flights, scenario) -> None:
    assert offline_flights[scenario, "st"].metrics["mse_position"] <= \
        PAPER_MSE_POSITION_ST[scenario]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_classical_over_st_ratio_at_least_the_papers(offline_flights, scenario) -> None:
    st = offline_flights[scenario, "st"].metrics["mse_position"]
    bs = offline_flights[scenario, "backstepping"].metrics["mse_position"]
    assert bs / st >= PAPER_RATIO[scenario]


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("controller", ["st", "backstepping", "pid", "dob"])
def test_msi_is_dominated_by_hover_thrust(offline_flights, scenario, controller) -> None:
    """model-spec §11: MSI ~ (mg)^2 = 116.4 and U2..U4 add well under 0.1 %; a gentle
    flight stays within 2 % of it."""
    m = offline_flights[scenario, controller].metrics
    mg2 = (1.1 * 9.81) ** 2
    assert m["msi"] == pytest.approx(mg2, rel=0.02)
    assert m["msi_u1"] / m["msi"] > 0.999
    assert m["msi"] == pytest.approx(sum(m[f"msi_u{i}"] for i in range(1, 5)), rel=1e-12)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("controller", ["st", "backstepping", "pid", "dob"])
def test_metrics_agree_with_an_independent_computation_from_the_raw_streams(
    offline_flights, scenario, controller
) -> None:
    """State after tick k is stamped (k+1) ms, reference/control of tick k are stamped k ms
    (docs/run-directory.md), so state[k] pairs with reference[k] and control[k]."""
    f = offline_flights[scenario, controller]
    state, ref, ctl = raw(f, "state"), raw(f, "reference"), raw(f, "control")
    assert np.array_equal(state["t_us"][:-1], ref["t_us"])
    assert np.array_equal(ref["t_us"], ctl["t_us"])
    e_pos = state["pos"][:-1] - ref["pos"]
    e_att = state["euler"][:-1] - ctl["att_d"]
    e_att[:, 2] = (e_att[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert f.metrics["mse_position"] == pytest.approx(np.mean(np.sum(e_pos**2, axis=1)),
                                                      rel=1e-12)
    assert f.metrics["mse_attitude"] == pytest.approx(np.mean(np.sum(e_att**2, axis=1)),
                                                      rel=1e-12)
    assert f.metrics["msi"] == pytest.approx(np.mean(np.sum(ctl["u"] ** 2, axis=1)), rel=1e-12)


def test_square_passes_through_all_six_configurations_in_order(offline_flights) -> None:
    f = offline_flights["square", "st"]
    order = [c.id for c in wire.CONFIGURATIONS]  # X, Y, YI, H, T, O
    # the reference stream's target configuration changes X -> Y -> YI -> H -> T -> O
    config = raw(f, "reference")["config"].astype(int)
    changes = config[np.r_[True, config[1:] != config[:-1]]]
    assert changes.tolist() == order
    # the folds start at the waypoints (every 10 s) and complete in that order
    events = raw(f, "event")
    start = events[events["kind"] == wire.EVENT_FOLD_START]
    done = events[events["kind"] == wire.EVENT_FOLD_DONE]
    assert start["value"].astype(int).tolist() == order[1:]
    assert done["value"].astype(int).tolist() == order[1:]
    assert start["t_us"].tolist() == [k * 10_000_000 for k in range(1, 6)]
    # an arm step of pi/4 settles in ~0.2 s, the T->O one of pi in ~0.6 s (model-spec §6)
    assert np.all(done["t_us"] - start["t_us"] < 1_000_000)
    # and the arms really are in each configuration for the rest of its leg
    state = raw(f, "state")
    t = state["t_us"] / 1e6
    for k, c in enumerate(wire.CONFIGURATIONS):
        leg = (t >= 10 * k + 1.0) & (t < 10 * k + 10)
        assert np.max(np.abs(state["sigma"][leg] - np.array(c.sigma))) < 0.02, c.name


def test_same_seed_same_inputs_same_bytes(offline_flights, offline_flyer, tmp_path) -> None:
    """A second flight of the circle writes every stream bit for bit the same."""
    again = offline_flyer("circle", "st", tmp_path / "again")
    first = offline_flights["circle", "st"]
    for topic in wire.TOPICS:
        a = stream_path(first.path, topic).read_bytes()
        b = stream_path(again.path, topic).read_bytes()
        assert a == b, topic
    assert again.metrics == first.metrics


def _short_circle_bytes(flyer, out: Path, seed: int) -> bytes:
    config = SimConfig(d1=Disturbance(kind="random"), seed=seed)
    f = flyer("circle", "st", out, scenario=replace(CIRCLE, duration_s=3.0), config=config)
    return stream_path(f.path, "state").read_bytes()


def test_random_disturbance_is_reproduced_by_its_seed_only(offline_flyer, tmp_path) -> None:
    a = _short_circle_bytes(offline_flyer, tmp_path / "a", seed=1)
    b = _short_circle_bytes(offline_flyer, tmp_path / "b", seed=1)
    c = _short_circle_bytes(offline_flyer, tmp_path / "c", seed=2)
    assert a == b
    assert a != c


def test_run_directory_reads_back_through_open_run(offline_flights) -> None:
    f = offline_flights["square", "backstepping"]
    run = open_run(f.path)
    assert run.manifest["complete"] is True
    assert run.manifest["samples"]["state"] == f.result.ticks + 1
    assert run.lost_samples("state") == 0 and run.lost_samples("control") == 0
