"""The compiled whole-flight path (sitl.flight_kernel) against the per-tick path: the same
streams byte for byte, every topic, on the paper's scenarios with every compiled controller,
through folds, crashes and the per-tick ticks it hands back; a controller without a compiled
tick flies per tick and the run says so."""

from __future__ import annotations

from collections import defaultdict

import pytest

from sitl.offline import run_offline
from sitl.scenarios import scenario


def _fly(scenario_name: str, controller: str, path: str, **kwargs) -> tuple[object, dict]:
    streams: dict[str, bytearray] = defaultdict(bytearray)
    result = run_offline(scenario(scenario_name), controller,
                         sink=lambda topic, data: streams[topic].extend(data), path=path,
                         **kwargs)
    return result, {t: bytes(b) for t, b in streams.items()}


def _assert_same_flight(scenario_name: str, controller: str, **kwargs) -> object:
    compiled, c_streams = _fly(scenario_name, controller, "auto", **kwargs)
    per_tick, p_streams = _fly(scenario_name, controller, "per-tick", **kwargs)
    assert compiled.path == "compiled"
    assert per_tick.path.startswith("per-tick")
    assert set(c_streams) == set(p_streams) >= {"state", "reference", "control", "estimate",
                                                 "event"}
    for topic in p_streams:
        assert len(c_streams[topic]) == len(p_streams[topic]), topic
        assert c_streams[topic] == p_streams[topic], topic
    for name in ("ticks", "sim_s", "crashed", "crash_reason", "refused_folds"):
        assert getattr(compiled, name) == getattr(per_tick, name), name
    return compiled


def test_the_square_with_its_folds_gives_the_same_bytes_on_both_paths() -> None:
    result = _assert_same_flight("square", "st")
    assert result.ticks == 60_000 and not result.crashed


def test_the_implicit_st_gives_the_same_bytes_on_both_paths() -> None:
    """ST_DISC = 1, the implicit sign terms, rides in the controller's block to both paths."""
    result = _assert_same_flight("square", "st", params={"ST_DISC": 1})
    assert result.ticks == 60_000 and not result.crashed


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["st", "backstepping", "pid", "dob"])
@pytest.mark.parametrize("scenario_name", ["square", "circle"])
def test_every_paper_flight_gives_the_same_bytes_on_both_paths(scenario_name: str,
                                                                controller: str) -> None:
    _assert_same_flight(scenario_name, controller)


def test_a_crash_is_the_per_tick_paths_crash() -> None:
    """A flight that crashes mid-way: the compiled path hands the crashing tick back, and the
    wreck, its reason and its event are the per-tick path's."""
    result = _assert_same_flight("square", "st", params=CRASHING)
    assert result.crashed and 0 < result.ticks < 60_000


#: Gains that make the square crash mid-way.
CRASHING = {"CTL_KAP_Z": 1.0e4}


def test_a_python_controller_flies_per_tick_and_says_why(scratch_registry) -> None:
    from autopilot.controllers import Controller

    class Hover(Controller):
        name = "python-hover"

        def reset(self) -> None:
            pass

        def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:  # noqa: ANN001
            u[:] = (10.8, 0.0, 0.0, 0.0)

    scratch_registry.register(Hover)
    result = run_offline(scenario("circle"), "python-hover")
    assert result.path == "per-tick: controller 'python-hover' has no compiled tick"


def test_an_unknown_path_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown path 'fast'"):
        run_offline(scenario("circle"), "st", path="fast")


def test_a_world_with_per_tick_inputs_flies_per_tick_and_says_why() -> None:
    """Wind and a battery-fed supply voltage are computed in Python each tick: per tick."""
    from dataclasses import replace

    from sitl.build import scenario_vehicle
    from sitl.config import SimConfig, Wind
    from sitl.flight_kernel import CompiledFlight

    circle = scenario("circle")
    assert CompiledFlight.why_not(scenario_vehicle(circle, "st")) is None
    windy = replace(SimConfig(), wind=Wind(speed=3.0))
    assert CompiledFlight.why_not(scenario_vehicle(circle, "st", windy)) == \
        "the wind model moves the air each tick"


@pytest.mark.slow
def test_an_in_memory_flight_gives_the_run_directorys_metrics(offline_flights) -> None:
    """What campaigns and the bench do: a flight's records collected from its sink, read as a
    Run held in memory by the report's own code, give the metrics of the run directory."""
    import numpy as np

    from autopilot.wire import RECORDS
    from gcs_scripts.report.metrics import compute_metrics
    from gcs_scripts.runs.rundir import Run

    _, streams = _fly("circle", "st", "auto")
    # The controller's name, as a campaign's run has it: the raw eq. (60) angles are its.
    run = Run.from_streams({t: np.frombuffer(b, RECORDS[t]) for t, b in streams.items()},
                           {"controller": "st"})
    assert compute_metrics(run) == offline_flights[("circle", "st")].metrics
