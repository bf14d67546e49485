"""The wind (sitl.wind): the Dryden turbulence's spectrum against MIL-F-8785C's form, the mean
wind's direction convention (ArduPilot's: where it comes from), the 1-cosine gusts, seeding,
and the plant feeling it through its drag."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import welch

from sitl.config import Disturbance, Initial, SimConfig, Wind, config_from_dict
from sitl.plant import EXT_WIND, Plant
from sitl.wind import PERIOD_US, RATE_HZ, WindModel, dryden_psd, dryden_scales


def _series(wind: Wind, seconds: float, seed: int = 0) -> np.ndarray:
    """The wind model's samples (ENU) over ``seconds`` at its own rate."""
    model = WindModel(wind, seed)
    out = np.zeros(4)
    samples = np.zeros((int(seconds * RATE_HZ), 3))
    for k in range(len(samples)):
        model.update(k * PERIOD_US, out)
        samples[k] = out[0:3]
    return samples


@pytest.mark.slow  # 360 000 samples of the model: ~5-10 s
def test_dryden_psd_matches_the_mil_f_8785c_form() -> None:
    """One hour at 100 Hz (seed 0) of turbulence sigma_w = 1 m/s at 10 m in a 20 m/s wind
    from the north (u = south, v = east, w = up): Welch's PSD (Hann, 164 s segments, ~44 of
    them) averaged in 8 log-spaced bands from 0.04 to 10 Hz is the Dryden form within 15 % in
    every band, for each component, with the low-altitude model's scale lengths and
    intensities (67 m / 10 m, 1.89 / 1 m/s); each variance is sigma^2 within 10 %. Seeds 0
    and 1 stay within 8 %; below 0.04 Hz a band holds too few bins to judge, above 10 Hz the
    100 Hz sampling's aliasing adds ~7 %."""
    wind = Wind(speed=20.0, direction=0.0, turbulence=1.0, turbulence_height=10.0)
    samples = _series(wind, 3600.0)
    turb = samples - np.array([0.0, -20.0, 0.0])
    sigma_uv, sigma_w, l_uv, l_w = dryden_scales(1.0, 10.0)
    assert (sigma_uv, l_uv, l_w) == pytest.approx((1.888, 67.4, 10.0), rel=2e-3)
    components = {"u": (-turb[:, 1], sigma_uv, l_uv), "v": (turb[:, 0], sigma_uv, l_uv),
                  "w": (turb[:, 2], sigma_w, l_w)}
    edges = np.geomspace(0.04, 10.0, 9)
    for kind, (x, sigma, length) in components.items():
        f, pxx = welch(x, fs=RATE_HZ, nperseg=16384)
        theory = 2.0 * math.pi * dryden_psd(kind, sigma, length, 20.0, 2.0 * math.pi * f)
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            band = (f >= lo) & (f < hi)
            ratio = pxx[band].mean() / theory[band].mean()
            assert abs(ratio - 1.0) < 0.15, (kind, lo, hi, ratio)
        assert np.var(x) == pytest.approx(sigma**2, rel=0.10), kind


def test_turbulence_is_seeded() -> None:
    wind = Wind(speed=5.0, turbulence=1.0, gust=3.0, gust_interval=2.0)
    a, b = _series(wind, 20.0, seed=1), _series(wind, 20.0, seed=1)
    assert np.array_equal(a, b)
    assert not np.allclose(a, _series(wind, 20.0, seed=2), atol=0.05)


@pytest.mark.parametrize(("direction", "climb", "expected"), [
    (0.0, 0.0, (0.0, -5.0, 0.0)),  # from the north: towards the south
    (90.0, 0.0, (-5.0, 0.0, 0.0)),  # from the east: towards the west
    (180.0, 0.0, (0.0, 5.0, 0.0)),
    (0.0, 90.0, (0.0, 0.0, 5.0)),  # a pure updraft
])
def test_mean_wind_comes_from_its_direction(direction: float, climb: float,
                                            expected: tuple) -> None:
    samples = _series(Wind(speed=5.0, direction=direction, direction_z=climb), 0.05)
    assert samples == pytest.approx(np.broadcast_to(expected, samples.shape), abs=1e-12)


def test_gusts_are_one_minus_cosine_along_the_wind() -> None:
    """Gusts of 4 m/s over 2 s in still air from the west: each one rises as (A/2)(1 - cos)
    to 4 m/s at its middle and is gone at its end; they come at the seeded mean interval."""
    samples = _series(Wind(direction=270.0, gust=4.0, gust_duration=2.0,
                           gust_interval=5.0), 600.0)
    east = samples[:, 0]
    assert np.all(samples[:, 1:] == pytest.approx(0.0, abs=1e-12))
    assert east.min() == 0.0 and east.max() == pytest.approx(4.0, abs=1e-3)
    starts = np.flatnonzero((east[1:] > 0.0) & (east[:-1] == 0.0)) + 1
    assert 600.0 / (5.0 + 2.0) * 0.6 < len(starts) < 600.0 / (5.0 + 2.0) * 1.4
    k = starts[1]  # the first sample of the second gust: its phase gives the start t0
    t0 = k / RATE_HZ - math.acos(1.0 - east[k] / 2.0) / math.pi
    t = np.arange(k - 1, k + 201) / RATE_HZ
    inside = (t >= t0) & (t <= t0 + 2.0)
    shape = np.where(inside, 2.0 * (1.0 - np.cos(2.0 * math.pi * (t - t0) / 2.0)), 0.0)
    assert east[k - 1:k + 201] == pytest.approx(shape, abs=1e-9)


def test_the_plant_drifts_downwind_and_the_paper_world_is_still_air() -> None:
    """A 10 m/s wind from the south pushes a hovering vehicle north at K_df 10 / m; the
    default world has no wind at all (never sampled)."""
    off = Disturbance(kind="off")
    cfg = SimConfig(d1=off, d2=off, initial=Initial(position=(0.0, 0.0, 10.0)),
                    wind=Wind(speed=10.0, direction=180.0))
    plant = Plant(cfg)
    hover = np.concatenate([plant.state[12:16], np.zeros(4)])
    for k in range(100):
        plant.step(k * 1000, 1000, hover)
    assert plant.ext[EXT_WIND:EXT_WIND + 3] == pytest.approx([0.0, 10.0, 0.0], abs=1e-12)
    assert plant.state[4] / 0.1 == pytest.approx(cfg.airframe.k_df_y * 10.0 / cfg.airframe.mass,
                                                 rel=1e-3)
    still = Plant()
    assert not still.wind.active
    assert np.array_equal(still.ext[EXT_WIND:EXT_WIND + 3], np.zeros(3))


@pytest.mark.parametrize(("values", "words"), [
    ({"speed": -1.0}, ["wind.speed", "-1"]),
    ({"speed": 80.0}, ["wind.speed", "80"]),
    ({"direction_z": 120.0}, ["wind.direction_z"]),
    ({"turbulence_height": 0.0}, ["wind.turbulence_height"]),
    ({"gust_duration": 0.0}, ["wind.gust_duration"]),
    ({"turbulence": float("nan")}, ["wind.turbulence", "finite"]),
    ({"gusty": 1.0}, ["gusty", "[wind]"]),
])
def test_bad_wind_values_are_refused_with_the_key(values: dict, words: list[str]) -> None:
    with pytest.raises(ValueError) as info:
        config_from_dict({"wind": values})
    assert all(w in str(info.value) for w in words), str(info.value)
