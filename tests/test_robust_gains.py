"""The robust gain preset (docs/gains.md) in the realistic world, against the model errors of
issue-sized magnitude: the plant's mass and inertia 20 % off the autopilot's belief and a
30 ms rotor lag. Every controller that declares a robust preset flies the square (all six
configurations) and the circle to the end, with MSE_position under the bound below.

The corners are combined, two flights per scenario and controller instead of five, each one
harsher than the single errors it stacks (docs/gains.md lists the single corners as
measured): ``heavy`` is the sluggish vehicle (20 % more mass and inertia than believed, the
controller's authority 17 % short), ``light`` the twitchy one (20 % less: the loops' gains
25 % too high); both with the lag of 30 ms up and down, the part of the realistic world that
crashed the paper's gains.
"""

from __future__ import annotations

import resource
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from autopilot.controllers import controllers
from autopilot.controllers.base import ROBUST_GAINS

LAG = {"motor_tau": 0.03, "motor_tau_down": 0.03}
CORNERS = {
    "heavy": {"mismatch": {"mass": 0.2, "inertia": 0.2}, "actuators": LAG},
    "light": {"mismatch": {"mass": -0.2, "inertia": -0.2}, "actuators": LAG},
}
#: Every controller with a robust preset joins (st, backstepping, the disturbance observer's).
CONTROLLERS = tuple(c.name for c in controllers() if ROBUST_GAINS in c.presets)
#: MSE_position bound [m^2]: the largest measured (1.70, backstepping, square, light; seed 0)
#: plus 30 %. Most of it is the GNSS-aided estimate's own error (docs/gains.md), which the
#: controller cannot remove; a crash or a loss of attitude is orders of magnitude above it.
MSE_POSITION_BOUND = 2.2


def _fly(job: tuple[str, str, str]) -> tuple[str, str, str, bool, str, float, float]:
    from autopilot.wire import RECORDS
    from gcs_scripts.report.metrics import compute_metrics
    from gcs_scripts.runs.rundir import Run
    from sitl.config import config_from_dict
    from sitl.offline import run_offline
    from sitl.scenarios import scenario

    scen, ctl, corner = job
    config = config_from_dict({**CORNERS[corner], "gains": ROBUST_GAINS}, world="realistic")

    streams: dict[str, list[bytes]] = {}
    result = run_offline(scenario(scen), ctl, config,
                         sink=lambda t, d: streams.setdefault(t, []).append(d))
    run = Run.from_streams({t: np.frombuffer(b"".join(p), RECORDS[t])
                            for t, p in streams.items()})
    mse = float(compute_metrics(run)["mse_position"]) if not result.crashed else float("inf")
    return scen, ctl, corner, result.crashed, result.crash_reason, result.sim_s, mse


def _compile_here() -> None:
    """Compile the realistic world's kernels in this process before it forks the workers,
    which then share them instead of compiling each its own (minutes on a cold cache)."""
    from gcs_scripts.campaign.flight import flown_scenario
    from sitl.config import config_from_dict
    from sitl.offline import compile_kernels, run_offline

    compile_kernels()
    config = config_from_dict({"gains": ROBUST_GAINS}, world="realistic")
    for ctl in CONTROLLERS:
        run_offline(flown_scenario("square", 0.3), ctl, config, sink=lambda t, d: None)


@pytest.fixture(scope="module")
def flights() -> list[tuple]:
    jobs = [(s, c, k) for s in ("square", "circle") for c in CONTROLLERS for k in CORNERS]
    _compile_here()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_fly, jobs))
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    print(f"\n{len(jobs)} realistic flights in {cpu:.1f} s of CPU")
    for r in results:
        print(f"  {r[0]:6s} {r[1]:12s} {r[2]:5s} crashed={r[3]} MSE_position {r[6]:.3f}")
    return results


@pytest.mark.slow
@pytest.mark.timeout(900)  # 36 s of CPU, but up to 8x that in wall time at a load of 16
def test_st_backstepping_and_the_observer_fly_the_model_errors_of_the_issue(flights) -> None:
    assert {"st", "backstepping"} <= set(CONTROLLERS)
    assert len(flights) == 2 * len(CONTROLLERS) * len(CORNERS)
    for scen, ctl, corner, crashed, reason, sim_s, mse in flights:
        assert not crashed, f"{scen}/{ctl}/{corner} crashed at {sim_s:.1f} s: {reason}"
        assert sim_s == {"square": 60.0, "circle": 40.0}[scen]
        assert mse < MSE_POSITION_BOUND, f"{scen}/{ctl}/{corner}: MSE_position {mse:.3f}"


@pytest.mark.slow
def test_the_rotor_lag_alone_crashes_the_papers_gains_and_not_the_robust_ones() -> None:
    """The cause of the realistic world's crash (docs/gains.md): in the paper world, the
    realistic world's rotor lag by itself (12.5 ms up, 25 ms down) crashes st with the paper's
    gains after the X->Y fold at 10 s; the robust gains fly the same world to the end."""
    from sitl.config import config_from_dict
    from sitl.offline import run_offline
    from sitl.scenarios import SQUARE

    lag = {"actuators": {"motor_tau": 0.0125, "motor_tau_down": 0.025}}
    paper = run_offline(SQUARE, "st", config_from_dict(lag))
    assert paper.crashed and 10.0 < paper.sim_s < 20.0, (paper.sim_s, paper.crash_reason)
    robust = run_offline(SQUARE, "st", config_from_dict({**lag, "gains": ROBUST_GAINS}))
    assert not robust.crashed and robust.sim_s == SQUARE.duration_s
