"""Gain presets (``--gains paper|robust``): named sets of the controllers' parameter values.

``paper`` is every parameter's default (Table 4); ``robust`` is what each controller declares
for it (docs/gains.md). One switch selects a preset for sim, sitl, fly and campaigns and the
``gains`` key of a --params file; --set and PARAM_SET change single values over it.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from autopilot.controllers import (
    GAIN_PRESETS,
    Controller,
    check_gains,
    controllers,
    gain_preset,
    register,
)
from autopilot.controllers.kernel import SHARED_SPECS
from autopilot.params import ParamSpec, ParamTable
from autopilot.vehicle import onboard_specs
from gcs_scripts.campaign.spec import SpecError, parse_spec
from gcs_scripts.cli import main
from sitl.build import mavlink_vehicle, scenario_vehicle
from sitl.config import SimConfig, config_from_dict, load_config
from sitl.scenarios import SQUARE

DEFAULTS = {s.name: s.default for s in onboard_specs()}


def test_paper_is_every_default_and_robust_what_the_controllers_declare() -> None:
    assert GAIN_PRESETS == ("paper", "robust")
    paper, robust = gain_preset("paper"), gain_preset("robust")
    assert set(paper) == set(robust)  # one preset replaces all of another
    assert paper == {name: DEFAULTS[name] for name in paper}
    declared = {p: v for cls in controllers() for p, v in cls.presets.get("robust", {}).items()}
    assert robust == {**paper, **declared} and declared
    assert any(robust[name] != paper[name] for name in robust)
    specs = {s.name: s for s in onboard_specs()}
    assert all(specs[name].check(value) is None for name, value in robust.items())


def test_the_kernel_controllers_share_kappa_and_c_is_st_lambda1_in_both_presets() -> None:
    for preset in GAIN_PRESETS:
        g = gain_preset(preset)
        for ch in ("RLL", "PIT", "YAW"):
            assert g[f"BS_C_{ch}"] == g[f"ST_LAM1_{ch}"]


def test_a_vehicle_flies_its_configs_preset_and_the_given_parameters_over_it() -> None:
    robust = gain_preset("robust")
    vehicle = scenario_vehicle(SQUARE, "st", SimConfig(gains="robust"), {"ST_LAM2_Z": 0.5})
    table = vehicle.autopilot.params
    assert table["ST_LAM2_Z"] == 0.5
    assert all(table[n] == v for n, v in robust.items() if n != "ST_LAM2_Z")
    assert vehicle.autopilot.controller.gains[1, 3] == robust["ST_LAM1_RLL"]  # G_LAM1, roll
    paper = scenario_vehicle(SQUARE, "st", SimConfig()).autopilot.params
    assert dict(paper.items()) == dict(ParamTable(onboard_specs()).items())


def test_a_mavlink_vehicle_takes_the_preset_and_param_set_still_changes_one_gain() -> None:
    table = mavlink_vehicle(SimConfig(gains="robust")).autopilot.params
    assert table["CTL_KAP_RLL"] == gain_preset("robust")["CTL_KAP_RLL"] != DEFAULTS["CTL_KAP_RLL"]
    assert table.set("CTL_KAP_RLL", 2.0) is None and table["CTL_KAP_RLL"] == 2.0
    assert table.set("CTL_KAP_RLL", math.nan) is not None and table["CTL_KAP_RLL"] == 2.0


def test_the_gains_key_of_a_params_file_and_its_refusal(tmp_path: Path) -> None:
    path = tmp_path / "world.toml"
    path.write_text('world = "realistic"\ngains = "robust"\n')
    cfg = load_config(path)
    assert cfg.gains == "robust" and cfg.world == "realistic"
    assert config_from_dict({"seed": 3, "gains": "robust"}).gains == "robust"
    assert load_config(None).gains == "paper"
    with pytest.raises(ValueError, match=r"gains 'fast' unknown \(choose from paper, robust\)"):
        config_from_dict({"gains": "fast"})
    with pytest.raises(ValueError, match="unknown"):
        check_gains("Robust")


def test_sim_refuses_an_unknown_preset_with_one_line(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["sim", "square", "--gains", "fast"])
    assert exc.value.code == 2
    assert "invalid choice: 'fast'" in capsys.readouterr().err


def test_campaigns_name_a_preset_for_all_or_per_controller() -> None:
    robust = gain_preset("robust")
    spec = parse_spec({"controllers": ["st", "stiff"], "gains": "robust",
                       "presets": {"stiff": {"controller": "backstepping", "gains": "paper",
                                             "BS_C_RLL": 8.0}}})
    st, stiff = spec.cases
    assert st.params == robust
    assert stiff.params == {**gain_preset("paper"), "BS_C_RLL": 8.0}
    with pytest.raises(SpecError, match="presets.stiff.gains: gains 'x' unknown"):
        parse_spec({"controllers": ["stiff"],
                    "presets": {"stiff": {"controller": "st", "gains": "x"}}})


def _plugin(name: str, presets: dict, params: tuple = ()) -> type[Controller]:
    body = {"name": name, "params": params, "presets": presets, "reset": lambda self: None,
            "compute": lambda self, *a: None, "__module__": __name__}
    return type(f"P_{name}", (Controller,), body)


@pytest.mark.parametrize(("presets", "params", "message"), [
    ({"fast": {}}, (), "preset 'fast' is not one of robust"),
    ({"paper": {}}, (), "paper is the parameters' defaults"),
    ({"robust": {"ST_LAM1_X": 4.0}}, (), "sets ST_LAM1_X, not one of its parameters"),
    ({"robust": {"P_GAIN": -1.0}}, (ParamSpec("P_GAIN", 1.0, 0.0, 5.0, "", "a gain"),),
     "outside"),
    ({"robust": {"CTL_KAP_RLL": 9.0}}, SHARED_SPECS, "sets it to 4"),
])
def test_a_controller_with_a_bad_preset_is_refused_saying_why(presets, params, message) -> None:
    with pytest.raises(ValueError, match=message):
        register(_plugin("presetbad", presets, params))


def test_sitl_and_sim_take_the_preset_from_the_command_line_over_the_file(
        tmp_path: Path) -> None:
    import argparse

    from gcs_scripts.flights import sim
    from sitl import process

    path = tmp_path / "world.toml"
    path.write_text('gains = "robust"\n')
    parser = argparse.ArgumentParser()
    process.add_arguments(parser)
    by_file = process._Options(parser.parse_args(["--params", str(path)]))
    by_flag = process._Options(parser.parse_args(["--params", str(path), "--gains", "paper"]))
    assert (by_file.config.gains, by_flag.config.gains) == ("robust", "paper")
    assert process._Options(parser.parse_args([])).config.gains == "robust"  # realistic's
    assert process._Options(parser.parse_args(["--world", "paper"])).config.gains == "paper"
    parser = argparse.ArgumentParser()
    sim.add_arguments(parser)
    assert parser.parse_args(["square", "--gains", "robust"]).gains == "robust"
