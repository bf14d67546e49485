"""The morphing frame's geometry (autopilot.airframe): rotor positions, CoG, inertia J(sigma)
and allocation matrix against the numbers of model-spec §2-§4, an independent point-cloud
computation of the inertia, and the validation of the airframe parameters.

Tolerances: the spec's tables print J to 6 decimals (half a unit of the last digit is 5e-7),
positions to 5 decimals (5e-6), hover speeds to 0.1 rad/s (0.05) and condition numbers to the
digits shown; each assertion below allows that rounding and a little more, nothing else.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.airframe import Airframe, allocation_matrix, frame_at, mass_properties
from autopilot.allocation import hover_speeds
from autopilot.wire import CONFIG_BY_NAME, CONFIGURATIONS

AF = Airframe()
Q, H, PI = math.pi / 4, math.pi / 2, math.pi


def props(sigma, airframe: Airframe = AF) -> tuple[np.ndarray, ...]:
    """(CoG, J about the CoG, rotor positions about the CoG, allocation matrix M)."""
    af = airframe.packed()
    cog, J, r, M = np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3)), np.zeros((4, 4))
    mass_properties(np.asarray(sigma, dtype=np.float64), af, cog, J, r)
    allocation_matrix(r, af, M)
    return cog, J, r, M


def sigma_of(name: str) -> np.ndarray:
    return np.array(CONFIG_BY_NAME[name].sigma)


# --- model-spec §2 and §3.4 tables -------------------------------------------------------------

#: model-spec §2: rotor xy in the structural frame S, rotors 1..4, and p_G (x, y).
ROTORS_S = {
    "X": ([(.18599, -.18599), (.18599, .18599), (-.18599, .18599), (-.18599, -.18599)],
          (0.0, 0.0)),
    "Y": ([(.18599, -.18599), (.18599, .18599), (-.2475, .0375), (-.2475, -.0375)],
          (-0.00951, 0.0)),
    "YI": ([(.2475, -.0375), (.2475, .0375), (-.18599, .18599), (-.18599, -.18599)],
           (0.00951, 0.0)),
    "H": ([(.2475, -.0375), (.2475, .0375), (-.2475, .0375), (-.2475, -.0375)], (0.0, 0.0)),
    "T": ([(.0375, -.2475), (.0375, .2475), (-.2475, .0375), (-.2475, -.0375)],
          (-0.03245, 0.0)),
    "O": ([(.0375, .1725), (-.1725, .0375), (-.0375, -.1725), (.1725, -.0375)], (0.0, 0.0)),
}

#: model-spec §3.4: J_xx, J_yy, J_zz, J_xy [kg m^2].
INERTIA = {
    "X": (0.011955, 0.011955, 0.023766, 0.0),
    "Y": (0.006534, 0.016168, 0.022558, 0.0),
    "YI": (0.006534, 0.016168, 0.022558, 0.0),
    "H": (0.001113, 0.020580, 0.021548, 0.0),
    "T": (0.010846, 0.009687, 0.020390, 0.0),
    "O": (0.005491, 0.005491, 0.010838, 0.0),
}

#: model-spec §4: hover speeds of rotors 1..4 [rad/s].
HOVER = {
    "X": (300.7,) * 4,
    "Y": (315.1, 315.1, 285.6, 285.6),
    "YI": (285.6, 285.6, 315.1, 315.1),
    "H": (300.7,) * 4,
    "T": (369.4, 369.4, 210.7, 210.7),
    "O": (300.7,) * 4,
}

#: model-spec §4: cond(M_n) of the row-normalised matrix, with the rounding of the printed digits.
CONDITION = {"X": (1.08, 0.005), "Y": (2.17, 0.005), "YI": (2.17, 0.005), "H": (6.6, 0.05),
             "T": (2.0, 0.05), "O": (1.6, 0.05)}


def test_total_mass_is_the_papers() -> None:
    assert AF.mass == pytest.approx(1.100, abs=1e-12)


def test_x_has_a_diagonal_inertia_and_the_cog_at_the_centre() -> None:
    cog, J, r, _ = props(sigma_of("X"))
    assert np.max(np.abs(cog)) < 1e-15
    off_diagonal = J - np.diag(np.diag(J))
    assert np.max(np.abs(off_diagonal)) < 1e-15
    assert J[0, 0] == pytest.approx(J[1, 1], rel=1e-12)  # 4-fold symmetry
    # model-spec §2: every rotor sqrt(2) (a/2 + d/sqrt 2) = 0.2630 m from the CoG
    assert np.linalg.norm(r[:, :2], axis=1) == pytest.approx([0.2630] * 4, abs=5e-5)


@pytest.mark.parametrize("name", list(ROTORS_S))
def test_rotor_positions_and_cog_match_model_spec_table(name: str) -> None:
    cog, _, r, _ = props(sigma_of(name))
    rotors, p_g = ROTORS_S[name]
    assert cog[:2] == pytest.approx(p_g, abs=6e-6)
    assert cog[2] == 0.0  # planar frame with h_motor = 0
    in_s = r[:, :2] + cog[:2]  # r_i = p_i - p_G
    assert in_s == pytest.approx(np.array(rotors), abs=6e-6)


def test_o_is_a_turned_x_with_a_smaller_footprint() -> None:
    _, _, r, _ = props(sigma_of("O"))
    assert np.linalg.norm(r[:, :2], axis=1) == pytest.approx([0.1765] * 4, abs=5e-5)


@pytest.mark.parametrize("name", list(INERTIA))
def test_inertia_matches_model_spec_table(name: str) -> None:
    _, J, _, _ = props(sigma_of(name))
    jxx, jyy, jzz, jxy = INERTIA[name]
    assert J[0, 0] == pytest.approx(jxx, abs=6e-7)
    assert J[1, 1] == pytest.approx(jyy, abs=6e-7)
    assert J[2, 2] == pytest.approx(jzz, abs=6e-7)
    assert J[0, 1] == pytest.approx(jxy, abs=1e-15)  # mirror or 4-fold symmetric: exactly 0
    assert J[0, 2] == 0.0 and J[1, 2] == 0.0  # planar


@pytest.mark.parametrize("name", list(HOVER))
def test_hover_speeds_match_model_spec(name: str) -> None:
    w2 = np.zeros(4)
    hover_speeds(sigma_of(name), AF.packed(), w2)
    assert np.sqrt(w2) == pytest.approx(HOVER[name], abs=0.06)


def test_x_hovers_at_sqrt_mg_over_4b() -> None:
    w2 = np.zeros(4)
    hover_speeds(sigma_of("X"), AF.packed(), w2)
    expected = math.sqrt(AF.mass * AF.g / (4 * AF.b))
    assert expected == pytest.approx(300.7, abs=0.05)
    assert np.sqrt(w2) == pytest.approx([expected] * 4, rel=1e-12)


@pytest.mark.parametrize("name", list(CONDITION))
def test_condition_numbers_match_model_spec(name: str) -> None:
    w2 = np.zeros(4)
    cond = hover_speeds(sigma_of(name), AF.packed(), w2)
    expected, rounding = CONDITION[name]
    assert abs(cond - expected) <= rounding
    # and the same number from M directly, row-normalised as in model-spec §4
    _, _, _, M = props(sigma_of(name))
    Mn = np.diag([1 / AF.b, 1 / (0.2 * AF.b), 1 / (0.2 * AF.b), 1 / AF.k_d]) @ M
    assert np.linalg.cond(Mn) == pytest.approx(cond, rel=1e-9)


@pytest.mark.parametrize("config", CONFIGURATIONS, ids=lambda c: c.name)
def test_allocation_matrix_times_its_inverse_is_identity(config) -> None:
    _, _, _, M = props(config.sigma)
    Minv = np.linalg.inv(M)
    assert M @ Minv == pytest.approx(np.eye(4), abs=1e-9)
    assert Minv @ M == pytest.approx(np.eye(4), abs=1e-9)


def test_allocation_matrix_is_thrust_and_torque_about_the_cog() -> None:
    """U = M w^2 equals the sum of the rotor forces, r x F about the CoG, and the drag
    reactions -s_i k_d w_i^2 (model-spec §4), computed here with np.cross."""
    rng = np.random.default_rng(4)
    spin = np.array([1.0, -1.0, 1.0, -1.0])
    for _ in range(20):
        sigma = rng.uniform(0, PI, 4)
        _, _, r, M = props(sigma)
        w2 = rng.uniform(0, 500**2, 4)
        forces = np.zeros((4, 3))
        forces[:, 2] = AF.b * w2
        torque = np.cross(r, forces).sum(axis=0)
        expected = [forces[:, 2].sum(), torque[0], torque[1], np.sum(-spin * AF.k_d * w2)]
        assert M @ w2 == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_x_roll_and_pitch_rows_have_the_specs_signs() -> None:
    """model-spec §4: in X, U2 = b l (-w1^2 + w2^2 + w3^2 - w4^2), U3 = b l (-w1^2 - w2^2 + ...)."""
    _, _, _, M = props(sigma_of("X"))
    bl = AF.b * (AF.a / 2 + AF.d / math.sqrt(2))
    assert M[1] == pytest.approx(bl * np.array([-1, 1, 1, -1]), rel=1e-12)
    assert M[2] == pytest.approx(bl * np.array([-1, -1, 1, 1]), rel=1e-12)
    assert M[3] == pytest.approx(AF.k_d * np.array([-1, 1, -1, 1]), rel=1e-12)


# --- properties for general sigma ----------------------------------------------------------------


def test_inertia_is_symmetric_positive_definite_for_random_sigma() -> None:
    rng = np.random.default_rng(20240611)
    for _ in range(500):
        sigma = rng.uniform(0, PI, 4)
        _, J, _ = frame_at(sigma, AF)
        assert np.array_equal(J, J.T)
        eig = np.linalg.eigvalsh(J)
        # the thin central box alone gives m_b (a^2 + h^2)/12 = 3.3e-4 about x and y
        assert eig.min() > 3e-4
        # triangle inequality of principal moments (a physical inertia tensor)
        assert eig[0] + eig[1] >= eig[2] * (1 - 1e-12)


def _point_cloud_inertia(sigma: np.ndarray, af: Airframe, n_rod: int = 4000):
    """Independent check: the frame as point masses (each rod as n_rod points), the box
    analytic; returns (CoG, J about the CoG)."""
    corner_dir = np.array([-1, 1, 3, 5]) * math.pi / 4
    arm_zero = np.array([-1, 0, 1, 2]) * math.pi / 2
    c = af.a / math.sqrt(2) * np.column_stack([np.cos(corner_dir), np.sin(corner_dir),
                                               np.zeros(4)])
    u = np.column_stack([np.cos(arm_zero + sigma), np.sin(arm_zero + sigma), np.zeros(4)])
    pts, masses = [np.zeros((1, 3))], [np.array([af.m_body])]
    pts.append(c)
    masses.append(np.full(4, af.m_servo))
    tips = c + af.d * u
    tips[:, 2] = af.h_motor
    pts.append(tips)
    masses.append(np.full(4, af.m_motor))
    s = (np.arange(n_rod) + 0.5) / n_rod * af.d  # midpoints along each rod
    for i in range(4):
        pts.append(c[i] + s[:, None] * u[i])
        masses.append(np.full(n_rod, af.m_arm / n_rod))
    p, m = np.vstack(pts), np.concatenate(masses)
    cog = (m[:, None] * p).sum(axis=0) / m.sum()
    d = p - cog
    J = np.diag([af.a**2 + af.h_body**2, af.a**2 + af.h_body**2, 2 * af.a**2]) * af.m_body / 12
    J = J + np.einsum("k,kij->ij", m, np.einsum("ki,ki->k", d, d)[:, None, None] * np.eye(3)
                      - d[:, :, None] * d[:, None, :])
    return cog, J


@pytest.mark.parametrize("h_motor", [0.0, 0.03, -0.02])
def test_inertia_matches_an_independent_point_cloud(h_motor: float) -> None:
    """Huygens-Steiner with products of inertia (also J_xz, J_yz when the rotors sit above or
    below the body plane); the midpoint rule on 4000 points per rod errs by ~1e-8 relative."""
    af = AF.replace(h_motor=h_motor)
    rng = np.random.default_rng(7)
    for sigma in [*(sigma_of(c.name) for c in CONFIGURATIONS), *rng.uniform(0, PI, (10, 4))]:
        cog, J, _ = frame_at(sigma, af)
        cog_ref, J_ref = _point_cloud_inertia(np.asarray(sigma), af)
        assert cog == pytest.approx(cog_ref, abs=1e-12)
        assert J == pytest.approx(J_ref, abs=1e-8)
    if h_motor:
        _, J, _ = frame_at(sigma_of("T"), af)
        assert abs(J[0, 2]) > 1e-6  # fore-aft asymmetric T with raised rotors: J_xz != 0


def test_mirror_symmetric_sigma_gives_no_lateral_cog_nor_jxy() -> None:
    """model-spec §2: sigma2 = pi/2 - sigma1 and sigma4 = pi/2 - sigma3 is mirror symmetric
    about x_b-z_b."""
    rng = np.random.default_rng(11)
    for s1, s3 in rng.uniform(0, H, (50, 2)):
        cog, J, _ = frame_at(np.array([s1, H - s1, s3, H - s3]), AF)
        assert abs(cog[1]) < 1e-15
        assert abs(J[0, 1]) < 1e-15


def test_non_mirror_sigma_gives_products_of_inertia_and_lateral_cog() -> None:
    """The T->O transition (model-spec §3.5): nonzero J_xy and p_G,y, at most 3.3e-4 kg m^2
    and 0.017 m along the linear path."""
    t, o = sigma_of("T"), sigma_of("O")
    cog, J, _ = frame_at(0.5 * (t + o), AF)
    assert abs(J[0, 1]) > 5e-5
    assert abs(cog[1]) > 5e-3
    path = [frame_at(t + (o - t) * s, AF) for s in np.linspace(0, 1, 201)]
    jxy = max(abs(J[0, 1]) for _, J, _ in path)
    pgy = max(abs(cog[1]) for cog, _, _ in path)
    assert jxy == pytest.approx(3.3e-4, abs=0.05e-4)
    assert pgy == pytest.approx(0.017, abs=0.0005)


# --- validation ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("m_body", 0.0, "= 0 is outside its physical range [0.05, 50] kg"),
        ("m_body", -1.0, "= -1 is outside its physical range [0.05, 50] kg"),
        ("m_arm", -0.03, "= -0.03 is outside its physical range [0, 5] kg"),
        ("d", 0.0, "= 0 is outside its physical range [0.05, 2] m"),
        ("b", -2.9842e-5, "outside its physical range [1e-08, 0.01] N s^2/rad^2"),
        ("k_df_x", -1e-4, "outside its physical range [0, 1] N s/m"),
        ("k_df_x", 1e4, "= 10000 is outside its physical range [0, 1] N s/m"),
        ("g", 0.0, "= 0 is outside its physical range [0.1, 30] m/s^2"),
        ("omega_max", 0.0, "= 0 is outside its physical range [1, 5000] rad/s"),
        ("omega_max", 1e6, "= 1e+06 is outside its physical range [1, 5000] rad/s"),
        ("m_servo", float("nan"), "finite"),
        ("j_r", float("inf"), "finite"),
        ("h_body", float("-inf"), "finite"),
        ("a", "0.075", "finite"),
    ],
)
def test_airframe_refuses_invalid_values_naming_the_field(field: str, value, words: str) -> None:
    with pytest.raises(ValueError) as err:
        Airframe(**{field: value})
    assert f"airframe.{field}" in str(err.value)
    assert words in str(err.value)
    with pytest.raises(ValueError, match=f"airframe.{field}"):
        AF.replace(**{field: value})


def test_airframe_accepts_a_rotor_plane_below_the_body_and_refuses_crossed_speed_limits() -> None:
    assert Airframe(h_motor=-0.02).h_motor == -0.02
    with pytest.raises(ValueError, match="omega_min"):
        Airframe(omega_min=600.0)
