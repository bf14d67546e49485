"""Model mismatch: the plant's true airframe and the autopilot's believed one, from --params."""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from autopilot.airframe import Airframe, frame_at, total_mass
from autopilot.wire import CONFIG_BY_NAME, CONFIGURATIONS
from sitl.build import mavlink_vehicle, scenario_vehicle
from sitl.config import SimConfig, config_from_dict, load_config
from sitl.mismatch import Mismatch
from sitl.scenarios import SQUARE

NOMINAL = Airframe()


def _load(tmp_path: Path, text: str) -> SimConfig:
    path = tmp_path / "world.toml"
    path.write_text(text)
    return load_config(path)


def test_paper_world_autopilot_believes_the_truth() -> None:
    cfg = SimConfig()
    assert cfg.believed is None and cfg.believed_airframe == cfg.airframe == NOMINAL
    vehicle = scenario_vehicle(SQUARE, config=cfg)
    assert np.array_equal(vehicle.plant.af, vehicle.autopilot._af)


def test_mismatch_reaches_the_plant_and_not_the_autopilot(tmp_path: Path) -> None:
    cfg = _load(tmp_path, "[mismatch]\nmass = 0.2\nthrust = -0.1\n")
    assert cfg.believed_airframe == NOMINAL
    assert cfg.airframe.mass == pytest.approx(1.2 * NOMINAL.mass, rel=1e-12)
    assert cfg.airframe.b == pytest.approx(0.9 * NOMINAL.b, rel=1e-12)
    for vehicle in (scenario_vehicle(SQUARE, config=cfg), mavlink_vehicle(cfg)):
        assert total_mass(vehicle.plant.af) == pytest.approx(1.2 * NOMINAL.mass, rel=1e-12)
        assert vehicle.autopilot.airframe == NOMINAL
        assert np.array_equal(vehicle.autopilot._af, NOMINAL.packed())


def test_believed_reaches_the_autopilot_and_not_the_plant(tmp_path: Path) -> None:
    cfg = _load(tmp_path, "[believed]\nm_body = 0.45\n")
    vehicle = scenario_vehicle(SQUARE, config=cfg)
    assert vehicle.autopilot.airframe == NOMINAL.replace(m_body=0.45)
    assert np.array_equal(vehicle.plant.af, NOMINAL.packed())


def test_an_airframe_edit_reaches_both(tmp_path: Path) -> None:
    """Today's silent plant-only edit is gone: [airframe] is the vehicle, known to both."""
    cfg = _load(tmp_path, "[airframe]\nm_body = 0.6\n")
    vehicle = mavlink_vehicle(cfg)
    assert vehicle.autopilot.airframe.m_body == 0.6 == cfg.airframe.m_body
    assert np.array_equal(vehicle.plant.af, vehicle.autopilot._af)


def test_an_airframe_edit_with_a_mismatch_moves_both(tmp_path: Path) -> None:
    cfg = _load(tmp_path, "[airframe]\nd = 0.25\n[mismatch]\nmass = 0.1\n")
    assert cfg.believed_airframe == NOMINAL.replace(d=0.25)
    assert cfg.airframe.d == 0.25
    assert cfg.airframe.mass == pytest.approx(1.1 * NOMINAL.mass, rel=1e-12)


@pytest.mark.parametrize("name", ["Y", "YI", "T"])
def test_extra_mass_is_payload_in_the_body_its_effect_from_the_airframe_model(name: str) -> None:
    """The payload sits at the structure's origin: it adds no moment, so the CoG moves towards
    the body by the mass ratio; in X (symmetric) it adds only the body box's inertia."""
    sigma = CONFIG_BY_NAME[name].sigma
    truth = Mismatch(mass=0.2).true_airframe(NOMINAL)
    cog_b, J_b, _ = frame_at(sigma, NOMINAL)
    cog_t, J_t, _ = frame_at(sigma, truth)
    assert np.linalg.norm(cog_b[:2]) > 1e-3  # an asymmetric configuration
    np.testing.assert_allclose(cog_t, cog_b / 1.2, rtol=1e-12, atol=1e-15)
    assert not np.allclose(J_t, J_b)
    _, J_bx, _ = frame_at(CONFIG_BY_NAME["X"].sigma, NOMINAL)
    _, J_tx, _ = frame_at(CONFIG_BY_NAME["X"].sigma, truth)
    dm, a, h = 0.2 * NOMINAL.mass, NOMINAL.a, NOMINAL.h_body
    np.testing.assert_allclose(np.diag(J_tx - J_bx),
                               dm / 12.0 * np.array([a * a + h * h, a * a + h * h, 2 * a * a]),
                               rtol=1e-9)


@pytest.mark.parametrize("cfg", CONFIGURATIONS, ids=lambda c: c.name)
def test_cog_and_inertia_errors_hold_in_every_configuration(cfg) -> None:  # noqa: ANN001
    sigma = cfg.sigma
    cog_b, J_b, M_b = frame_at(sigma, NOMINAL)
    cog_c, _, _ = frame_at(sigma, Mismatch(cog=(0.01, -0.02)).true_airframe(NOMINAL))
    np.testing.assert_allclose(cog_c - cog_b, [0.01, -0.02, 0.0], atol=1e-12)
    cog_j, J_j, _ = frame_at(sigma, Mismatch(inertia=0.15).true_airframe(NOMINAL))
    np.testing.assert_allclose(cog_j, cog_b, atol=1e-15)
    np.testing.assert_allclose(J_j, 1.15 * J_b, rtol=1e-12, atol=1e-15)
    _, _, M_t = frame_at(sigma, Mismatch(thrust=0.1).true_airframe(NOMINAL))
    np.testing.assert_allclose(M_t[:3], 1.1 * M_b[:3], rtol=1e-12)
    np.testing.assert_array_equal(M_t[3], M_b[3])  # the yaw drag is not the thrust


def test_no_mismatch_is_the_believed_airframe_itself() -> None:
    assert Mismatch().exact and Mismatch().true_airframe(NOMINAL) is NOMINAL
    assert config_from_dict({"mismatch": {"mass": 0.0}}).airframe == NOMINAL


@pytest.mark.parametrize("toml, words", [
    ("[mismatch]\nmass = 2.0\n", "mismatch.mass = 2 is outside its physical range"),
    ("[mismatch]\nmass = nan\n", "mismatch.mass must be a finite number"),
    ("[mismatch]\ninertia = -0.9\n", "mismatch.inertia"),
    ("[mismatch]\ncog = [0.01]\n", "two components"),
    ("[mismatch]\ncog = [0.2, 0.0]\n", "mismatch.cog = 0.2 is outside"),
    ("[mismatch]\nthrust = true\n", "mismatch.thrust must be a finite number"),
    ("[mismatch]\nmasss = 0.1\n", "unknown key(s) masss in [mismatch]"),
    ("[believed]\nm_body = 90.0\n", "[believed] airframe.m_body = 90"),
    ("[believed]\nmass = 1.0\n", "unknown key(s) mass in [believed]"),
    ("[believed]\nb = 3e-5\n[mismatch]\nmass = 0.1\n", "use one of them"),
    ("[airframe]\nm_body = 0.1\n[mismatch]\nmass = -0.4\n", "impossible vehicle"),
])
def test_nonsense_is_refused_in_one_line(tmp_path: Path, toml: str, words: str) -> None:
    with pytest.raises(ValueError) as err:
        _load(tmp_path, toml)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_the_shorthand_is_recorded_for_the_run() -> None:
    cfg = config_from_dict({"mismatch": {"mass": 0.2, "cog": [0.01, 0.0]}})
    data = cfg.to_dict()
    assert data["mismatch"]["mass"] == 0.2 and data["believed"] == asdict(NOMINAL)
    assert math.isclose(data["airframe"]["m_body"], NOMINAL.m_body + 0.2 * NOMINAL.mass)
