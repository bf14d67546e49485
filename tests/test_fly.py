"""``morphquad fly`` end to end: a spawned SITL flown over MAVLink at 20x real time, captured
over Zenoh and reported, against the offline runs of the same scenarios.

Tolerance of a SITL flight against the offline run (SITL_TOLERANCE), per scenario: the largest
deviation of three runs of the six flights (fly at --speed 20 on a shared 2-core machine) plus
a margin of about one percentage point for MSE_position and 0.1 for MSI. Measured: square
MSE_position +4.1 % (st), +1.4 % (backstepping), -2.4 % (pid), MSI +0.25 / +0.23 / +0.47 %;
circle +15.5 %, +7.4 %, +13.0 %, MSI +0.30 % each; from run to run they moved by at most 0.03
points (the loop is deterministic; only the timing of the ground station's messages differs).
The flight differs from the offline run in known ways: the vehicle plans
its own references from the mission (rest-to-rest legs, the folds done while hovering at the
corners instead of at the start of the next leg, the circle entered from a hover and its
angular speed ramped up). MSE_attitude is not compared: offline it is dominated by transients
that the mission flight does not have (the circle starts at speed with the attitude of a
hover; the touchdown), so the two differ by one to two orders of magnitude; the
controllers' order (st below classical) is compared instead.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.wire import CONFIG_BY_NAME, EVENT_FOLD_DONE
from gcs_scripts.link.ports import free_port
from gcs_scripts.runs.rundir import open_run

pytestmark = pytest.mark.slow  # every test here runs a vehicle process or flight

SITL_TOLERANCE = {"square": {"mse_position": 0.05, "msi": 0.006},
                  "circle": {"mse_position": 0.165, "msi": 0.004}}
SPEED = "20"


def fly(*args: str, timeout_s: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "fly", *args],
                          capture_output=True, text=True, timeout=timeout_s)


@pytest.fixture(scope="module")
def sitl_flights(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], dict]:
    """The mission flights of the paper's two controllers and the PX4-style PID (each on its
    own spawned vehicle), flown once per module."""
    root = tmp_path_factory.mktemp("fly")
    runs = {}
    for scenario in ("square", "circle"):
        for controller in ("st", "backstepping", "pid"):
            out = root / f"{scenario}-{controller}"
            done = fly(scenario, "--spawn", "--speed", SPEED, "--controller", controller,
                       "--out", str(out), "--no-figures")
            assert done.returncode == 0, done.stderr[-3000:]
            runs[(scenario, controller)] = {"path": out, "run": open_run(out)}
    return runs


def _metrics(run_dir: Path) -> dict:
    import json

    return json.loads((run_dir / "metrics.json").read_text())


@pytest.mark.parametrize("scenario", ["square", "circle"])
@pytest.mark.parametrize("controller", ["st", "backstepping", "pid"])
def test_mission_flight_matches_the_offline_run(sitl_flights, offline_flights, scenario,
                                                controller) -> None:
    flown = _metrics(sitl_flights[(scenario, controller)]["path"])
    offline = offline_flights[(scenario, controller)].metrics
    for key, tolerance in SITL_TOLERANCE[scenario].items():
        assert flown[key] == pytest.approx(offline[key], rel=tolerance), key


@pytest.mark.parametrize("scenario", ["square", "circle"])
def test_st_beats_classical_in_sitl_flights_as_offline(sitl_flights, scenario) -> None:
    st = _metrics(sitl_flights[(scenario, "st")]["path"])
    bs = _metrics(sitl_flights[(scenario, "backstepping")]["path"])
    assert st["mse_position"] < bs["mse_position"]
    assert st["mse_attitude"] < bs["mse_attitude"]


def test_square_flight_passes_through_all_six_configurations(sitl_flights) -> None:
    run = sitl_flights[("square", "st")]["run"]
    done = run.stream("event")
    done = done[done["kind"] == EVENT_FOLD_DONE]
    assert [int(v) for v in done["value"]] == [CONFIG_BY_NAME[c].id
                                               for c in ("Y", "YI", "H", "T", "O")]
    targets = run.stream("reference")["config"]
    seen = [int(c) for i, c in enumerate(targets) if i == 0 or c != targets[i - 1]]
    assert seen == [CONFIG_BY_NAME[c].id for c in ("X", "Y", "YI", "H", "T", "O")]
    sigma = run.stream("state")["sigma"][-1]
    assert np.allclose(sigma, CONFIG_BY_NAME["O"].sigma, atol=0.02)


def test_capture_of_a_flight_is_complete(sitl_flights) -> None:
    for entry in sitl_flights.values():
        manifest = entry["run"].manifest
        assert manifest["lost_total"] == 0
        assert (entry["path"] / "telemetry.tlog").stat().st_size > 10_000
        w0, w1 = manifest["window_us"]
        assert w1 - w0 > 35e6  # the whole scenario is inside (60 s square, 40 s circle)


def test_offboard_flight_flies_the_square(tmp_path: Path) -> None:
    """Setpoints streamed at 20 Hz of simulation time while the vehicle runs at 20x: it flies
    the square through the six configurations and lands.

    The tracking is judged against the vehicle's own reference, the setpoints as they arrived:
    a script that answers late on a loaded machine moves the reference, not the error. Measured:
    MSE_position 0.0049 on a quieter machine, 0.00505 to 0.0051 in three flights at load 10 on 2
    cores (the vehicle itself held only 8x to 15x); three quarters of it are the first 5 s, the
    vehicle on the ground until the setpoint is 0.3 m above it (PX4's rule: its largest error is
    exactly that), a fifth the touchdown. In flight (5 s to 50 s) the error's rms was 0.0219 m
    and its largest 0.0373 m in all three. Bounds: those plus 20 %."""
    from gcs_scripts.report.metrics import tracking

    out = tmp_path / "offboard"
    done = fly("square", "--spawn", "--speed", SPEED, "--offboard", "--out", str(out),
               "--no-figures")
    assert done.returncode == 0, done.stderr[-3000:]
    metrics = _metrics(out)
    assert metrics["mse_position"] < 0.0061 and metrics["max_position_error"] < 0.31, metrics
    run = open_run(out)
    tr = tracking(run)
    error = np.linalg.norm(tr.e_pos, axis=1)
    in_flight = error[(tr.t_s - tr.t_s[0] >= 5.0) & (tr.t_s - tr.t_s[0] < 50.0)]
    rms, largest = float(np.sqrt(np.mean(in_flight**2))), float(in_flight.max())
    assert rms < 0.0263 and largest < 0.0448, (rms, largest)
    events = run.stream("event")
    assert int((events["kind"] == EVENT_FOLD_DONE).sum()) == 5


def test_no_vehicle_is_a_clear_failure(tmp_path: Path) -> None:
    # a free port: nothing sends there (port 9, "discard", is a target of other tests)
    done = fly("square", "--connect", f"udpin:127.0.0.1:{free_port()}", "--timeout", "1",
               "--out", str(tmp_path / "x"), timeout_s=60)
    assert done.returncode == 1
    assert "waiting for the vehicle's heartbeat" in done.stderr
