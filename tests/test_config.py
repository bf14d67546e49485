"""Parameters: the on-board table (autopilot.params: names, ranges, refusals, listeners) and the
simulated world's TOML configuration (sitl.config: defaults, overrides, refusals naming the
field)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import sitl
from autopilot.airframe import Airframe
from autopilot.controllers import controller_names
from autopilot.controllers.kernel import CHANNELS, channel
from autopilot.params import ParamSpec, ParamTable
from autopilot.vehicle import onboard_specs
from sitl.config import (
    DISTURBANCE_KINDS,
    Actuators,
    Disturbance,
    Fidelity,
    Initial,
    SimConfig,
    config_from_dict,
    load_config,
)

# --- on-board parameters -------------------------------------------------------------------------

PARAM_SPECS = onboard_specs()


def test_names_fit_mavlink_and_are_unique() -> None:
    names = [s.name for s in PARAM_SPECS]
    assert len(names) == len(set(names))
    for name in names:
        assert 1 <= len(name) <= 16, name  # PARAM_VALUE.param_id is char[16]
        assert name.isascii() and name == name.upper()


def test_defaults_are_in_range_and_documented() -> None:
    table = ParamTable(PARAM_SPECS)
    for spec in PARAM_SPECS:
        assert spec.lo <= spec.default <= spec.hi
        assert spec.check(spec.default) is None
        assert table[spec.name] == spec.default
        assert spec.doc


def test_table_4_gains_and_table_3_servo_pid_are_the_defaults() -> None:
    """Table 4 (with kappa_psi = 1, model-spec §9) and Table 3."""
    table = ParamTable(PARAM_SPECS)
    assert channel(table, "CTL_KAP") == [0.25, 0.25, 1.0, 0.3, 0.3, 1.0]
    assert channel(table, "ST_LAM1") == [3.0, 3.0, 2.0, 3.0, 3.0, 40.0]
    assert channel(table, "ST_LAM2") == [0.2, 0.2, 0.1, 0.2, 0.2, 0.01]
    assert channel(table, "BS_C") == channel(table, "ST_LAM1")  # c = lambda1 (model-spec §9)
    assert (table["SRV_KP"], table["SRV_KI"], table["SRV_KD"]) == (33.06079, 10.0, 0.2)
    assert len(CHANNELS) == 6
    # the paper-literal kappa_psi = 8000 is allowed
    assert table.set("CTL_KAP_YAW", 8000.0) is None


@pytest.mark.parametrize(
    ("name", "value", "words"),
    [
        ("CTL_KAP_X", -0.1, "outside"),
        ("CTL_KAP_YAW", 1e9, "outside"),
        ("CTL_TILT_MAX", 0.5, "outside"),
        ("CTL_TILT_MAX", 61.0, "outside"),
        ("ST_LAM1_Z", float("nan"), "not a finite number"),
        ("ST_LAM2_X", float("inf"), "not a finite number"),
        ("SRV_KP", float("-inf"), "not a finite number"),
        ("CTL_TYPE", 0.5, "not an integer"),
        ("CTL_TYPE", len(controller_names()), "outside"),
        ("MORPH_HOV_MRG", "0.9", "not a finite number"),
    ],
)
def test_refused_value_keeps_the_old_one_and_says_why(name: str, value, words: str) -> None:
    table = ParamTable(PARAM_SPECS)
    heard: list[tuple[str, float]] = []
    table.subscribe(lambda n, v: heard.append((n, v)))
    old = table[name]
    reason = table.set(name, value)
    assert reason is not None and name in reason and words in reason
    assert table[name] == old
    assert heard == []  # nobody is told about a refused change


def test_accepted_value_reaches_every_listener() -> None:
    table = ParamTable(PARAM_SPECS)
    heard_a: list[tuple[str, float]] = []
    heard_b: list[tuple[str, float]] = []
    table.subscribe(lambda n, v: heard_a.append((n, v)))
    table.subscribe(lambda n, v: heard_b.append((n, v)))
    assert table.set("CTL_FILT_W", 80) is None
    assert table["CTL_FILT_W"] == 80.0 and isinstance(table["CTL_FILT_W"], float)
    assert heard_a == heard_b == [("CTL_FILT_W", 80.0)]


def test_unknown_parameter_is_refused() -> None:
    table = ParamTable(PARAM_SPECS)
    assert "unknown parameter" in table.set("NO_SUCH_PARAM", 1.0)
    assert "NO_SUCH_PARAM" not in table


def test_update_raises_naming_the_first_refused_parameter() -> None:
    table = ParamTable(PARAM_SPECS)
    with pytest.raises(ValueError, match="CTL_KAP_Z"):
        table.update({"CTL_KAP_X": 0.5, "CTL_KAP_Z": -1.0, "CTL_KAP_Y": 0.7})
    assert table["CTL_KAP_X"] == 0.5  # the ones before it were applied
    assert table["CTL_KAP_Y"] == 0.25  # the ones after it were not


def test_index_order_is_fixed() -> None:
    """MAVLink addresses parameters by index too: the order is the spec order, every time."""
    a, b = ParamTable(PARAM_SPECS), ParamTable(PARAM_SPECS)
    assert [n for n, _ in a.items()] == [n for n, _ in b.items()] == [s.name for s in PARAM_SPECS]
    for i, spec in enumerate(PARAM_SPECS):
        assert a.index(spec.name) == i


def test_spec_validation() -> None:
    with pytest.raises(ValueError, match="longer than 16"):
        ParamSpec("A_NAME_OF_17_CHAR", 0.0, 0.0, 1.0, "", "too long")
    with pytest.raises(ValueError, match="outside"):
        ParamSpec("BAD_DEFAULT", 2.0, 0.0, 1.0, "", "default out of range")
    with pytest.raises(ValueError, match="duplicate"):
        ParamTable([PARAM_SPECS[0], PARAM_SPECS[0]])


# --- the simulated world's configuration ------------------------------------------------------


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "world.toml"
    path.write_text(text)
    return path


def test_no_file_gives_the_embedded_defaults() -> None:
    cfg = load_config(None)
    assert cfg == SimConfig()
    assert cfg.airframe == Airframe()
    assert cfg.d1 == Disturbance(kind="sine", amplitude=(0.5, 0.5, 0.5), omega=0.5)
    assert cfg.d2.amplitude == (0.01, 0.01, 0.01)  # model-spec §8
    assert cfg.fidelity == Fidelity()  # all off: the paper's model
    assert cfg.actuators.motor_tau == 0.0 and cfg.actuators.servo_v_max == 6.0


def test_the_shipped_default_file_matches_the_embedded_defaults() -> None:
    """sitl/default.toml documents every field; loading it must change nothing."""
    shipped = Path(sitl.__file__).parent / "default.toml"
    assert load_config(shipped) == SimConfig()


def test_a_file_overrides_a_subset_and_keeps_the_rest(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, """
seed = 7
[airframe]
m_body = 0.6
h_motor = -0.01
[d1]
kind = "constant"
amplitude = [0.5, 0.0, 0]
[fidelity]
arm_momentum = true
inertia_rate = true
[initial]
position = [1.0, 2.0, 3.0]
configuration = "T"
"""))
    assert cfg.seed == 7
    assert cfg.airframe.m_body == 0.6 and cfg.airframe.mass == pytest.approx(1.16)
    assert cfg.airframe.d == Airframe().d
    assert cfg.d1.kind == "constant" and cfg.d1.amplitude == (0.5, 0.0, 0.0)
    assert cfg.d2 == SimConfig().d2
    assert cfg.fidelity.arm_momentum and not cfg.fidelity.rotor_reaction
    assert cfg.initial.position == (1.0, 2.0, 3.0) and cfg.initial.configuration == "T"


@pytest.mark.parametrize(
    ("toml", "words"),
    [
        ("[airframe]\nmass = 1.1\n", ["mass", "airframe"]),
        ("[airframe]\nm_body = 0\n", ["airframe.m_body = 0", "range [0.05, 50] kg"]),
        ("[airframe]\nm_body = -0.5\n", ["airframe.m_body = -0.5", "range [0.05, 50] kg"]),
        ("[airframe]\nm_arm = -0.03\n", ["airframe.m_arm = -0.03", "range [0, 5] kg"]),
        ("[airframe]\nk_df_x = 1e4\n", ["airframe.k_df_x = 10000", "range [0, 1] N s/m"]),
        ("[airframe]\nk_af_z = 5\n", ["airframe.k_af_z = 5", "range [0, 0.01]"]),
        ("[airframe]\nj_r = 1\n", ["airframe.j_r = 1", "range [0, 0.01] kg m^2"]),
        ("[airframe]\nb = 1\n", ["airframe.b = 1", "range [1e-08, 0.01]"]),
        ("[actuators]\nmotor_tau = 1e-5\n", ["actuators.motor_tau = 1e-05", "0 (algebraic)"]),
        ("[actuators]\nservo_gain = 1e3\n", ["actuators.servo_gain = 1000", "[0.01, 100]"]),
        ("[d1]\namplitude = [0, 0, 1e3]\n", ["amplitude = 1000", "[-50, 50]"]),
        ("[d2]\nomega = 1e5\n", ["omega = 100000", "[0, 100] rad/s"]),
        ("[initial]\nvelocity = [0, 0, 300]\n", ["initial.velocity = 300", "[-50, 50] m/s"]),
        ("[initial]\nposition = [0, 0, 5000]\n", ["initial.position", "z up to 1000 m"]),
        ("[airframe]\nb = nan\n", ["airframe.b", "finite"]),
        ("[airframe]\nj_r = inf\n", ["airframe.j_r", "finite"]),
        ("[airframe]\nd = \"long\"\n", ["airframe.d"]),
        ("[actuators]\nmotor_tau = -0.03\n", ["actuators.motor_tau"]),
        ("[actuators]\nservo_tau = 0\n", ["actuators.servo_tau"]),
        ("[actuators]\nservo_v_max = nan\n", ["actuators.servo_v_max", "finite"]),
        ("[d1]\nkind = \"gusty\"\n", ["gusty", *DISTURBANCE_KINDS]),
        ("[d1]\namplitude = [0.5, 0.5]\n", ["amplitude", "three"]),
        ("[d2]\namplitude = [0.01, nan, 0.01]\n", ["amplitude", "finite"]),
        ("[d1]\ncomponents = 0\n", ["components"]),
        ("[fidelity]\ninertia_rate = 1\n", ["fidelity.inertia_rate", "true or false"]),
        ("[fidelity]\narm_momentum = true\n", ["fidelity.arm_momentum", "inertia_rate"]),
        ("[initial]\nconfiguration = \"Z\"\n", ["configuration", "X, Y, YI, H, T, O"]),
        ("[initial]\nposition = [0, 0, -1]\n", ["initial.position", "ground"]),
        ("[initial]\nvelocity = [0, inf, 0]\n", ["initial.velocity", "finite"]),
        ("[weather]\nspeed = 3\n", ["weather", "airframe", "actuators"]),
        ("seed = -1\n", ["seed"]),
        ("seed = 1.5\n", ["seed"]),
    ],
)
def test_bad_files_are_refused_naming_the_field(tmp_path: Path, toml: str, words) -> None:
    path = write(tmp_path, toml)
    with pytest.raises(ValueError) as err:
        load_config(path)
    message = str(err.value)
    assert str(path) in message
    for word in words:
        assert word in message, (word, message)


def test_missing_file_and_broken_toml_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(write(tmp_path, "[airframe\nm_body = 1\n"))


def test_config_from_dict_builds_on_a_base() -> None:
    base = config_from_dict({"seed": 3, "d1": {"kind": "off"}})
    cfg = config_from_dict({"airframe": {"b": 3.13e-5}}, base=base)
    assert cfg.seed == 3 and cfg.d1.kind == "off" and cfg.airframe.b == 3.13e-5


def test_the_sections_validate_on_their_own() -> None:
    with pytest.raises(ValueError, match="actuators.servo_gain"):
        Actuators(servo_gain=0.0)
    with pytest.raises(ValueError, match="unknown"):
        Disturbance(kind="wind")
    with pytest.raises(ValueError, match="fidelity.rotor_reaction"):
        Fidelity(rotor_reaction="yes")
    with pytest.raises(ValueError, match="initial.yaw"):
        Initial(yaw=math.nan)


def test_no_world_parameter_is_settable_over_mavlink() -> None:
    """The world is set at start (--params): none of its fields is in the vehicle's own PARAM
    tables (the wind's SIM_WIND_* are the simulator's, tests/test_wind_params.py)."""
    from dataclasses import fields

    from autopilot.mavlink.params import identity_specs
    from autopilot.modes.settings import NAV_PARAM_SPECS
    from autopilot.vehicle import onboard_specs
    from sitl.config import SimConfig

    wire_names = {s.name.lower() for s in (*onboard_specs(), *NAV_PARAM_SPECS,
                                           *identity_specs(1))}
    not_sections = ("seed", "world", "estimator", "gains", "believed")
    world = {f.name.lower() for section in fields(SimConfig)
             if section.name not in not_sections
             for f in fields(getattr(SimConfig(), section.name))}
    assert world and not world & wire_names
