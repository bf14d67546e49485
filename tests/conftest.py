"""Shared pytest fixtures. Each block says whose tests use it; add yours in a block of its own."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

# --- the order of the modules (the whole suite) -------------------------------------------------


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The modules with the most slow tests first, each module's tests in their own order.
    The two workers take whole modules in this order (--dist loadscope --no-loadscope-reorder),
    so the long ones start early and the run ends on short ones, not on one worker finishing a
    long module while the other has nothing left."""
    def module(item: pytest.Item) -> str:
        return item.nodeid.split("::")[0]

    slow = Counter(module(item) for item in items if item.get_closest_marker("slow"))
    items.sort(key=lambda item: -slow[module(item)])  # stable: modules stay whole


# --- offline flights of the paper's scenarios (test_offline.py, test_controllers.py) --------------


@dataclass(frozen=True)
class Flight:
    """One offline run of a paper scenario written as a run directory, and its eq. (84)."""

    scenario: str
    controller: str
    path: Path  #: the run directory
    result: object  #: sitl.offline.OfflineResult
    metrics: dict  #: gcs_scripts.report.metrics.compute_metrics of the directory


def fly_offline(scenario_name: str, controller: str, out: Path, **kwargs) -> Flight:
    """Fly ``scenario_name`` with ``controller`` through ``run_offline`` into a RunWriter
    directory ``out`` and compute its metrics with the report's own code."""
    from gcs_scripts.report.metrics import compute_metrics
    from gcs_scripts.runs.rundir import RunWriter, open_run
    from sitl.offline import run_offline
    from sitl.scenarios import scenario

    scen = kwargs.pop("scenario", None) or scenario(scenario_name)
    manifest = {"kind": "sim", "scenario": scenario_name, "controller": controller}
    with RunWriter(out, manifest) as writer:
        result = run_offline(scen, controller, sink=writer.write, **kwargs)
        writer.close(manifest)
    return Flight(scenario_name, controller, out, result, compute_metrics(open_run(out)))


@pytest.fixture(scope="session")
def offline_flyer():
    """``fly_offline`` for tests that need a flight of their own (another seed, a copy)."""
    return fly_offline


@pytest.fixture(scope="session")
def offline_flights(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], Flight]:
    """The paper's scenarios flown by the controllers of the tree (square/circle x st,
    backstepping, pid, dob), once per test session (about 2 s each): {(scenario, controller):
    Flight}."""
    root = tmp_path_factory.mktemp("offline")
    return {
        (s, c): fly_offline(s, c, root / f"{s}-{c}")
        for s in ("square", "circle")
        for c in ("st", "backstepping", "pid", "dob")
    }


# --- a registry of controllers to add to (test_controllers.py, test_controller_registry.py) ------


@pytest.fixture
def scratch_registry(monkeypatch: pytest.MonkeyPatch):
    """The controller registry, found as usual, that a test may register more controllers
    into; the real one is back afterwards. Yields the registry module."""
    from autopilot.controllers import controller_names, registry

    controller_names()  # discovered first, so that the copy holds everything
    monkeypatch.setattr(registry, "_registered", dict(registry._registered))
    return registry


# --- the vehicles' state directory (every test that starts a vehicle) ---------------------------


@pytest.fixture(scope="session", autouse=True)
def _own_state_home(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Vehicles started by the tests keep their state (signing keys) in a directory of the
    session, never in the user's ~/.local/state."""
    os.environ["XDG_STATE_HOME"] = str(tmp_path_factory.mktemp("state-home"))


# --- the Python processes the tests start, and the kernels they load (the whole suite) ----------

ROOT = Path(__file__).resolve().parents[1]
#: What a SITL compiles as it starts (``sitl.process``), and a realistic world's vehicle for
#: 0.3 s (its sensors and the EKF).
_WARM_UP = """
from sitl.build import scenario_vehicle
from sitl.config import load_config
from sitl.offline import compile_kernels
from sitl.process import warm_up_kernels
from sitl.scenarios import SQUARE

compile_kernels()
warm_up_kernels()
vehicle = scenario_vehicle(SQUARE, config=load_config(world="realistic"))
for _ in range(300):
    vehicle.loop.tick()
"""


def pytest_configure(config: pytest.Config) -> None:
    """Every Python the tests start imports the packages of this tree, whatever its working
    directory (a guide's snippet runs in a temporary one, the console scripts from the venv's
    bin): never a copy installed before an edit, and one on-disk cache of the compiled
    kernels, since numba keys its cache by the source file's path: an installed copy beside
    the tree would compile them all again (about 45 s of CPU on a fresh clone)."""
    root = str(ROOT)
    paths = [root, *(p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                     if p and p != root)]
    os.environ["PYTHONPATH"] = os.pathsep.join(paths)


def pytest_sessionstart(session: pytest.Session) -> None:
    """The kernels compiled once, in one process, before any test or worker starts: on a
    fresh clone every vehicle, worker and test started before numba's cache held them would
    compile them all again (a SITL's start alone is 53 s of CPU then), several at a time.
    With the cache full this is a few seconds of loading it."""
    if os.environ.get("PYTEST_XDIST_WORKER") or session.config.option.collectonly:
        return  # a worker: the process that started it did this
    terminal = session.config.pluginmanager.get_plugin("terminalreporter")
    if terminal is not None:
        terminal.write_line("compiling the kernels once (minutes on a fresh clone, then seconds)")
    try:
        done = subprocess.run([sys.executable, "-c", _WARM_UP], cwd=ROOT, capture_output=True,
                              text=True, timeout=900)
    except subprocess.TimeoutExpired:
        print("conftest: compiling the kernels took over 900 s; the tests compile them",
              file=sys.stderr)
        return
    if done.returncode != 0:  # the tests that use the kernels will say what is wrong
        lines = done.stderr.strip().splitlines()
        print(f"conftest: compiling the kernels failed: {lines[-1] if lines else ''}",
              file=sys.stderr)


# --- one run directory written by `morphquad sim` (test_ulog.py, test_analysis.py) -----------


@pytest.fixture(scope="session")
def sim_square_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``morphquad sim square --controller st --no-figures`` into a fresh directory, once per
    session: streams, metrics and flight.ulg as the command writes them."""
    from gcs_scripts.cli import main

    out = tmp_path_factory.mktemp("sim-square") / "square-st"
    assert main(["sim", "square", "--controller", "st", "--out", str(out), "--no-figures"]) == 0
    return out
