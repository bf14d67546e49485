"""``morphquad estimator``: the on-board EKF against the truth on the realistic sensor models
(sitl.sensors), offline: at rest and in the square, with GNSS or motion capture."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gcs_scripts.flights.estimator import check_estimator, format_check
from sitl.config import SimConfig

# Bounds from the configured statistics (sitl/default.toml), for one seed's draws:
# - GNSS position: the receiver's error is a Gauss-Markov process of 1 m (2 m vertical) with a
#   12 s correlation time, longer than the window, so each axis's RMS is about one Gaussian
#   draw: 3 sigma (3 m, 6 m) holds with 99.7 % per axis.
# - Tilt: at rest a horizontal accelerometer bias cannot be told from a tilt, so roll and pitch
#   are off by bias / g for the whole run: turn-on 0.196 m/s^2 and in-run 0.0735 m/s^2 make
#   sigma 0.209 m/s^2, 1.22 deg per axis; 4 sigma is 4.9 deg (99.99 % per axis).
# - Heading: the magnetic heading is taken with the estimated tilt, so a tilt error about the
#   horizontal field's axis becomes a heading error of tan(inclination) = 2.05 (63.97 deg at
#   home) times it: sigma 2.5 deg, 4 sigma 10 deg. The filter, like EKF2's heading fusion,
#   treats the heading as independent of the tilt, so the attitude NEES is not bounded on every
#   draw (seeds 0-9 at rest: 0.13 to 13); velocity's is (below 1 on seeds 0-9).
POS_RMS_MAX = np.array([3.0, 3.0, 6.0])  #: m, 3 sigma of the receiver's error
TILT_RMS_MAX, YAW_RMS_MAX = 5.0, 10.0  #: deg, 4 sigma of the accelerometer bias's share
#: Seed 2 is the largest attitude error of seeds 0-9 (pitch 2.3 deg, yaw 4.2 deg at rest).
SEEDS = (0, 2)


def _within_the_sensors_errors(c) -> None:  # noqa: ANN001 (an EstimatorCheck)
    assert np.all(c.rms[0:3] < POS_RMS_MAX)
    deg = np.degrees(c.rms[6:9])
    assert np.all(deg[0:2] < TILT_RMS_MAX) and deg[2] < YAW_RMS_MAX
    assert np.all(c.rms[3:6] < 0.2)
    assert c.nees[1] < 3.0  # velocity: not overconfident


@pytest.mark.parametrize("seed", SEEDS)
def test_at_rest_on_gnss_converges_and_is_within_the_sensors_errors(seed: int) -> None:
    c = check_estimator("rest", "st", "gnss", SimConfig(seed=seed), preroll_s=5.0, rest_s=10.0)
    print(format_check(c))
    assert c.converged_s is not None and c.converged_s < 5.0
    _within_the_sensors_errors(c)
    assert np.all(c.rejected == 0.0) and np.all(c.ratio_max < 1.0)


def test_never_converges_without_a_heading_source() -> None:
    c = check_estimator("rest", "st", "gnss", SimConfig(), {"EKF2_MAG_TYPE": 5},
                        preroll_s=2.0, rest_s=0.5)
    assert c.converged_s is None
    assert "converged (pre-arm check passed) never" in format_check(c)


@pytest.mark.slow
@pytest.mark.parametrize("aiding, seed", [("gnss", 0), ("gnss", 2), ("vision", 0)])
def test_the_square_is_flown_on_the_estimate(aiding: str, seed: int) -> None:
    c = check_estimator("square", "st", aiding, SimConfig(seed=seed))
    print(format_check(c))
    assert not c.crashed, c.crash_reason
    assert c.converged_s is not None
    if aiding == "vision":  # millimetre motion capture
        assert np.all(c.rms[0:3] < 0.03) and np.all(c.nees < 3.0)
        assert np.all(c.rms[3:6] < 0.2) and np.all(np.degrees(c.rms[6:9]) < TILT_RMS_MAX)
    else:  # the square is too gentle to tell the accelerometer bias from a tilt: as at rest
        _within_the_sensors_errors(c)
    assert np.all(c.rejected == 0.0)


def test_seeds_prints_each_seeds_line_and_the_median_and_maximum_over_them(capsys) -> None:  # noqa: ANN001
    from gcs_scripts.cli import main

    assert main(["estimator", "rest", "--seed", "3", "--seeds", "2", "--preroll", "4",
                 "--duration", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    lines = {int(line.split()[1]): line for line in out if line.startswith("seed ")}
    assert sorted(lines) == [3, 4] and "over 2 seeds (3..4)" in out[2]
    x = [float(lines[s].split("pos ")[1].split(",")[0]) for s in (3, 4)]
    assert x[0] != x[1]  # new draws
    row = next(line for line in out if line.startswith("RMS position")).split()
    # two seeds: the median is their mean, the maximum the larger
    assert float(row[2]) == pytest.approx(sum(x) / 2, abs=1e-3)
    assert float(row[5]) == pytest.approx(max(x), abs=1e-3)


@pytest.mark.slow
def test_bad_arguments_are_one_line() -> None:
    for args in (["--duration", "nan"], ["--preroll", "-1"], ["--set", "EKF2_GYR_NOISE=9"],
                 ["--seeds", "0"]):
        proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "estimator", "rest",
                               *args], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
