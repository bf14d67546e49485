"""``morphquad estimator``: the on-board EKF against the truth on the realistic sensor models
(sitl.sensors), offline: at rest and in the square, with GNSS or motion capture."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gcs_scripts.flights.estimator import check_estimator, format_check
from sitl.config import SimConfig


def test_at_rest_on_gnss_converges_and_is_within_the_receivers_error() -> None:
    c = check_estimator("rest", "st", "gnss", SimConfig(), preroll_s=5.0, rest_s=10.0)
    print(format_check(c))
    assert c.converged_s is not None and c.converged_s < 5.0
    # the receiver's error is a 1 m (2 m vertical) Gauss-Markov process: within 3 sigma
    assert np.all(c.rms[0:2] < 3.0) and c.rms[2] < 6.0
    assert np.all(c.rms[3:6] < 0.2) and np.all(np.degrees(c.rms[6:9]) < 2.0)
    assert np.all(c.rejected == 0.0) and np.all(c.ratio_max < 1.0)
    assert np.all(c.nees[1:] < 3.0)  # velocity and attitude: not overconfident


def test_never_converges_without_a_heading_source() -> None:
    c = check_estimator("rest", "st", "gnss", SimConfig(), {"EKF2_MAG_TYPE": 5},
                        preroll_s=2.0, rest_s=0.5)
    assert c.converged_s is None
    assert "converged (pre-arm check passed) never" in format_check(c)


@pytest.mark.slow
@pytest.mark.parametrize("aiding", ["gnss", "vision"])
def test_the_square_is_flown_on_the_estimate(aiding: str) -> None:
    c = check_estimator("square", "st", aiding, SimConfig())
    print(format_check(c))
    assert not c.crashed, c.crash_reason
    assert c.converged_s is not None
    if aiding == "vision":  # millimetre motion capture
        assert np.all(c.rms[0:3] < 0.03) and np.all(c.nees < 3.0)
    else:
        assert np.all(c.rms[0:2] < 3.0) and c.rms[2] < 6.0
    assert np.all(c.rms[3:6] < 0.2) and np.all(np.degrees(c.rms[6:9]) < 2.0)
    assert np.all(c.rejected == 0.0)


@pytest.mark.slow
def test_bad_arguments_are_one_line() -> None:
    for args in (["--duration", "nan"], ["--preroll", "-1"], ["--set", "EKF2_GYR_NOISE=9"]):
        proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "estimator", "rest",
                               *args], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
