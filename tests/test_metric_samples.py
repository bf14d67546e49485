"""The metrics of a flight that keeps no streams (``run_offline(samples=True)``: the metric
samples written as it flies) against the report's metrics of the same flight's streams: the
same dict, exactly, on both paths, through folds and a crash."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.wire import RECORDS
from gcs_scripts.campaign.flight import flown_scenario
from gcs_scripts.report.metrics import compute_metrics, run_samples, sample_metrics
from gcs_scripts.runs.rundir import Run
from sitl.build import scenario_vehicle
from sitl.config import load_config
from sitl.offline import run_offline
from sitl.samples import MetricSampler
from sitl.scenarios import SQUARE

#: Gains that make the square crash mid-way (as tests/test_compiled_path.py's).
CRASHING = {"CTL_KAP_Z": 1.0e4}


def _same(a: dict, b: dict) -> bool:
    """Equal key by key, NaN equal to NaN."""
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
        for k in a)


def _both(scenario_name: str, controller: str, duration_s: float | None,
          **kwargs) -> tuple[object, object]:
    """The flight flown with its streams and flown again with only its metric samples;
    asserts their metrics, and their samples, are the same; returns both results."""
    scen = flown_scenario(scenario_name, duration_s)
    manifest = {"controller": controller, "parameters": kwargs.get("params") or {}}
    streams: dict[str, list] = {}
    full = run_offline(scen, controller, sink=lambda t, d: streams.setdefault(t, []).append(d),
                       **kwargs)
    run = Run.from_streams({t: np.frombuffer(b"".join(p), RECORDS[t])
                            for t, p in streams.items()}, manifest)
    compact = run_offline(scen, controller, samples=True, **kwargs)
    assert compact.path == full.path and compact.ticks == full.ticks
    assert compact.crashed == full.crashed
    expected = compute_metrics(run)
    assert _same(sample_metrics(compact.samples, manifest), expected)
    from_run = run_samples(run)
    for name in ("pos", "euler", "sigma", "ref_pos"):
        assert np.array_equal(getattr(compact.samples, name), getattr(from_run, name)), name
    assert compact.samples.control.tobytes() == from_run.control.tobytes()
    assert expected["n_samples"] == compact.ticks
    return full, compact


@pytest.mark.parametrize("controller", ["st", "backstepping"])
def test_the_square_through_its_first_fold_gives_the_streams_metrics(controller: str) -> None:
    """12 s of the square: the first fold's tick (Python's) amid the compiled ones."""
    _, compact = _both("square", controller, 12.0)
    assert compact.path == "compiled"
    first_fold_s = SQUARE.fold_schedule[0][0]
    assert 0.0 < first_fold_s < 12.0
    ms = compact.samples  # the arms moved: the fold and its transition are in it
    assert not np.array_equal(ms.sigma[0], ms.sigma[-1])


@pytest.mark.parametrize("controller", ["st", "backstepping"])
def test_the_circle_gives_the_streams_metrics(controller: str) -> None:
    _, compact = _both("circle", controller, 5.0)
    assert compact.path == "compiled"


def test_a_crash_gives_the_streams_metrics_with_its_crash_tick() -> None:
    full, compact = _both("square", "st", None, params=CRASHING)
    assert compact.crashed and 0 < compact.ticks < 60_000


def test_the_realistic_world_per_tick_gives_the_streams_metrics() -> None:
    full, compact = _both("circle", "st", 2.0, config=load_config(world="realistic"))
    assert compact.path.startswith("per-tick")


def test_the_per_tick_path_asked_for_gives_the_streams_metrics() -> None:
    _both("square", "st", 2.0, path="per-tick")


def test_a_tick_without_its_sample_is_an_error_not_a_number() -> None:
    vehicle = scenario_vehicle(SQUARE)
    sampler = MetricSampler(vehicle.plant, vehicle.autopilot, 3)
    vehicle.loop.attachments.append(sampler)
    vehicle.loop.tick()
    vehicle.loop.tick()
    assert len(sampler.samples(2)) == 2
    with pytest.raises(RuntimeError, match="missing"):
        sampler.samples(3)
