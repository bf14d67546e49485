"""The disturbance-observer controller (dob, autopilot/controllers/observer.py): its observer
finds d1/d2 to within a stated bound in a stated time, on a synthetic signal through the
observer's own compiled functions and in the paper world's flights; it flies the paper's
square and circle better than classical backstepping and st (docs/observer.md)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot import wire
from autopilot.airframe import GRAVITY, K_DF_X, K_DF_Z, Airframe
from autopilot.controllers import GAIN_PRESETS, gain_preset, make_controller
from autopilot.controllers.kernel import C_DIAG, C_INT, CHANNELS
from autopilot.controllers.observer import O_L, observer_correct, observer_predict
from autopilot.onboard import MD_J, MD_LEN, OUT_LEN
from autopilot.params import ParamTable
from autopilot.vehicle import onboard_specs
from gcs_scripts.runs.rundir import stream_path
from sitl.config import Disturbance, SimConfig
from sitl.scenarios import SQUARE

#: The paper's disturbances (model-spec §8): d1 = 0.5 m/s^2, d2 = 0.01 rad/s^2, per channel
#: x, y, z, roll, pitch, yaw, and the sine's frequency.
AMPLITUDE = np.array([0.5, 0.5, 0.5, 0.01, 0.01, 0.01])
OMEGA = 0.5
#: The bound: within 2 % of the amplitude from 0.5 s on (the observer's floor at a 1 ms step
#: is about 2 K0 L dt = 1.2 % with L = 4 x the sine's largest rate, docs/observer.md).
SHARE, AFTER_S = 0.02, 0.5


def _disturbance(kind: str, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d(t) per channel (rows: times) and the velocity it makes from rest, v = int d."""
    t = t[:, None]
    if kind == "sine":
        return AMPLITUDE * np.sin(OMEGA * t), AMPLITUDE * (1.0 - np.cos(OMEGA * t)) / OMEGA
    return AMPLITUDE * np.ones_like(t), AMPLITUDE * t


@pytest.mark.parametrize("kind", ["sine", "constant"])
def test_the_observer_finds_a_synthetic_disturbance_within_two_percent_in_half_a_second(
        kind: str) -> None:
    """v' = d(t) with nothing else acting (no thrust, no drag, no gravity, level attitude):
    the observer's correction and prediction, the compiled functions the controller runs,
    fed the exact velocities at 1 kHz for 20 s, with L = 4 x the sine's largest rate."""
    af = Airframe().packed()
    af[K_DF_X:K_DF_Z + 1] = 0.0
    af[GRAVITY] = 0.0
    blk = make_controller("dob", ParamTable(onboard_specs()), af).block
    blk[O_L:O_L + 6] = 4.0 * AMPLITUDE * OMEGA
    model, out = np.zeros(MD_LEN), np.zeros(OUT_LEN)
    model[MD_J:MD_J + 9] = np.eye(3).ravel()  # U = M omega^2 = 0: no control acts
    dt, n = 1e-3, 20_000
    t = np.arange(n) * dt
    d, v = _disturbance(kind, t)
    x = np.zeros(24)
    estimate = np.empty((n, 6))
    for i in range(n):
        x[3:6], x[9:12] = v[i, :3], v[i, 3:]  # level: the Euler rates are the body rates
        observer_correct(dt, x, blk, False)
        observer_predict(dt, x, af, model, out, blk)
        estimate[i] = blk[C_INT:C_DIAG]
    error = np.abs(estimate - d)[t >= AFTER_S].max(axis=0)
    assert np.all(error <= SHARE * AMPLITUDE), error / AMPLITUDE
    if kind == "constant":  # it starts from nothing: the half second is a real transient
        assert np.all(np.abs(estimate[100] - d[100]) > 0.3 * AMPLITUDE)


def _airborne_error(flight, kind: str) -> np.ndarray:
    """|d1 estimate - d1| per translational channel, from 0.5 s after take-off until the
    landing's ground contact (where the observer restarts)."""
    est = np.fromfile(stream_path(flight.path, "estimate"), dtype=wire.RECORDS["estimate"])
    state = np.fromfile(stream_path(flight.path, "state"), dtype=wire.RECORDS["state"])
    z = state["pos"][1:, 2]  # the state after each control step
    airborne = np.flatnonzero(z > 0.01)
    t = est["t_us"] * 1e-6
    take_off = t[airborne[0]]
    window = (t >= take_off + AFTER_S) & (np.arange(t.size) < airborne[-1] - 1000)
    d, _ = _disturbance(kind, t)
    return np.abs(est["integral"][:, :3] - d[:, :3])[window].max(axis=0)


@pytest.mark.parametrize("scenario", ["square", "circle"])
def test_in_the_paper_world_the_observer_finds_the_sine_d1_within_two_percent(
        offline_flights, scenario: str) -> None:
    """The translational lumped disturbance of the paper world is d1 itself (the plant's
    translation is the controller's model), so the estimate is checked against it."""
    error = _airborne_error(offline_flights[scenario, "dob"], "sine")
    assert np.all(error <= SHARE * AMPLITUDE[:3]), error


def test_in_the_paper_world_the_observer_finds_a_constant_d1_within_two_percent(
        offline_flyer, tmp_path) -> None:
    """The square's first leg (10 s, X configuration) under d1 = 0.5 m/s^2 constant."""
    config = SimConfig(d1=Disturbance(kind="constant"),
                       d2=Disturbance(kind="constant", amplitude=(0.01, 0.01, 0.01)))
    flight = offline_flyer("square", "dob", tmp_path / "constant", config=config,
                           scenario=replace(SQUARE, segments=SQUARE.segments[:1]))
    assert not flight.result.crashed
    error = _airborne_error(flight, "constant")
    assert np.all(error <= SHARE * AMPLITUDE[:3]), error


@pytest.mark.parametrize("scenario", ["square", "circle"])
def test_dob_tracks_the_paper_flights_better_than_classical_and_st(offline_flights,
                                                                   scenario: str) -> None:
    dob = offline_flights[scenario, "dob"].metrics
    assert not offline_flights[scenario, "dob"].result.crashed
    for other in ("backstepping", "st"):
        assert dob["mse_position"] < offline_flights[scenario, other].metrics["mse_position"]
    assert dob["mse_attitude"] < offline_flights[scenario, "backstepping"].metrics[
        "mse_attitude"]
    assert math.isfinite(dob["msi"])


def test_dob_is_classical_backstepping_plus_the_observer_in_both_presets() -> None:
    """Its c is the classical controller's in the paper and the robust preset alike, so that
    the comparison of the two is the observer's worth."""
    defaults = {s.name: s.default for s in onboard_specs()}
    for preset in GAIN_PRESETS:
        g = {**defaults, **gain_preset(preset)}  # a preset lists the parameters it touches
        for ch in CHANNELS:
            assert g[f"DOB_C_{ch}"] == g[f"BS_C_{ch}"], (preset, ch)
    assert gain_preset("robust")["DOB_L_X"] < gain_preset("paper")["DOB_L_X"]
