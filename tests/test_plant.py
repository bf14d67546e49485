"""The simulated vehicle (sitl.plant): hover, conservation laws of the free rigid body, free
fall, the ground, crash detection, the servos driven by the autopilot's PID, the optional motor
lag and the disturbance profiles.

Every run here is a few thousand RK4 steps of 1 ms; bounds are stated beside each assertion.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from autopilot.airframe import Airframe, frame_at, mass_properties
from autopilot.morphing import FoldState, MorphingManager
from autopilot.vehicle import Autopilot
from autopilot.wire import CONFIG_BY_NAME, SIGMA_MAX, SIGMA_MIN
from sitl.config import Actuators, Disturbance, Fidelity, Initial, SimConfig
from sitl.plant import STATUS_CRASHED, STATUS_FLYING, STATUS_GROUND, Plant, disturbance_at
from sitl.sensors import PaperSensors

OFF = Disturbance(kind="off")
DT_US = 1000
#: The airframe without translational drag and rotational friction.
FRICTIONLESS = Airframe().replace(k_df_x=0.0, k_df_y=0.0, k_df_z=0.0,
                                  k_af_x=0.0, k_af_y=0.0, k_af_z=0.0)


def quiet(**kw) -> SimConfig:
    """A world without disturbances."""
    return SimConfig(d1=OFF, d2=OFF, **kw)


def fly(plant: Plant, cmd: np.ndarray, ticks: int, t0_us: int = 0) -> list[np.ndarray]:
    """Step the plant ``ticks`` times under a fixed command; the states after each step."""
    out = []
    for k in range(ticks):
        plant.step(t0_us + k * DT_US, DT_US, cmd)
        out.append(plant.state.copy())
    return out


def rot_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-world rotation of the paper's eq. (9), R = Rz(psi) Ry(theta) Rx(phi)."""
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    return rz @ ry @ rx


# --- hover and free flight -----------------------------------------------------------------------


@pytest.mark.parametrize("name", list(CONFIG_BY_NAME))
def test_hover_at_the_hover_speeds_stays_put(name: str) -> None:
    """Starting in the air the rotors spin at the hover speeds (sqrt(mg/4b) = 300.7 rad/s in
    X); holding them, the vehicle drifts less than 1e-8 m and 1e-9 rad in 5 s (rounding only;
    an error in a rotor's lever arm of 1e-6 m would tip it by far more)."""
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 1.0), configuration=name)))
    assert plant.status == STATUS_FLYING
    if name == "X":
        hover = math.sqrt(plant.config.airframe.mass * 9.81 / (4 * plant.config.airframe.b))
        assert plant.state[12:16] == pytest.approx([hover] * 4, rel=1e-12)
    s0 = plant.state.copy()
    cmd = np.zeros(8)
    cmd[:4] = plant.state[12:16]
    fly(plant, cmd, 5000)
    assert plant.status == STATUS_FLYING
    assert np.max(np.abs(plant.state[0:6] - s0[0:6])) < 1e-8
    assert np.max(np.abs(plant.state[6:12])) < 1e-9


def test_free_rigid_body_keeps_energy_and_angular_momentum() -> None:
    """Rotors off, no drag nor friction, no disturbance, arms at the non-mirror T->O midpoint
    (J has a product of inertia, so x_b and y_b are not principal axes), spinning about a
    non-principal axis: over 10 s of 1 ms RK4, the rotational energy 1/2 Omega.J Omega and the
    world-frame angular momentum R(eta) J Omega stay within 1e-9 relative (RK4's local error at
    |Omega| dt = 3e-3 is ~1e-14 a step). Gravity cannot be switched off (the airframe refuses
    g = 0) and exerts no torque about the CoG: the body starts 1000 m up and falls freely."""
    plant = Plant(quiet(airframe=FRICTIONLESS, initial=Initial(position=(0.0, 0.0, 1000.0))))
    sigma = 0.5 * (np.array(CONFIG_BY_NAME["T"].sigma) + np.array(CONFIG_BY_NAME["O"].sigma))
    plant.state[16:20] = sigma
    plant.state[9:12] = (0.5, -0.3, 3.0)
    _, J, _ = frame_at(sigma, FRICTIONLESS)
    assert abs(J[0, 1]) > 1e-4  # really not principal
    omega0 = plant.state[9:12].copy()
    e0 = 0.5 * omega0 @ J @ omega0
    l0 = rot_zyx(*plant.state[6:9]) @ J @ omega0
    worst_e = worst_l = 0.0
    tumbled = 0.0
    for s in fly(plant, np.zeros(8), 10_000):
        w = s[9:12]
        worst_e = max(worst_e, abs(0.5 * w @ J @ w - e0) / e0)
        l_world = rot_zyx(*s[6:9]) @ J @ w
        worst_l = max(worst_l, np.linalg.norm(l_world - l0) / np.linalg.norm(l0))
        tumbled = max(tumbled, np.linalg.norm(w - omega0))
    assert plant.status == STATUS_FLYING
    assert np.array_equal(plant.state[16:20], sigma)  # the arms did not move
    assert tumbled > 0.3  # the body rates did change: the test is not trivially true
    assert worst_e < 1e-9
    assert worst_l < 1e-9


def test_rotational_friction_only_dissipates() -> None:
    """K_af Omega|Omega| (model-spec §5.1): energy falls monotonically for any sign of rate."""
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 1000.0))))
    plant.state[9:12] = (-4.0, 3.0, -5.0)
    _, J, _ = frame_at(plant.state[16:20], plant.config.airframe)
    energies = [0.5 * s[9:12] @ J @ s[9:12] for s in fly(plant, np.zeros(8), 2000)]
    assert np.all(np.diff(energies) < 0)


def test_free_fall_matches_g_t_squared_over_two() -> None:
    """RK4 integrates the constant acceleration exactly: 1e-9 m after 2 s."""
    plant = Plant(quiet(airframe=FRICTIONLESS, initial=Initial(position=(1.0, -2.0, 100.0))))
    states = fly(plant, np.zeros(8), 2000)
    g = FRICTIONLESS.g
    for k in (0, 499, 1999):
        t = (k + 1) * 1e-3
        assert states[k][2] == pytest.approx(100.0 - 0.5 * g * t * t, abs=1e-9)
        assert states[k][5] == pytest.approx(-g * t, abs=1e-9)
        assert states[k][0:2] == pytest.approx([1.0, -2.0], abs=1e-12)


def test_constant_disturbance_accelerates_the_hovering_vehicle() -> None:
    """d1 is an acceleration [m/s^2] (model-spec §8): 0.5 on x moves a hovering X 0.25 m in 1 s."""
    cfg = SimConfig(airframe=FRICTIONLESS, d1=Disturbance(kind="constant", amplitude=(0.5, 0, 0)),
                    d2=OFF, initial=Initial(position=(0.0, 0.0, 1.0)))
    plant = Plant(cfg)
    cmd = np.zeros(8)
    cmd[:4] = plant.state[12:16]
    fly(plant, cmd, 1000)
    assert plant.state[0] == pytest.approx(0.25, abs=1e-9)
    assert plant.state[3] == pytest.approx(0.5, abs=1e-9)
    assert plant.state[2] == pytest.approx(1.0, abs=1e-9)


# --- the ground and crashes ----------------------------------------------------------------------


def test_vehicle_rests_on_the_ground_with_rotors_off() -> None:
    """The default world (sinusoidal disturbances on) starts at rest on the ground; it stays
    there: z never below 0, and static friction holds it where it is (it used to creep by
    d dt^2 / 2 a step, 0.25 mm/s, before the ground also held x, y and yaw)."""
    plant = Plant()
    assert plant.status == STATUS_GROUND and plant.on_ground
    for s in fly(plant, np.zeros(8), 3000):
        assert s[2] == 0.0
        assert np.array_equal(s[0:2], np.zeros(2)) and s[8] == 0.0
        assert np.array_equal(s[3:8], np.zeros(5)) and np.array_equal(s[9:12], np.zeros(3))
    assert plant.status == STATUS_GROUND


def test_landing_at_moderate_speed_rests_without_passing_through() -> None:
    """Dropped from 0.1 m at 1 m/s down, rotors off: touches down at ~1.7 m/s and rests."""
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 0.1), velocity=(0.0, 0.0, -1.0))))
    states = fly(plant, np.zeros(8), 1000)
    assert min(s[2] for s in states) >= 0.0
    assert plant.status == STATUS_GROUND
    assert not plant.crashed
    assert plant.state[2] == 0.0 and np.array_equal(plant.state[3:6], [0.0, 0.0, 0.0])


def test_landing_under_thrust_rests_and_can_take_off_again() -> None:
    """A slow descent with slightly less than hover thrust settles on the ground; full
    thrust then lifts it off again (the ground does not hold the vehicle down)."""
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 0.2), velocity=(0.0, 0.0, -0.5))))
    cmd = np.zeros(8)
    cmd[:4] = 0.97 * plant.state[12:16]
    states = fly(plant, cmd, 2000)
    assert min(s[2] for s in states) >= 0.0
    assert plant.status == STATUS_GROUND and plant.state[2] == 0.0
    cmd[:4] = 400.0
    fly(plant, cmd, 500, t0_us=2_000_000)
    assert plant.status == STATUS_FLYING and plant.state[2] > 0.1


@pytest.mark.parametrize(("v_touch", "crash"), [(2.5, False), (3.5, True)])
def test_impact_speed_threshold(v_touch: float, crash: bool) -> None:
    """Touching down faster than 3 m/s is a crash, slower is a landing."""
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 1e-4), velocity=(0, 0, -v_touch))))
    fly(plant, np.zeros(8), 50)
    assert plant.crashed is crash
    assert plant.status == (STATUS_CRASHED if crash else STATUS_GROUND)


def test_hard_impact_is_a_crash_with_a_reason_and_the_wreck_stays_put() -> None:
    """Falling 2 m with the rotors off hits at sqrt(2 g 2) = 6.3 m/s."""
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 2.0))))
    statuses = [plant.step(k * DT_US, DT_US, np.zeros(8)) for k in range(1000)]
    assert STATUS_CRASHED in statuses
    assert plant.crashed
    assert "hit the ground" in plant.crash_reason
    speed = float(plant.crash_reason.split(" at ")[1].split(" m/s")[0])
    assert speed == pytest.approx(math.sqrt(2 * 9.81 * 2.0), abs=0.1)
    wreck = plant.state.copy()
    assert plant.step(1_000_000, DT_US, np.full(8, 300.0)) == STATUS_CRASHED
    assert np.array_equal(plant.state, wreck)


def test_touching_down_tilted_is_a_crash() -> None:
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 0.01))))
    plant.state[6] = math.radians(75.0)
    fly(plant, np.zeros(8), 200)
    assert plant.crashed
    assert "tilt 75 deg" in plant.crash_reason


@pytest.mark.parametrize(("where", "cause"), [("all", "rotor 1 speed = nan rad/s"),
                                              ("rotor", "rotor 2 speed = nan rad/s"),
                                              ("servo", "arm 3 rate = nan rad/s")])
def test_nan_command_is_a_detected_crash_not_an_exception(where: str, cause: str) -> None:
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 2.0))))
    cmd = np.zeros(8)
    cmd[:4] = plant.state[12:16]
    if where == "all":
        cmd[:] = np.nan
    elif where == "rotor":
        cmd[1] = np.nan
    else:
        cmd[6] = np.nan
    assert plant.step(0, DT_US, cmd) == STATUS_CRASHED
    assert plant.crashed
    assert plant.crash_reason == f"Numerical failure t=0.001 s: {cause}"
    assert np.all(np.isfinite(plant.state))  # the wreck is finite
    assert plant.step(DT_US, DT_US, np.zeros(8)) == STATUS_CRASHED  # and it stays so


def test_infinite_rotor_command_is_clipped_to_omega_max() -> None:
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 2.0))))
    cmd = np.zeros(8)
    cmd[:4] = np.inf
    assert plant.step(0, DT_US, cmd) == STATUS_FLYING
    assert np.array_equal(plant.state[12:16], [500.0] * 4)


# --- actuators ----------------------------------------------------------------------------------


def _servo_step(target: str) -> tuple[np.ndarray, MorphingManager, np.ndarray]:
    """Arms from X to ``target`` as a set-point step, through the autopilot (disarmed: rotors
    off), its morphing manager and servo PIDs (Table 3) driving the plant's servos; the arm
    angles and rates after each tick."""
    plant = Plant()
    autopilot = Autopilot(sigma0=plant.state[16:20].copy())
    manager = autopilot.morphing
    sensors = PaperSensors(plant, autopilot.sensors)
    assert manager.request(0, CONFIG_BY_NAME[target].id, 0.0) is None
    history = []
    for k in range(1500):
        sensors.sample(k * DT_US)
        plant.step(k * DT_US, DT_US, autopilot.step(k * DT_US))
        history.append(plant.state[16:24].copy())
    return np.array(history), manager, np.array(CONFIG_BY_NAME[target].sigma)


@pytest.mark.parametrize("target", ["H", "T", "Y"])
def test_servo_step_of_a_quarter_turn_settles_within_2_percent_in_0_3_s(target: str) -> None:
    """model-spec §6: the paper's PID on K_s/(s(tau_s s + 1)) with a 6 V limit; each moving arm
    turns by pi/4 (T drives arms 1 and 4 onto the 0 stop)."""
    history, manager, goal = _servo_step(target)
    sigma, rate = history[:, :4], history[:, 4:]
    start = np.array(CONFIG_BY_NAME["X"].sigma)
    moving = np.abs(goal - start) > 0
    assert np.abs(goal - start)[moving] == pytest.approx([math.pi / 4] * moving.sum())
    outside = np.any(np.abs(sigma[:, moving] - goal[moving]) > 0.02 * math.pi / 4, axis=1)
    settle_s = (np.nonzero(outside)[0][-1] + 1) * 1e-3
    assert settle_s < 0.3
    assert settle_s > 0.1  # the 6 V limit caps the arm rate at 6 rad/s: pi/4 takes >= 0.13 s
    assert sigma.min() >= SIGMA_MIN and sigma.max() <= SIGMA_MAX
    assert np.abs(rate).max() <= 6.0 + 1e-9
    assert np.all(sigma[:, ~moving] == start[~moving])  # the other arms did not move
    assert manager.state is FoldState.DONE and manager.current_config == CONFIG_BY_NAME[target].id


def test_servo_travel_to_the_far_stop_stays_within_0_and_pi() -> None:
    history, manager, goal = _servo_step("O")
    assert history[:, :4].max() <= SIGMA_MAX
    assert history[-1, :4] == pytest.approx(goal, abs=0.02)
    assert manager.state is FoldState.DONE


def test_rotors_follow_the_command_at_once_by_default() -> None:
    plant = Plant(quiet(initial=Initial(position=(0.0, 0.0, 50.0))))
    cmd = np.zeros(8)
    cmd[:4] = (100.0, 200.0, 300.0, 400.0)
    plant.step(0, DT_US, cmd)
    assert np.array_equal(plant.state[12:16], cmd[:4])


def test_optional_motor_lag_is_a_first_order_response() -> None:
    """motor_tau 0.03 s (model-spec §6): from hover 300.7 rad/s to a 400 rad/s command,
    w(t) = 400 - (400 - w0) exp(-t / tau) within 1e-6 rad/s; a command above w_max tends to
    w_max."""
    tau = 0.03
    plant = Plant(quiet(actuators=Actuators(motor_tau=tau),
                        initial=Initial(position=(0.0, 0.0, 500.0))))
    w0 = plant.state[12:16].copy()
    cmd = np.zeros(8)
    cmd[:4] = 400.0
    states = fly(plant, cmd, 150)
    for k in (9, 29, 59, 89, 149):
        t = (k + 1) * 1e-3
        expected = 400.0 - (400.0 - w0) * math.exp(-t / tau)
        assert states[k][12:16] == pytest.approx(expected, abs=1e-6)
    cmd[:4] = 900.0
    states = fly(plant, cmd, 500, t0_us=150_000)
    assert max(s[12:16].max() for s in states) <= 500.0
    assert states[-1][12:16] == pytest.approx([500.0] * 4, abs=1e-3)


# --- disturbances --------------------------------------------------------------------------------


def _profile(cfg: SimConfig, seconds: float = 60.0) -> np.ndarray:
    plant = Plant(cfg)
    return np.array([plant.disturbance(t) for t in range(0, int(seconds * 1e6), 50_000)])


def test_disturbance_off_is_zero() -> None:
    assert np.array_equal(_profile(quiet()), np.zeros((1200, 6)))


def test_constant_disturbance_is_constant() -> None:
    cfg = SimConfig(d1=Disturbance(kind="constant", amplitude=(0.5, 0.0, -0.2)),
                    d2=Disturbance(kind="constant", amplitude=(0.0, 0.01, 0.0)))
    d = _profile(cfg)
    assert np.array_equal(d, np.broadcast_to([0.5, 0.0, -0.2, 0.0, 0.01, 0.0], d.shape))


def test_default_disturbance_is_the_specs_sinusoid() -> None:
    """model-spec §8: d1 = 0.5 sin(0.5 t) [1, 1, 1], d2 = 0.01 sin(0.5 t) [1, 1, 1]."""
    plant = Plant()
    for t in (0.0, 1.0, 3.3, 17.0):
        s = math.sin(0.5 * t)
        assert plant.disturbance(round(t * 1e6)) == pytest.approx([0.5 * s] * 3 + [0.01 * s] * 3,
                                                                   abs=1e-15)


def test_disturbance_is_the_sum_of_its_sinusoids_bit_for_bit() -> None:
    """Columns of one frequency and phase (one sine for six) and mixed columns, zeros of both
    signs among them: each component the sum of its own terms in order, the same bits."""
    rng = np.random.default_rng(7)
    terms = rng.normal(size=(3, 6, 4))
    terms[1:, :, 0] = [[0.5], [0.0]]  # the paper's: all six share sin(0.5 t)
    terms[1, :, 1] = 0.5  # one frequency, six phases
    terms[1:, :, 2] = [[0.0], [math.pi / 2]]  # constants
    terms[1, ::2, 3], terms[2, :, 3] = -0.0, 0.0  # zero arguments of both signs
    terms[0, 1, 1] = terms[0, 4, 0] = 0.0  # terms off
    out = np.empty(6)
    for t in (0.0, 0.001, 1.2345, 59.999, math.nan):
        disturbance_at(t, terms, out)
        want = np.zeros(6)
        for k in range(6):
            for j in range(4):
                if terms[0, k, j] != 0.0:
                    want[k] += terms[0, k, j] * math.sin(terms[1, k, j] * t + terms[2, k, j])
        assert out.tobytes() == want.tobytes(), t


def test_the_plants_frame_keeps_still_arms_and_is_mass_properties_bit_for_bit() -> None:
    """The frame cached in the workspace, arms moving one, two or all at a time (the still
    ones keep their directions), zeros of both signs: each time mass_properties' own bits."""
    from sitl.plant import _F_COG, _F_J, _F_LEN, _F_OF, _F_R, _frame

    af = Airframe(body_x=0.004, inertia_factor=1.1).packed()
    ws = np.zeros(_F_LEN)
    sigma = np.array(CONFIG_BY_NAME["X"].sigma, dtype=np.float64)
    rng = np.random.default_rng(5)
    for step in range(40):
        moving = [step % 4] if step < 12 else rng.choice(4, size=1 + step % 4, replace=False)
        sigma[moving] += rng.normal(0.0, 0.05, size=len(moving))
        if step == 20:
            sigma[1] = -0.0 if sigma[1] == 0.0 else 0.0
        _frame(sigma, 0, af, ws, 0)
        cog, J, r = np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3))
        mass_properties(sigma, af, cog, J, r)
        assert ws[_F_COG:_F_J].tobytes() == cog.tobytes(), step
        assert ws[_F_J:_F_R].tobytes() == J.tobytes(), step
        assert ws[_F_R:_F_OF].tobytes() == r.tobytes(), step


def test_random_disturbance_is_seeded_bounded_and_smooth() -> None:
    random = Disturbance(kind="random", amplitude=(0.5, 0.5, 0.2), omega_max=1.0)
    cfg = SimConfig(d1=random, d2=OFF, seed=3)
    a, b = _profile(cfg), _profile(cfg)
    assert np.array_equal(a, b)  # same seed, same numbers
    other = _profile(SimConfig(d1=random, d2=OFF, seed=4))
    assert not np.allclose(a, other, atol=1e-3)  # another seed, other numbers
    bound = np.array([0.5, 0.5, 0.2])
    assert np.all(np.abs(a[:, :3]) <= bound + 1e-12)  # amplitudes share the per-axis bound
    assert np.all(a[:, 3:] == 0.0)
    assert np.all(np.std(a[:, :3], axis=0) > 0.1 * bound)  # it does vary
    # bounded derivative (Assumption 1): |d'| <= amplitude * omega_max
    rate = np.abs(np.diff(a[:, :3], axis=0)) / 0.05
    assert np.all(rate <= bound * 1.0 + 1e-9)


# --- optional fidelity terms ---------------------------------------------------------------------


def _mass_points(sigma: np.ndarray, rates: np.ndarray, af: Airframe
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vehicle as point masses with the exact mass, first and second moments of model-spec
    §3.1 (the box as 8 points at +-a/(2 sqrt 3), each rod as its 2-point Gauss quadrature):
    masses, body-frame positions and velocities relative to the body, from the arm angles and
    rates alone (an independent check of the plant's J(sigma), J' and arm momentum)."""
    masses, pos, vel = [], [], []
    e = 1.0 / (2.0 * math.sqrt(3.0))
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sz in (-1, 1):
                masses.append(af.m_body / 8)
                pos.append((sx * e * af.a, sy * e * af.a, sz * e * af.h_body))
                vel.append((0.0, 0.0, 0.0))
    corners = af.a * np.array([[0.5, -0.5], [0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5]])
    zero = np.array([-0.5, 0.0, 0.5, 1.0]) * math.pi
    for i in range(4):
        ang = zero[i] + sigma[i]
        u, v = np.array([math.cos(ang), math.sin(ang), 0.0]), np.array([-math.sin(ang),
                                                                         math.cos(ang), 0.0])
        c = np.array([*corners[i], 0.0])
        masses.append(af.m_servo)
        pos.append(c)
        vel.append(np.zeros(3))
        for rho in (0.5 - e, 0.5 + e):
            masses.append(af.m_arm / 2)
            pos.append(c + rho * af.d * u)
            vel.append(rho * af.d * rates[i] * v)
        masses.append(af.m_motor)
        pos.append(c + af.d * u + np.array([0.0, 0.0, af.h_motor]))
        vel.append(af.d * rates[i] * v)
    return np.array(masses), np.array(pos, dtype=float), np.array(vel, dtype=float)


def _angular_momentum(state: np.ndarray, af: Airframe) -> np.ndarray:
    """The vehicle's angular momentum about its CoG, world axes (rotors off)."""
    m, r, v = _mass_points(state[16:20], state[20:24], af)
    cog, cog_v = m @ r / m.sum(), m @ v / m.sum()
    rel = r - cog
    w = state[9:12]
    body = np.sum(m[:, None] * np.cross(rel, np.cross(w, rel) + v - cog_v), axis=0)
    return rot_zyx(*state[6:9]) @ body


@pytest.mark.parametrize("h_motor", [0.0, 0.03])
@pytest.mark.parametrize("goal", [3.0, math.pi])
def test_angular_momentum_is_conserved_in_free_space_over_a_fold(goal: float,
                                                                h_motor: float) -> None:
    """model-spec §3.6: T->O-like, all arms counter-clockwise by 2.14-3 rad, with arm_momentum
    and inertia_rate on, in free space (rotors off, no friction), the body tumbling at
    (0.3, -0.2, 0.5) rad/s; at every step the angular momentum about the CoG in world axes,
    summed over point masses independent of the plant's code, stays within 0.2 % of the peak
    arm momentum of its start. goal = pi ends at the servo stop, whose impulse must hand the
    arms' momentum to the body (without it the body kept spinning at -6 rad/s); h_motor: the
    rotors above the arms' plane give the arm momentum x and y parts."""
    af = FRICTIONLESS.replace(h_motor=h_motor)
    cfg = quiet(airframe=af, fidelity=Fidelity(arm_momentum=True, inertia_rate=True),
                initial=Initial(position=(0.0, 0.0, 1000.0), configuration="T"))
    plant = Plant(cfg)
    plant.state[9:12] = (0.3, -0.2, 0.5)
    plant.state[12:16] = 0.0
    autopilot = Autopilot(airframe=af, sigma0=plant.state[16:20].copy())  # disarmed
    # a set-point step on all arms at once (no configuration has them all at ``goal``)
    autopilot.morphing.sigma_setpoint[:] = goal
    sensors = PaperSensors(plant, autopilot.sensors)
    l0 = _angular_momentum(plant.state, af)
    worst, peak = 0.0, 0.0
    for k in range(2000):
        sensors.sample(k * DT_US)
        cmd = autopilot.step(k * DT_US).copy()
        cmd[0:4] = 0.0  # rotors off: free space
        plant.step(k * DT_US, DT_US, cmd)
        worst = max(worst, float(np.linalg.norm(_angular_momentum(plant.state, af) - l0)))
        m, r, v = _mass_points(plant.state[16:20], plant.state[20:24], af)
        peak = max(peak, float(np.linalg.norm(np.sum(m[:, None] * np.cross(r, v), axis=0))))
    assert np.abs(plant.state[16:20] - goal).max() < 0.02  # the arms got there
    assert np.abs(plant.state[20:24]).max() < 1e-2  # and have stopped
    assert peak > 0.05  # the arms did carry momentum
    assert worst < 2e-3 * peak, (worst, peak)


def test_the_arm_term_without_j_prime_is_refused() -> None:
    """arm_momentum alone broke the conservation law (the body ended T->O spinning at +2.59
    rad/s): the configuration is refused with the reason."""
    with pytest.raises(ValueError, match="inertia_rate"):
        Fidelity(arm_momentum=True)


def test_disturbance_clock_restarts_at_the_first_arming() -> None:
    """A flight feels the same d(t) whenever it starts: the loop restarts the disturbance
    clock when the vehicle first arms (once), so d at arming + t equals d(t) of an offline run
    that arms at 0."""
    from autopilot.vehicle import Autopilot
    from sitl.loop import SimLoop

    plant = Plant()
    autopilot = Autopilot(sigma0=plant.state[16:20].copy())
    loop = SimLoop(plant, autopilot)
    reference = Plant().disturbance(2_000_000)
    for _ in range(1500):
        loop.tick()
    assert plant.disturbance(1_500_000)[0] != 0.0  # running from boot meanwhile
    autopilot.arm()
    loop.tick()
    assert plant.disturbance_origin_us == 1_500_000
    assert np.array_equal(plant.disturbance(3_500_000), reference)
    autopilot.disarm()
    autopilot.arm()
    loop.tick()
    assert plant.disturbance_origin_us == 1_500_000  # only the first arming


def test_drag_acts_on_the_air_relative_velocity() -> None:
    """The plant's drag is K_df (v - v_wind): hovering in a 10 m/s wind (ext), the vehicle
    is pushed downwind at K_df 10 / m per axis; moving with the wind, it feels no drag."""
    from sitl.plant import EXT_WIND

    cfg = quiet(initial=Initial(position=(0.0, 0.0, 10.0)))
    af = cfg.airframe
    plant = Plant(cfg)
    hover = np.concatenate([plant.state[12:16], np.zeros(4)])
    plant.ext[EXT_WIND:EXT_WIND + 3] = (10.0, -4.0, 2.0)
    fly(plant, hover, 100)
    expected = np.array([af.k_df_x * 10.0, -af.k_df_y * 4.0, af.k_df_z * 2.0]) / af.mass
    assert plant.state[3:6] / 0.1 == pytest.approx(expected, rel=1e-3)
    moving = Plant(replace(cfg, initial=Initial(position=(0.0, 0.0, 10.0),
                                                velocity=(10.0, -4.0, 2.0))))
    moving.ext[EXT_WIND:EXT_WIND + 3] = (10.0, -4.0, 2.0)
    fly(moving, hover, 100)
    assert moving.state[3:6] == pytest.approx([10.0, -4.0, 2.0], abs=1e-12)


# --- the frame kept in the workspace -------------------------------------------------------------


def test_the_frame_kept_in_the_workspace_follows_the_arms() -> None:
    """derivatives() evaluates the frame only when the arm angles change: with J' on, a
    workspace that last held other angles (and another J') gives the bits of a fresh one, and
    so does one warm with these very angles; a reset makes the next step evaluate it again."""
    from sitl.plant import _W_LEN, derivatives

    plant = Plant(quiet(fidelity=Fidelity(inertia_rate=True, arm_momentum=True)))
    _, af, pp, _, ext, _ = plant.kernel_arrays()
    cmd, dist = np.array([300.0, 310.0, 290.0, 305.0, 0.5, -0.5, 1.0, 0.0]), np.zeros(6)
    states = []
    for config, rate in (("X", 0.0), ("H", 0.7), ("X", -0.3)):
        s = plant.state.copy()
        s[9:12], s[16:20], s[20:24] = (0.1, -0.2, 0.3), CONFIG_BY_NAME[config].sigma, rate
        states.append(s)

    def fresh(s: np.ndarray) -> bytes:
        ds = np.zeros_like(s)
        derivatives(s, cmd, dist, ext, af, pp, np.zeros(_W_LEN), ds)
        return ds.tobytes()

    warm = np.zeros(_W_LEN)
    for s in (*states, *states):
        ds = np.zeros_like(s)
        derivatives(s, cmd, dist, ext, af, pp, warm, ds)
        assert ds.tobytes() == fresh(s)
    assert fresh(states[0]) != fresh(states[2])  # the arm rates matter (J', arm momentum)

    aloft, still = Initial(position=(0.0, 0.0, 10.0)), np.concatenate((cmd[:4], np.zeros(4)))
    heavy = Plant(quiet(airframe=Airframe().replace(m_motor=0.09), initial=aloft))
    fly(heavy, still, 1)
    heavy.af[:] = Airframe().packed()  # not a thing a flight does: only reset() may notice it
    heavy.reset()
    fly(heavy, still, 20)
    ref = Plant(quiet(initial=aloft))
    fly(ref, still, 20)
    assert heavy.state.tobytes() == ref.state.tobytes()
    assert np.abs(ref.state[9:12]).max() > 0.01  # the rotors' torques turn it: J counts
