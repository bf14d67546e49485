"""The PX4-style cascaded PID (autopilot/controllers/pid.py), the worked example of a
controller in one file: PX4's defaults, PX4's loops (their disturbance response is the linear
theory's), the torque scaled by the believed J(sigma) so that every configuration has the same
rate loop, and the paper's two scenarios flown offline.

Measured on the paper world, seed 0 (``morphquad sim square|circle --controller pid``):
MSE_position 0.0790 (square) and 0.0742 (circle), bounded below at 10 % above. Larger than
the paper's two: PX4's soft default velocity loop (I 0.4) leaves 27 cm of sway under the
0.5 m/s^2, 0.5 rad/s sine of d1, as its transfer function says (test below).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.airframe import Airframe, frame_at
from autopilot.controllers import make_controller
from autopilot.controllers.base import D_ATT
from autopilot.controllers.pid import unit_torque_acceleration
from autopilot.params import ParamTable
from autopilot.reference import REF_LEN
from autopilot.vehicle import Autopilot, onboard_specs
from autopilot.wire import CONFIG_BY_NAME
from sitl.config import Disturbance, Initial, SimConfig
from sitl.loop import SimLoop
from sitl.plant import Plant

#: MSE_position measured offline (seed 0) and the bound the tests hold it to (+10 %).
MEASURED_MSE_POSITION = {"square": 0.0790, "circle": 0.0742}
MARGIN = 1.10
OFF = Disturbance(kind="off")


def hovering(configuration: str = "X", d1: Disturbance = OFF) -> tuple[Plant, Autopilot,
                                                                         SimLoop]:
    plant = Plant(SimConfig(d1=d1, d2=OFF,
                            initial=Initial(position=(0.0, 0.0, 2.0),
                                            configuration=configuration)))
    autopilot = Autopilot(controller="pid", sigma0=plant.state[16:20].copy())
    autopilot.arm()
    return plant, autopilot, SimLoop(plant, autopilot)


def test_the_defaults_are_px4s() -> None:
    """realism-and-link.md §7 (PX4's gain, attitude and rate parameter files)."""
    p = ParamTable(onboard_specs())
    px4 = {
        "MPC_XY_P": 0.95, "MPC_Z_P": 1.0, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4,
        "MPC_XY_VEL_D_ACC": 0.2, "MPC_Z_VEL_P_ACC": 4.0, "MPC_Z_VEL_I_ACC": 2.0,
        "MPC_Z_VEL_D_ACC": 0.0, "MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8,
        "MC_YAW_WEIGHT": 0.4, "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0,
        "MC_YAWRATE_MAX": 200.0, "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2,
        "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_FF": 0.0, "MC_ROLLRATE_K": 1.0,
        "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
        "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_RR_INT_LIM": 0.3,
        "MC_PR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3, "MPC_TILTMAX_AIR": 45.0,
        "MPC_THR_MIN": 0.12, "MPC_THR_MAX": 1.0, "MPC_THR_XY_MARG": 0.3, "MPC_VELD_LP": 5.0,
    }
    for name, value in px4.items():
        assert p[name] == value, name


def test_a_unit_of_normalised_torque_is_what_px4s_allocator_makes_of_it_in_x() -> None:
    """ControlAllocationPseudoInverse on this X quad: roll/pitch moves every rotor by
    1/sqrt(2) of its full thrust (torque 4 l T_max / sqrt 2), yaw by all of it (4 k_d w^2)."""
    af = Airframe()
    _, J, _ = frame_at(CONFIG_BY_NAME["X"].sigma, af)
    torque = unit_torque_acceleration(af.packed()) * np.diag(J)
    arm = af.a / 2 + af.d / math.sqrt(2)  # rotor offset from each axis in X
    t_max = af.b * af.omega_max**2
    assert torque[0] == pytest.approx(4 * arm * t_max / math.sqrt(2), rel=1e-9)
    assert torque[1] == pytest.approx(torque[0], rel=1e-12)
    assert torque[2] == pytest.approx(4 * af.k_d * af.omega_max**2, rel=1e-9)


def test_the_torque_is_the_believed_inertia_times_one_angular_acceleration() -> None:
    """Same errors, X against H (J_xx ten times smaller): the same angular acceleration."""
    af = Airframe()
    x = np.zeros(24)
    x[2], x[6], x[11] = 2.0, 0.05, 0.2  # roll and yaw-rate errors
    ref = np.zeros(REF_LEN)
    ref[2] = 2.0
    wdot = {}
    for config in ("X", "H"):
        x[16:20] = CONFIG_BY_NAME[config].sigma
        _, J, _ = frame_at(x[16:20], af)
        ctl = make_controller("pid", ParamTable(onboard_specs()), af.packed())
        u = np.zeros(4)
        ctl.compute(1e-3, x, ref, J, 0.0, False, u)
        wdot[config] = np.linalg.solve(J, u[1:4])
    assert wdot["H"] == pytest.approx(wdot["X"], rel=1e-12)
    assert abs(wdot["X"][0]) > 1.0


@pytest.mark.parametrize("configuration", ["H", "T", "O"])
def test_every_configuration_has_the_rate_loop_of_x(configuration: str) -> None:
    """A 0.1 rad roll released in a hover: the roll's history in H, T, O is X's within 1 %
    of the step (only the small gyroscopic and coupling terms differ)."""
    history = {}
    for config in ("X", configuration):
        plant, _, loop = hovering(config)
        plant.state[6] = 0.1
        roll = []
        for _ in range(1000):
            loop.tick()
            roll.append(plant.state[6])
        assert not plant.crashed
        history[config] = np.array(roll)
    assert np.max(np.abs(history[configuration] - history["X"])) < 1e-3
    assert abs(history["X"][-1]) < 0.015  # and the roll has come back


@pytest.mark.parametrize("axis", [0, 2])
def test_the_velocity_integral_takes_out_a_constant_disturbance(axis: int) -> None:
    """0.5 m/s^2 on x (or z): after 40 s the error is below a millimetre and the integral
    holds -d. (x and z together would leave 3 cm on x: PX4's horizontal anti-windup
    compares the set point with the thrust's horizontal share, which the vertical
    correction scales.)"""
    amplitude = [0.0, 0.0, 0.0]
    amplitude[axis] = 0.5
    plant, autopilot, loop = hovering(d1=Disturbance(kind="constant", amplitude=amplitude))
    for _ in range(40_000):
        loop.tick()
    assert not plant.crashed
    assert abs(plant.state[axis] - (0.0, 0.0, 2.0)[axis]) < 1e-3
    assert autopilot.controller.diag[5 + axis] == pytest.approx(-0.5, rel=0.01)


def test_a_step_of_the_position_reference_is_flown_within_the_tilt_limit() -> None:
    """Hovering, the reference jumps 8 m ahead (no smoothing; the flight modes' velocity
    limits are not the position loop's): tilt within MPC_TILTMAX_AIR plus 3 deg, never the
    wrong way, altitude within 15 cm, there within 10 cm after 25 s."""

    class Point:
        def update(self, t_us: int, state: np.ndarray, ref: np.ndarray) -> None:
            ref[:] = 0.0
            ref[0:3] = (8.0, 0.0, 2.0)

    plant, autopilot, loop = hovering()
    autopilot.guidance = Point()
    tilt, min_x, dz = 0.0, 0.0, 0.0
    for _ in range(25_000):
        loop.tick()
        s = plant.state
        tilt = max(tilt, math.degrees(math.acos(math.cos(s[6]) * math.cos(s[7]))))
        min_x, dz = min(min_x, s[0]), max(dz, abs(s[2] - 2.0))
    assert not plant.crashed
    assert tilt <= autopilot.params["MPC_TILTMAX_AIR"] + 3.0
    assert min_x > -0.05 and dz < 0.15
    assert plant.state[0] == pytest.approx(8.0, abs=0.1)


def test_on_the_ground_it_does_not_tilt() -> None:
    """Standing, armed, the reference 1 m aside on the ground: no desired tilt, no integral."""
    plant = Plant(SimConfig(d1=OFF, d2=OFF))
    autopilot = Autopilot(controller="pid", sigma0=plant.state[16:20].copy())

    class Aside:
        def update(self, t_us: int, state: np.ndarray, ref: np.ndarray) -> None:
            ref[:] = 0.0
            ref[0] = 1.0

    autopilot.guidance = Aside()
    autopilot.arm()
    loop = SimLoop(plant, autopilot)
    for _ in range(500):
        loop.tick()
        assert autopilot.last.grounded
        assert autopilot.controller.diag[D_ATT:D_ATT + 2] == pytest.approx([0.0, 0.0],
                                                                          abs=1e-12)
    assert np.all(autopilot.controller.diag[5:7] == 0.0)  # horizontal velocity integral
    assert abs(plant.state[0]) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["square", "circle"])
def test_the_paper_scenarios_are_flown_within_the_stated_error(offline_flights,
                                                               scenario) -> None:
    flight = offline_flights[scenario, "pid"]
    assert not flight.result.crashed
    assert flight.metrics["mse_position"] <= MARGIN * MEASURED_MSE_POSITION[scenario]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["square", "circle"])
def test_its_disturbance_response_is_the_linear_theory_of_px4s_loops(offline_flights,
                                                                      scenario) -> None:
    """d1 = 0.5 sin(0.5 t) per axis. With position P, velocity PID (D on the measured
    acceleration) and the feed-forwards, the error per axis is e/d = s / ((1 + K_vd) s^3 +
    K_vp s^2 + (K_vp K_p + K_vi) s + K_vi K_p): a sine of |e/d(0.5j)| 0.5, mean square half its
    square (x, y 0.0379 m^2, z 0.0034). Measured within 15 % (the attitude loop's lag, the
    D term's 5 Hz filter and the start-up transient are left out of the theory)."""
    p = ParamTable(onboard_specs())
    m = offline_flights[scenario, "pid"].metrics
    for axis, kind in (("x", "XY"), ("y", "XY"), ("z", "Z")):
        kp, kvp = p[f"MPC_{kind}_P"], p[f"MPC_{kind}_VEL_P_ACC"]
        kvi, kvd = p[f"MPC_{kind}_VEL_I_ACC"], p[f"MPC_{kind}_VEL_D_ACC"]
        s = 0.5j
        gain = abs(s / ((1 + kvd) * s**3 + kvp * s**2 + (kvp * kp + kvi) * s + kvi * kp))
        assert m[f"mse_{axis}"] == pytest.approx((0.5 * gain) ** 2 / 2, rel=0.15), axis
