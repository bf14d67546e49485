"""The controller registry (autopilot.controllers.registry): one file makes a controller.

Its name and parameters reach CTL_TYPE, the vehicle's parameter table and the command lines;
what is wrong with a controller is refused saying what; installed plug-ins (the entry-point
group) join the same way, and a broken one is left out with one line naming it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from autopilot.controllers import (
    Controller,
    controller_names,
    controller_specs,
    describe,
    make_controller,
    register,
)
from autopilot.controllers.kernel import SHARED_SPECS
from autopilot.estimation import EKF_SPECS
from autopilot.params import MORPHING_SPECS, ParamSpec, ParamTable
from autopilot.vehicle import Autopilot, onboard_specs

ROOT = Path(__file__).resolve().parents[1]


def _controller(name: str, params: tuple = (), **attrs) -> type[Controller]:
    """A trivial controller class (hover thrust) named ``name``."""

    def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:
        u[:] = (10.8, 0.0, 0.0, 0.0)

    body = {"name": name, "params": params, "reset": lambda self: None, "compute": compute,
            "__module__": __name__, **attrs}
    return type(f"C_{name.replace('-', '_')}", (Controller,), body)


def test_ctl_type_is_the_registry_order_and_says_what_each_value_means() -> None:
    names = controller_names()
    ctl_type = controller_specs()[0]
    assert ctl_type.name == "CTL_TYPE" and ctl_type.integer
    assert (ctl_type.default, ctl_type.lo, ctl_type.hi) == (0, 0, len(names) - 1)
    assert ctl_type.doc == "controller: " + ", ".join(f"{i} {n}" for i, n in enumerate(names))
    assert ctl_type.doc.startswith("controller: 0 st, 1 backstepping, 2 pid, 3 dob")
    for name in names:
        assert name in describe()


def test_the_table_holds_every_controllers_parameters_once_then_the_autopilots() -> None:
    specs = onboard_specs()
    names = [s.name for s in specs]
    assert len(names) == len(set(names))
    assert names[0] == "CTL_TYPE"
    autopilots = [s.name for s in (*MORPHING_SPECS, *EKF_SPECS)]
    assert names[-len(autopilots):] == autopilots
    for spec in SHARED_SPECS:  # kappa and the command filter: declared once, shared by two
        assert names.count(spec.name) == 1
    for name in ("ST_LAM1_X", "BS_C_X", "MPC_XY_P", "MC_ROLLRATE_P"):
        assert name in names


def test_a_registered_controller_joins_ctl_type_and_the_table(scratch_registry) -> None:
    spec = ParamSpec("ZZ_GAIN", 1.0, 0.0, 2.0, "", "a gain")
    register(_controller("zz", (spec,)))
    register(_controller("aa"))
    names = controller_names()
    assert names[:4] == ["st", "backstepping", "pid", "dob"]  # the tree's keep their numbers
    assert names[4:] == ["aa", "zz"]  # the others by name
    autopilot = Autopilot()
    assert autopilot.params.spec("CTL_TYPE").hi == len(names) - 1
    assert autopilot.params["ZZ_GAIN"] == 1.0
    assert autopilot.params.set("CTL_TYPE", names.index("zz")) is None
    assert autopilot.controller_name == "zz"
    autopilot.select_controller("aa")
    assert autopilot.params["CTL_TYPE"] == names.index("aa")


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: _controller("st"), "taken by autopilot.controllers.st"),
        (lambda: _controller("no spaces"), "controller name"),
        (lambda: _controller(""), "controller name"),
        (lambda: _controller("x", (ParamSpec("MORPH_TIME", 0.0, 0.0, 1.0, "", "d"),)),
         "MORPH_TIME belongs to the autopilot"),
        (lambda: _controller("x", (ParamSpec("CTL_TYPE", 0.0, 0.0, 1.0, "", "d"),)),
         "CTL_TYPE belongs to the autopilot"),
        (lambda: _controller("x", (ParamSpec("ST_LAM1_X", 9.0, 0.0, 10.0, "", "d"),)),
         "ST_LAM1_X clashes with another controller's"),
        (lambda: _controller("x", (SHARED_SPECS[0], SHARED_SPECS[0])), "listed twice"),
        (lambda: _controller("x", ("GAIN",)), "is not a ParamSpec"),
        (lambda: _controller("x", ctl_type=7), "ctl_type is for the controllers of"),
        (lambda: _controller("x", tick=42), "tick must be"),
        (lambda: int, "not a Controller subclass"),
    ],
)
def test_a_bad_controller_is_refused_saying_why(scratch_registry, make, words) -> None:
    before = controller_names()
    with pytest.raises(ValueError, match=words):
        register(make())
    assert controller_names() == before


def test_a_shared_spec_may_be_listed_by_several_controllers(scratch_registry) -> None:
    register(_controller("also-kappa", (SHARED_SPECS[0],)))
    assert [s.name for s in controller_specs()].count(SHARED_SPECS[0].name) == 1


def test_a_controller_needs_its_parameters_in_the_table() -> None:
    with pytest.raises(ValueError, match="lacks MPC_XY_P"):
        make_controller("pid", ParamTable(MORPHING_SPECS), np.zeros(20))


# --- plug-ins: installed distributions of the entry-point group -------------------------------


def _distribution(site: Path, name: str, module: str, source: str, points: dict[str, str]
                  ) -> None:
    """An installed distribution as importlib.metadata sees one: a module and its
    dist-info (METADATA, entry_points.txt) on a path entry."""
    (site / f"{module}.py").write_text(textwrap.dedent(source))
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    lines = "".join(f"{k} = {v}\n" for k, v in points.items())
    (info / "entry_points.txt").write_text(f"[morphquad.controllers]\n{lines}")


GOOD = """
    from autopilot.controllers import Controller
    from autopilot.params import ParamSpec

    class Good(Controller):
        \"\"\"A plug-in that works.\"\"\"
        name = "good"
        params = (ParamSpec("GOOD_GAIN", 1.0, 0.0, 2.0, "", "a gain"),)
        def reset(self): pass
        def compute(self, dt, x, ref, J, omega_r, grounded, u): u[:] = (10.8, 0, 0, 0)
"""

BROKEN = """
    from autopilot.controllers import Controller
    from autopilot.params import ParamSpec

    def _c(name, **attrs):
        body = dict(name=name, reset=lambda self: None,
                    compute=lambda self, *a: None, **attrs)
        return type("C", (Controller,), body)

    CLASH = _c("st")
    NUMBERED = _c("numbered", ctl_type=3)
    NOT_A_CONTROLLER = object()
    MISNAMED = _c("someone-else")
"""


def test_plugins_are_found_and_broken_ones_are_left_out_with_one_line_each(tmp_path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    _distribution(site, "good-ctl", "good_ctl", GOOD, {"good": "good_ctl:Good"})
    _distribution(site, "broken-ctl", "broken_ctl", BROKEN, {
        "long": "too_long_ctl:Long", "st": "broken_ctl:CLASH", "numbered": "broken_ctl:NUMBERED",
        "thing": "broken_ctl:NOT_A_CONTROLLER", "misnamed": "broken_ctl:MISNAMED",
        "missing": "no_such_module:X",
    })
    (site / "too_long_ctl.py").write_text(
        "from autopilot.params import ParamSpec\n"
        "Long = ParamSpec('A_NAME_OF_17_CHAR', 0.0, 0.0, 1.0, '', 'too long')\n")
    probe = ("from autopilot.vehicle import onboard_specs\n"
             "from autopilot.controllers import controller_names\n"
             "print(controller_names())\n"
             "print('GOOD_GAIN' in [s.name for s in onboard_specs()])\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, env={**_env(), "PYTHONPATH": str(site)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["['st', 'backstepping', 'pid', 'dob', 'good']", "True"]
    warnings = [ln for ln in done.stderr.splitlines() if ln.startswith("morphquad:")]
    assert len(warnings) == 6, done.stderr
    expected = {
        "long": "longer than 16 characters",
        "st": "controller name 'st' is taken",
        "numbered": "ctl_type is for the controllers of",
        "thing": "is not a Controller subclass",
        "misnamed": "the class calls itself 'someone-else'",
        "missing": "ModuleNotFoundError",
    }
    for point, words in expected.items():
        line = next(ln for ln in warnings if f"controller plug-in '{point}'" in ln)
        assert "not loaded" in line and words in line, line


@pytest.mark.slow
def test_a_plugin_is_a_choice_of_sim_sitl_and_fly(tmp_path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    _distribution(site, "good-ctl", "good_ctl", GOOD, {"good": "good_ctl:Good"})
    for command in ("sim", "sitl", "fly"):
        done = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", command, "--help"],
                              capture_output=True, text=True, timeout=120, cwd=ROOT,
                              env={**_env(), "PYTHONPATH": str(site)})
        assert done.returncode == 0, done.stderr
        assert "good: A plug-in that works" in " ".join(done.stdout.split()), command


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
