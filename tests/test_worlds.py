"""The two worlds: --world / the ``world`` key select a preset, a --params file overrides it, and
a realistic flight that crashes is a table row with its time and cause."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import pytest

from autopilot.controllers import gain_preset
from autopilot.controllers.base import PAPER_GAINS, ROBUST_GAINS
from gcs_scripts.flights import sim
from gcs_scripts.report import tables
from sitl.config import SimConfig, load_config
from sitl.mismatch import Mismatch
from sitl.worlds import PAPER, PRESETS, REALISTIC, WORLDS


def _file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "world.toml"
    path.write_text(text)
    return path


def test_the_paper_world_is_the_embedded_defaults() -> None:
    assert load_config(None) == load_config(None, PAPER) == SimConfig()
    assert SimConfig().world == PAPER and WORLDS == (PAPER, REALISTIC)


def test_the_realistic_world_turns_its_parts_on() -> None:
    cfg = load_config(None, REALISTIC)
    assert cfg.world == REALISTIC
    assert cfg.actuators.motor_tau == PRESETS[REALISTIC]["actuators"]["motor_tau"] > 0
    assert cfg.fidelity.inertia_rate and cfg.fidelity.arm_momentum and cfg.fidelity.rotor_reaction
    assert not cfg.mismatch.exact and cfg.believed_airframe == SimConfig().airframe
    assert cfg.airframe.mass > cfg.believed_airframe.mass
    assert cfg.actuators.motor_tau_down > cfg.actuators.motor_tau > 0
    assert cfg.actuators.esc_rate > 0 and cfg.actuators.esc_steps > 0
    assert cfg.actuators.voltage_limit
    assert cfg.wind.speed > 0 and cfg.wind.turbulence > 0
    assert all(getattr(cfg.sensors, n).enabled for n in ("imu", "baro", "mag", "gps", "arms"))
    assert not cfg.sensors.vision.enabled and cfg.estimator == "ekf"
    assert cfg != SimConfig()


def test_the_files_world_key_selects_and_the_command_line_wins(tmp_path: Path) -> None:
    path = _file(tmp_path, 'world = "realistic"\n')
    assert load_config(path) == load_config(None, REALISTIC)
    assert load_config(path, PAPER) == SimConfig()


def test_a_params_file_overrides_the_preset_key_by_key(tmp_path: Path) -> None:
    path = _file(tmp_path, "[actuators]\nmotor_tau = 0.02\n[fidelity]\nrotor_reaction = false\n")
    cfg = load_config(path, REALISTIC)
    assert cfg.actuators.motor_tau == 0.02 and not cfg.fidelity.rotor_reaction
    assert cfg.actuators.motor_tau_down == PRESETS[REALISTIC]["actuators"]["motor_tau_down"]
    assert cfg.fidelity.inertia_rate and not cfg.mismatch.exact  # the rest of the preset stays
    assert cfg.world == REALISTIC


def test_a_files_believed_replaces_the_presets_mismatch(tmp_path: Path) -> None:
    cfg = load_config(_file(tmp_path, "[believed]\nm_body = 0.5\n"), REALISTIC)
    assert cfg.mismatch == Mismatch() and cfg.airframe == SimConfig().airframe
    assert cfg.believed_airframe.m_body == 0.5


def test_each_part_is_selectable_on_its_own_in_the_paper_world(tmp_path: Path) -> None:
    cfg = load_config(_file(tmp_path, "[actuators]\nmotor_tau = 0.03\n"))
    assert cfg.world == PAPER and cfg.actuators.motor_tau == 0.03
    assert cfg.fidelity == SimConfig().fidelity and cfg.mismatch.exact


@pytest.mark.parametrize("text", ['world = "mars"\n', "world = 3\n"])
def test_an_unknown_world_is_refused_naming_the_choices(tmp_path: Path, text: str) -> None:
    with pytest.raises(ValueError, match="unknown \\(choose from paper, realistic\\)"):
        load_config(_file(tmp_path, text))


def test_sim_refuses_both_worlds_for_one_run(capsys, tmp_path: Path) -> None:  # noqa: ANN001
    parser = argparse.ArgumentParser()
    sim.add_arguments(parser)
    args = parser.parse_args(["square", "--world", "both", "--out", str(tmp_path / "r")])
    assert sim.run(args) == 2
    err = capsys.readouterr().err
    assert "--world both flies compare only" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_a_crashed_realistic_flight_is_a_row_with_its_time_and_cause(tmp_path: Path) -> None:
    """st with the paper's gains on the square in the realistic world crashes (its roll and
    pitch loops do not stand the rotor lag, docs/gains.md): its
    row says when and why, with no metrics of the partial flight, and the other rows keep
    theirs."""
    result, metrics = sim.fly_to_directory("square", "st", tmp_path / "st",
                                           replace(load_config(None, REALISTIC),
                                                   gains=PAPER_GAINS), {}, figures=False,
                                           ulog=False)
    assert result.crashed and result.crash_reason
    flown = {"mse_position": 0.1, "mse_attitude": 0.01, "msi": 116.0}
    sources = {"offline": {"square": {"st": sim.table_metrics(result, metrics),
                                      "backstepping": flown}}}
    data = tables.comparison_data(sources, paper=False, world=REALISTIC)
    st_row, bs_row = data["scenarios"][0]["rows"]
    assert st_row[tables.CRASH_KEY] == f"at {result.sim_s:.1f} s: {result.crash_reason}"
    assert st_row["mse_position"] is None and st_row["msi"] is None
    assert bs_row[tables.CRASH_KEY] is None and bs_row["mse_position"] == 0.1
    assert bs_row[tables.RATIO_KEY] is None  # no ratio to a crashed reference
    text = tables.format_text(sources, paper=False, world=REALISTIC)
    assert "square, realistic world" in text and "paper" not in text
    st_line = next(line for line in text.splitlines() if line.split()[:2] == ["offline", "st"])
    assert f"CRASHED at {result.sim_s:.1f} s: {result.crash_reason}" in st_line
    assert "flown to the end" in next(line for line in text.splitlines() if "backstepping" in line)
    assert "CRASHED at" in tables.format_markdown(sources, paper=False, world=REALISTIC)


def test_paper_tables_without_a_crash_keep_their_layout() -> None:
    sources = {"offline": {"square": {"st": {"mse_position": 0.001, "mse_attitude": 0.002,
                                             "msi": 116.0}}}}
    text = tables.format_text(sources)
    assert text.startswith("square (paper Table 5)") and "flight" not in text


def test_sitl_takes_the_world_from_its_command_line_over_the_file(tmp_path: Path) -> None:
    from sitl import process

    parser = argparse.ArgumentParser()
    process.add_arguments(parser)
    path = str(_file(tmp_path, 'world = "realistic"\n[actuators]\nmotor_tau = 0.02\n'))
    by_file = process._Options(parser.parse_args(["--params", path]))
    by_flag = process._Options(parser.parse_args(["--params", path, "--world", "paper"]))
    default = process._Options(parser.parse_args([]))
    assert not (by_file.error or by_flag.error or default.error)
    assert by_file.config.world == REALISTIC and by_file.config.fidelity.inertia_rate
    assert by_flag.config.world == PAPER and not by_flag.config.fidelity.inertia_rate
    assert by_file.config.actuators.motor_tau == by_flag.config.actuators.motor_tau == 0.02
    # sitl's default world: the realistic one, with its robust gains (README "Two worlds")
    assert default.config == load_config(None, REALISTIC) and default.config.gains == "robust"


def test_the_realistic_world_flies_the_robust_gains_unless_the_user_chose(
        tmp_path: Path) -> None:
    """The paper's gains crash in the realistic world (README "Gain presets"), so its preset
    brings the robust ones; a file's ``gains`` key and --gains still choose."""
    from sitl import process

    assert load_config(None, REALISTIC).gains == ROBUST_GAINS
    assert load_config(None, PAPER).gains == PAPER_GAINS
    chosen = _file(tmp_path, 'world = "realistic"\ngains = "paper"\n')
    assert load_config(chosen).gains == PAPER_GAINS
    parser = argparse.ArgumentParser()
    process.add_arguments(parser)
    flag = process._Options(parser.parse_args(["--world", "realistic", "--gains", "paper"]))
    assert not flag.error and flag.config.gains == PAPER_GAINS


@pytest.mark.slow
def test_compare_prints_the_realistic_tables_with_robust_gains_after_the_papers(
        tmp_path: Path, capsys) -> None:  # noqa: ANN001
    """The default of compare: both worlds, the paper's with the paper's gains, the realistic
    one with the robust preset, which every controller flies to the end."""
    parser = argparse.ArgumentParser()
    sim.add_arguments(parser)
    out = tmp_path / "cmp"
    status = sim.run(parser.parse_args(["compare", "--out", str(out), "--no-figures",
                                        "--no-ulog"]))
    text = capsys.readouterr().out
    assert status == 0
    paper_at = text.index("square (paper Table 5)")
    real_at = text.index("square, realistic world, robust gains")
    assert paper_at < text.index("circle (paper Table 6)") < real_at
    assert real_at < text.index("circle, realistic world, robust gains")
    assert "CRASHED" not in text
    paper_run = json.loads((out / "square-st" / "manifest.json").read_text())
    assert paper_run["sim_config"]["gains"] == "paper"
    manifest = json.loads((out / "realistic" / "square-st" / "manifest.json").read_text())
    assert manifest["sim_config"]["world"] == REALISTIC and not manifest["result"]["crashed"]
    assert manifest["sim_config"]["gains"] == "robust"
    assert manifest["parameters"]["ST_LAM1_RLL"] == gain_preset("robust")["ST_LAM1_RLL"]
    assert json.loads((out / "comparison.json").read_text())["world"] is None
    realistic = json.loads((out / "comparison-realistic.json").read_text())
    assert (realistic["world"], realistic["gains"]) == (REALISTIC, "robust")
    assert (out / "comparison.txt").read_text().strip() == text.strip()


def test_a_nested_section_of_the_file_overrides_the_preset_key_by_key(tmp_path: Path) -> None:
    cfg = load_config(_file(tmp_path, "[sensors.gps]\nrate = 10.0\n"), REALISTIC)
    assert cfg.sensors.gps.enabled and cfg.sensors.gps.rate == 10.0  # the preset's switch stays
    assert cfg.sensors.imu.enabled and not cfg.sensors.vision.enabled
    off = load_config(_file(tmp_path, "[sensors.baro]\nenabled = false\n"), REALISTIC)
    assert not off.sensors.baro.enabled and off.sensors.imu.enabled


def test_the_realistic_autopilot_flies_on_its_ekf_which_needs_the_sensors(tmp_path: Path) -> None:
    from sitl.build import scenario_vehicle
    from sitl.scenarios import SQUARE

    cfg = load_config(None, REALISTIC)
    assert cfg.estimator == "ekf" and SimConfig().estimator == "exact"
    assert scenario_vehicle(SQUARE, config=cfg).autopilot.ekf is not None
    assert scenario_vehicle(SQUARE, config=SimConfig()).autopilot.ekf is None
    exact = load_config(_file(tmp_path, 'estimator = "exact"\n'), REALISTIC)
    assert exact.estimator == "exact" and exact.sensors.imu.enabled
    with pytest.raises(ValueError, match="needs \\[sensors.imu\\] and \\[sensors.gps\\]"):
        load_config(_file(tmp_path, "[sensors.imu]\nenabled = false\n"), REALISTIC)
    with pytest.raises(ValueError, match="estimator 'kalman' unknown"):
        load_config(_file(tmp_path, 'estimator = "kalman"\n'))


def test_the_truth_reaches_the_autopilot_only_when_it_flies_on_it(tmp_path: Path) -> None:
    from sitl.build import mavlink_vehicle, scenario_vehicle
    from sitl.scenarios import SQUARE

    ekf = mavlink_vehicle(load_config(None, REALISTIC))
    exact = scenario_vehicle(SQUARE, config=load_config(
        _file(tmp_path, 'estimator = "exact"\n'), REALISTIC))
    for v in (ekf, exact):
        v.loop.run_until(20_000)
    assert ekf.autopilot.sensors.state.t_us == -1 and not ekf.autopilot.sensors.state.values.any()
    assert ekf.autopilot.sensors.imu.t_us > 0  # the models it flies on do reach it
    assert exact.autopilot.sensors.state.t_us == 20_000
    assert (exact.autopilot.sensors.state.values == exact.plant.state).all()


def test_the_bench_times_the_realistic_worlds_loop_beside_the_papers() -> None:
    from autopilot.controllers import controller_names
    from gcs_scripts.bench.offline import realistic_world_rows

    figures = {"us_per_tick": 10.0}
    (label, value, note), = realistic_world_rows(controller_names()[0], 50, 1, figures)
    assert "realistic world" in label and "robust gains" in label and "crash" not in note
    assert figures["us_per_tick_realistic_world"] > 0 and "paper world 10.00 us" in note
