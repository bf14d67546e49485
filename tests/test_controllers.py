"""The controllers (autopilot.controllers) in closed loop with the plant: disturbance rejection
of the super-twisting law against the steady error of classical backstepping (model-spec §9),
saturation through the paper's flights, selection by name, live parameters, and the interface
a researcher implements to add a third controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.airframe import Airframe, frame_at
from autopilot.controllers import Controller, controller_names, make_controller, register
from autopilot.controllers.base import D_ATT
from autopilot.params import ParamTable
from autopilot.reference import REF_LEN
from autopilot.vehicle import Autopilot, onboard_specs
from autopilot.wire import CONFIG_BY_NAME, EVENT_FOLD_DONE, RECORDS
from gcs_scripts.runs.rundir import stream_path
from sitl.config import Disturbance, Initial, SimConfig
from sitl.loop import SimLoop
from sitl.plant import Plant

OFF = Disturbance(kind="off")
HOVER_AT = (0.0, 0.0, 2.0)


class FixedPoint:
    """Guidance: go to a fixed point and hold it (a step reference)."""

    def __init__(self, point: tuple[float, float, float]) -> None:
        self.point = point

    def update(self, t_us: int, state: np.ndarray, ref: np.ndarray) -> None:
        ref[:] = 0.0
        ref[0:3] = self.point


def hovering(controller: str, d1: Disturbance = OFF, params: ParamTable | None = None,
             configuration: str = "X") -> tuple[Plant, Autopilot, SimLoop]:
    """A vehicle hovering at HOVER_AT, armed, holding its position (autopilot.guidance.HoldHere)
    in a world with translational disturbance ``d1`` and no rotational one."""
    plant = Plant(SimConfig(d1=d1, d2=OFF,
                            initial=Initial(position=HOVER_AT, configuration=configuration)))
    autopilot = Autopilot(params=params, controller=controller,
                          sigma0=plant.state[16:20].copy())
    autopilot.arm()
    return plant, autopilot, SimLoop(plant, autopilot)


def positions(loop: SimLoop, seconds: float) -> np.ndarray:
    out = []
    for _ in range(round(seconds * 1000)):
        loop.tick()
        out.append(loop.plant.state[0:3].copy())
    assert not loop.plant.crashed, loop.plant.crash_reason
    return np.array(out)


# --- disturbance rejection -----------------------------------------------------------------------

AXES = {"x": 0, "z": 2}


@pytest.mark.parametrize("axis", list(AXES))
def test_classical_backstepping_keeps_the_predicted_steady_error(axis: str) -> None:
    """With upsilon2 = -rho1 - c rho2 and a constant d, the error dynamics rho1'' + (kappa + c)
    rho1' + (1 + c kappa) rho1 = d settle at rho1 = d / (1 + c kappa): 0.5 / 1.75 = 0.286 m on
    x (kappa 0.25, c 3) and 0.5 / 3 = 0.167 m on z (kappa 1, c 2); the slowest pole is -0.68
    (x) so 20 s is 13 time constants. Bound: 1 % of the prediction."""
    k = AXES[axis]
    amplitude = [0.0, 0.0, 0.0]
    amplitude[k] = 0.5
    params = ParamTable(onboard_specs())
    ch = {"x": "X", "z": "Z"}[axis]
    kappa, c = params[f"CTL_KAP_{ch}"], params[f"BS_C_{ch}"]
    expected = 0.5 / (1.0 + c * kappa)
    _, _, loop = hovering("backstepping", Disturbance(kind="constant", amplitude=amplitude))
    pos = positions(loop, 20.0)
    error = pos[-2000:, k] - HOVER_AT[k]
    assert np.mean(error) == pytest.approx(expected, rel=0.01)
    assert np.ptp(error) < 0.01 * expected  # steady, not oscillating
    others = [i for i in range(3) if i != k]
    assert np.max(np.abs(pos[-2000:, others] - np.array(HOVER_AT)[others])) < 1e-3


@pytest.mark.parametrize("axis", list(AXES))
def test_super_twisting_drives_the_error_to_near_zero(axis: str) -> None:
    """The super-twisting integral learns the constant d (lambda2 I -> d) and the position error
    vanishes: below 1 % of the classical steady error over the last 2 s of 20 s."""
    k = AXES[axis]
    amplitude = [0.0, 0.0, 0.0]
    amplitude[k] = 0.5
    _, autopilot, loop = hovering("st", Disturbance(kind="constant", amplitude=amplitude))
    pos = positions(loop, 20.0)
    error = pos[-2000:, k] - HOVER_AT[k]
    classical = 0.5 / (1.0 + 3.0 * 0.25) if axis == "x" else 0.5 / 3.0
    assert np.max(np.abs(error)) < 0.01 * classical
    # the robust term carries the disturbance: its correction equals -d on that channel
    lam2 = autopilot.params[f"ST_LAM2_{'X' if axis == 'x' else 'Z'}"]
    assert lam2 * autopilot.controller.integral[k] == pytest.approx(0.5, rel=0.05)


def test_switching_controllers_live_changes_the_disturbance_response() -> None:
    """st holds the point against 0.5 m/s^2 on x; switched to backstepping in flight, the
    vehicle settles to the classical steady error; switched back, the error vanishes again."""
    _, autopilot, loop = hovering("st", Disturbance(kind="constant", amplitude=(0.5, 0, 0)))
    assert abs(positions(loop, 10.0)[-1, 0]) < 0.01
    autopilot.select_controller("backstepping")
    assert autopilot.controller_name == "backstepping"
    assert autopilot.params["CTL_TYPE"] == 1
    assert positions(loop, 15.0)[-1, 0] == pytest.approx(0.5 / 1.75, rel=0.02)
    assert autopilot.params.set("CTL_TYPE", 0) is None  # the parameter switches too
    assert autopilot.controller_name == "st"
    assert abs(positions(loop, 20.0)[-1, 0]) < 0.01


# --- saturation through the paper's flights -------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["square", "circle"])
@pytest.mark.parametrize("controller", ["st", "backstepping", "pid", "dob"])
def test_paper_flights_do_not_saturate_persistently(offline_flights, scenario,
                                                    controller) -> None:
    """At most 1 % of the ticks saturated, never more than 50 consecutive ticks (50 ms), and
    the square completes all five folds (X -> Y -> YI -> H -> T -> O) without a crash."""
    f = offline_flights[scenario, controller]
    assert not f.result.crashed, f.result.crash_reason
    sat = np.fromfile(stream_path(f.path, "control"), dtype=RECORDS["control"])["saturation"]
    assert sat.size == f.result.ticks
    saturated = sat != 0
    assert saturated.mean() <= 0.01
    longest, run = 0, 0
    for s in saturated:
        run = run + 1 if s else 0
        longest = max(longest, run)
    assert longest <= 50
    if scenario == "square":
        events = np.fromfile(stream_path(f.path, "event"), dtype=RECORDS["event"])
        assert (events["kind"] == EVENT_FOLD_DONE).sum() == 5


# --- selection by name ----------------------------------------------------------------------------


def test_the_controllers_of_the_tree_are_registered_at_their_ctl_type() -> None:
    """0 st and 1 backstepping as before the registry (saved parameter files), 2 pid, 3 dob."""
    names = controller_names()
    assert names[:4] == ["st", "backstepping", "pid", "dob"]
    af = Airframe().packed()
    for name in ("st", "backstepping", "pid", "dob"):
        ctl = make_controller(name, ParamTable(onboard_specs()), af)
        assert isinstance(ctl, Controller) and ctl.name == name
    assert type(make_controller("st", ParamTable(onboard_specs()), af)) is not type(
        make_controller("backstepping", ParamTable(onboard_specs()), af))


@pytest.mark.parametrize("bad", ["lqr", "ST", "super-twisting", "st "])
def test_unknown_controller_name_is_refused_listing_the_valid_names(bad: str) -> None:
    with pytest.raises(ValueError) as err:
        make_controller(bad, ParamTable(onboard_specs()), Airframe().packed())
    for name in ("st", "backstepping", "pid"):
        assert name in str(err.value)
    with pytest.raises(ValueError, match="backstepping"):
        Autopilot(controller=bad)
    autopilot = Autopilot(controller="backstepping")
    with pytest.raises(ValueError, match="st"):
        autopilot.select_controller(bad)
    assert autopilot.controller_name == "backstepping"  # unchanged


def test_the_two_laws_differ_on_the_same_input() -> None:
    """Same error, same gains: upsilon2 = -lambda1 |rho2|^1/2 sign(rho2) (st) against
    -rho1 - c rho2 (backstepping)."""
    af = Airframe()
    x = np.zeros(24)
    x[16:20] = CONFIG_BY_NAME["X"].sigma
    x[2] = 2.0
    x[0], x[3] = 0.3, -0.2  # position and velocity error on x
    ref = np.zeros(REF_LEN)
    ref[2] = 2.0
    _, J, _ = frame_at(x[16:20], af)
    out = {}
    for name in ("st", "backstepping"):
        ctl = make_controller(name, ParamTable(onboard_specs()), af.packed())
        u = np.zeros(4)
        ctl.compute(1e-3, x, ref, J, 0.0, False, u)
        out[name] = (u.copy(), ctl.diag.copy())
    # z error is zero: both ask for the same hover thrust
    assert out["st"][0][0] == pytest.approx(out["backstepping"][0][0], rel=1e-12)
    # the x corrections follow their laws: rho1 = 0.3, rho2 = x' - (r' - kappa rho1) = -0.125
    rho1, rho2 = 0.3, -0.2 + 0.25 * 0.3
    corr_st = out["st"][1][5]
    corr_bs = out["backstepping"][1][5]
    assert corr_st == pytest.approx(-3.0 * math.sqrt(abs(rho2)) * math.copysign(1, rho2))
    assert corr_bs == pytest.approx(-rho1 - 3.0 * rho2)


# --- live parameters -----------------------------------------------------------------------------


def test_tilt_limit_parameter_takes_effect_live_in_the_controller() -> None:
    """A 50 m position error asks for more than any limit: the desired pitch sits at
    CTL_TILT_MAX, and a change of the parameter reaches the running controller at once."""
    af = Airframe()
    params = ParamTable(onboard_specs())
    ctl = make_controller("st", params, af.packed())
    x = np.zeros(24)
    x[2] = 2.0
    x[16:20] = CONFIG_BY_NAME["X"].sigma
    ref = np.zeros(REF_LEN)
    ref[0:3] = (50.0, 0.0, 2.0)
    _, J, _ = frame_at(x[16:20], af)
    u = np.zeros(4)

    def desired_pitch_deg() -> float:
        ctl.reset()  # the command filter starts at the desired angle
        ctl.compute(1e-3, x, ref, J, 0.0, False, u)
        return math.degrees(ctl.diag[D_ATT + 1])

    assert desired_pitch_deg() == pytest.approx(30.0, abs=1e-9)
    assert params.set("CTL_TILT_MAX", 12.5) is None
    assert desired_pitch_deg() == pytest.approx(12.5, abs=1e-9)
    assert params.set("CTL_TILT_MAX", 100.0) is not None  # out of range: refused, kept
    assert desired_pitch_deg() == pytest.approx(12.5, abs=1e-9)


@pytest.mark.parametrize("controller", ["st", "backstepping"])
def test_tilt_limit_set_in_flight_bounds_the_vehicles_tilt(controller: str) -> None:
    """CTL_TILT_MAX = 5 set while hovering, then a point 50 m away: the desired roll/pitch
    never exceed 5 deg and the vehicle's tilt stays below 5.5 deg (attitude transient) while
    it travels (the 5 deg lean gives 0.86 m/s^2: > 10 m in 7.5 s)."""
    _, autopilot, loop = hovering(controller)
    positions(loop, 0.2)
    assert autopilot.params.set("CTL_TILT_MAX", 5.0) is None
    positions(loop, 0.3)
    autopilot.guidance = FixedPoint((50.0, 0.0, 2.0))
    att_d, tilt = [], []
    for _ in range(7500):
        loop.tick()
        att_d.append(autopilot.controller.diag[D_ATT:D_ATT + 2].copy())
        phi, theta = loop.plant.state[6:8]
        tilt.append(math.degrees(math.acos(math.cos(phi) * math.cos(theta))))
    assert not loop.plant.crashed
    assert np.degrees(np.max(np.abs(att_d))) == pytest.approx(5.0, abs=1e-9)  # reached, capped
    assert max(tilt) <= 5.5
    assert loop.plant.state[0] > 10.0


@pytest.mark.parametrize("controller", [
    "backstepping",
    "st",
])
def test_a_step_of_the_position_reference_is_flown_without_overshooting(controller) -> None:
    """Hovering in calm air, the reference jumps 8 m ahead (a raw setpoint, no smoothing):
    the vehicle must go there, tilt within the 30 deg limit plus 5 deg of transient, never
    move the wrong way by more than 0.2 m, and hold the point within 0.1 m after 25 s (with
    kappa_x = 0.25 1/s the error decays with a 4 s time constant: 8 m e^-6.25 = 1.5 cm).
    Before the command filter's rate and acceleration were limited, "st" flew this one 120 m
    the wrong way."""
    _, autopilot, loop = hovering(controller)
    autopilot.guidance = FixedPoint((8.0, 0.0, 2.0))
    worst_tilt, min_x = 0.0, 0.0
    for _ in range(25_000):
        loop.tick()
        s = loop.plant.state
        worst_tilt = max(worst_tilt, math.degrees(math.acos(math.cos(s[6]) * math.cos(s[7]))))
        min_x = min(min_x, s[0])
        if loop.plant.crashed:
            break
    assert not loop.plant.crashed
    assert worst_tilt <= 35.0
    assert min_x > -0.2
    assert loop.plant.state[0] == pytest.approx(8.0, abs=0.1)


def test_gain_parameter_takes_effect_in_flight() -> None:
    """Doubling BS_C_X moves the classical steady error to d / (1 + 2 c kappa)."""
    _, autopilot, loop = hovering("backstepping",
                                  Disturbance(kind="constant", amplitude=(0.5, 0, 0)))
    assert positions(loop, 15.0)[-1, 0] == pytest.approx(0.5 / 1.75, rel=0.01)
    assert autopilot.params.set("BS_C_X", 6.0) is None
    assert positions(loop, 15.0)[-1, 0] == pytest.approx(0.5 / 2.5, rel=0.01)


# --- the interface a researcher implements --------------------------------------------------------


@pytest.mark.slow
def test_a_controller_in_python_runs_on_the_per_tick_path(scratch_registry) -> None:
    """A controller is a Controller subclass with @register; one without a compiled tick
    runs from Python every tick: the autopilot gives it the believed inertia at the measured
    arm angles and mixes its [U1..U4] to rotor speeds."""
    seen: list[tuple[float, np.ndarray]] = []

    @register
    class HoverOnly(Controller):
        """Hover thrust, no torques."""

        name = "hover-only"

        def reset(self) -> None:
            seen.clear()

        def compute(self, dt, x, ref, J, omega_r, grounded, u) -> None:
            seen.append((dt, J.copy()))
            u[:] = (1.1 * 9.81, 0.0, 0.0, 0.0)

    assert "hover-only" in controller_names()
    plant, autopilot, loop = hovering("hover-only", configuration="T")
    assert isinstance(autopilot.controller, HoverOnly)
    for _ in range(100):
        loop.tick()
    _, J_true, _ = frame_at(CONFIG_BY_NAME["T"].sigma, Airframe())
    assert len(seen) == 100
    assert all(dt == pytest.approx(1e-3) for dt, _ in seen)
    assert seen[-1][1] == pytest.approx(J_true, rel=1e-12)
    # U = [mg, 0, 0, 0] in T is T's hover speeds (model-spec §4)
    assert autopilot.last.omega_cmd == pytest.approx([369.4, 369.4, 210.7, 210.7], abs=0.06)
    assert np.max(np.abs(plant.state[0:3] - np.array(HOVER_AT))) < 1e-6


@pytest.mark.parametrize("compiled", ["st", "pid"])
def test_a_compiled_controller_flies_the_same_from_python(scratch_registry, compiled) -> None:
    """The same controller without its tick (compute called from Python between the compiled
    halves) flies 12 s of the square, through the fold to Y, bit for bit as the fused tick."""
    from autopilot.controllers import controllers
    from sitl.build import scenario_vehicle
    from sitl.offline import FoldSchedule
    from sitl.scenarios import SQUARE

    cls = next(c for c in controllers() if c.name == compiled)
    register(type("FromPython", (cls,), {"name": f"{compiled}-python", "ctl_type": None,
                                         "tick": None, "__module__": __name__}))
    states = {}
    for name in (compiled, f"{compiled}-python"):
        vehicle = scenario_vehicle(SQUARE, name)
        vehicle.loop.attachments.append(FoldSchedule(SQUARE, vehicle.autopilot))
        vehicle.loop.run_until(12_000_000)
        tick = vehicle.autopilot.controller.tick
        assert tick is (None if name.endswith("python") else cls.tick)
        states[name] = vehicle.plant.state.copy()
    assert np.array_equal(states[compiled], states[f"{compiled}-python"])
    assert states[compiled][2] == pytest.approx(2.0, abs=0.05)  # flying the first side,
    assert states[compiled][16:20] == pytest.approx(CONFIG_BY_NAME["Y"].sigma, abs=0.01)  # Y
