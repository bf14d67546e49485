"""Control allocation (autopilot.allocation): exact inversion when feasible, the desaturation
priorities of model-spec §4 (yaw first, then roll/pitch, thrust kept), speed limits, the damped
inverse for badly conditioned sigma and the hover feasibility check."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from numba import njit

from autopilot.airframe import Airframe, allocation_matrix, mass_properties
from autopilot.allocation import (
    COND_LIMIT,
    DLS_LAMBDA,
    INVERSE_WORK,
    SAT_CLIPPED,
    SAT_ILL_CONDITIONED,
    SAT_ROLL_PITCH,
    SAT_YAW,
    allocate,
    cond_bound,
    hover_feasible,
    hover_speeds,
    inverse_into,
    mixer_inverse,
    refresh_model,
)
from autopilot.wire import CONFIG_BY_NAME, CONFIGURATIONS

AF = Airframe()
PACKED = AF.packed()
MG = AF.mass * AF.g
W2_MAX = AF.omega_max**2


def model(sigma, packed: np.ndarray = PACKED) -> tuple[np.ndarray, np.ndarray, bool]:
    """(M, its (damped) inverse, whether the damped inverse was used) at ``sigma``."""
    cog, J, r, M = np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3)), np.zeros((4, 4))
    mass_properties(np.asarray(sigma, dtype=np.float64), packed, cog, J, r)
    allocation_matrix(r, packed, M)
    Minv = np.zeros((4, 4))
    damped = mixer_inverse(M, packed, Minv, np.zeros(INVERSE_WORK))
    return M, Minv, damped


def run_allocate(Minv: np.ndarray, U, packed: np.ndarray = PACKED) -> tuple[np.ndarray, int]:
    omega = np.zeros(4)
    flags = allocate(Minv, np.asarray(U, dtype=np.float64), packed, omega)
    return omega, flags


def sigma_of(name: str) -> np.ndarray:
    return np.array(CONFIG_BY_NAME[name].sigma)


@pytest.mark.parametrize("config", CONFIGURATIONS, ids=lambda c: c.name)
def test_feasible_demand_is_reproduced_exactly(config) -> None:
    M, Minv, damped = model(config.sigma)
    assert not damped
    rng = np.random.default_rng(config.id)
    for _ in range(50):
        # small torques around hover: well inside every configuration's authority (§4 table)
        U = np.array([MG * rng.uniform(0.8, 1.2), *rng.uniform(-0.05, 0.05, 2),
                      rng.uniform(-0.005, 0.005)])
        omega, flags = run_allocate(Minv, U)
        assert flags == 0
        assert M @ omega**2 == pytest.approx(U, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(("name", "authority"), [("T", 0.033), ("X", 0.117), ("Y", 0.063)])
def test_infeasible_yaw_is_scaled_to_the_authority(name: str, authority: float) -> None:
    """Pure yaw demand beyond the authority of model-spec §4's table (printed to 3 decimals):
    thrust kept, yaw scaled to exactly the largest feasible torque."""
    M, Minv, _ = model(sigma_of(name))
    omega, flags = run_allocate(Minv, [MG, 0.0, 0.0, 1.0])
    assert flags == SAT_YAW
    got = M @ omega**2
    assert got[:3] == pytest.approx([MG, 0.0, 0.0], abs=1e-9)
    assert got[3] == pytest.approx(authority, abs=5e-4)
    omega, flags = run_allocate(Minv, [MG, 0.0, 0.0, -1.0])
    assert (M @ omega**2)[3] == pytest.approx(-authority, abs=5e-4)


def test_infeasible_yaw_keeps_thrust_roll_and_pitch() -> None:
    """T with a roll and pitch demand and 0.1 N m of yaw it cannot have."""
    M, Minv, _ = model(sigma_of("T"))
    U = np.array([MG, 0.05, -0.03, 0.1])
    omega, flags = run_allocate(Minv, U)
    assert flags == SAT_YAW
    got = M @ omega**2
    assert got[:3] == pytest.approx(U[:3], rel=1e-9, abs=1e-12)
    assert 0.0 < got[3] < 0.05  # same sign, scaled down
    # the scale is the largest possible: some rotor sits at a limit
    assert np.isclose(omega, AF.omega_max, rtol=1e-9).any() or np.isclose(omega, 0, atol=1e-6).any()


def test_infeasible_roll_keeps_the_thrust() -> None:
    """X has 2.0 N m of roll authority at hover: ask for 5 N m."""
    M, Minv, _ = model(sigma_of("X"))
    U = np.array([MG, 5.0, 1.0, 0.05])
    omega, flags = run_allocate(Minv, U)
    assert flags & SAT_ROLL_PITCH and flags & SAT_YAW
    assert not flags & SAT_CLIPPED
    got = M @ omega**2
    assert got[0] == pytest.approx(MG, rel=1e-9)
    assert 0.0 < got[1] < 5.0 and 0.0 < got[2] < 1.0
    # roll and pitch are scaled together, so the direction of the torque is kept
    assert got[2] / got[1] == pytest.approx(0.2, rel=1e-9)


def test_infeasible_thrust_is_clipped_to_the_speed_limit() -> None:
    M, Minv, _ = model(sigma_of("X"))
    omega, flags = run_allocate(Minv, [5 * AF.b * W2_MAX, 0.0, 0.0, 0.0])
    assert flags & SAT_CLIPPED
    assert omega == pytest.approx([AF.omega_max] * 4, rel=1e-12)


@pytest.mark.parametrize("omega_min", [0.0, 80.0])
def test_speeds_stay_within_limits_for_any_demand(omega_min: float) -> None:
    packed = AF.replace(omega_min=omega_min).packed()
    rng = np.random.default_rng(99)
    saw = set()
    for sigma in [*(c.sigma for c in CONFIGURATIONS), *rng.uniform(0, math.pi, (20, 4))]:
        _, Minv, _ = model(sigma, packed)
        for _ in range(30):
            U = np.array([rng.uniform(-5, 40), *rng.uniform(-3, 3, 2), rng.uniform(-0.3, 0.3)])
            omega, flags = run_allocate(Minv, U, packed)
            saw.add(flags)
            assert np.all(np.isfinite(omega))
            assert np.all(omega >= omega_min) and np.all(omega <= AF.omega_max)
    assert len(saw) >= 3  # the demands did exercise several saturation branches


def _ill_conditioned_sigma() -> np.ndarray:
    """The first sigma of a 9^4 grid over [0, pi]^4 whose cond(M_n) exceeds COND_LIMIT."""
    w2 = np.zeros(4)
    for s in itertools.product(np.linspace(0, math.pi, 9), repeat=4):
        sigma = np.array(s)
        if hover_speeds(sigma, PACKED, w2) > COND_LIMIT:
            return sigma
    raise AssertionError("no ill-conditioned sigma on the grid")


def test_damped_inverse_is_used_for_an_ill_conditioned_sigma() -> None:
    sigma = _ill_conditioned_sigma()
    M, Minv, damped = model(sigma)
    assert damped
    W = np.diag([AF.b**2, (0.2 * AF.b) ** 2, (0.2 * AF.b) ** 2, AF.k_d**2])
    expected = M.T @ np.linalg.inv(M @ M.T + DLS_LAMBDA**2 * W)  # model-spec §4, 5a
    assert Minv == pytest.approx(expected, rel=1e-9)
    # damping bounds the speeds the exact inverse would blow up
    assert np.linalg.norm(Minv) < np.linalg.norm(np.linalg.inv(M))
    # and the autopilot's model refresh uses it too
    cog, J, r, M2, Minv2 = (np.zeros(3), np.zeros((3, 3)), np.zeros((4, 3)), np.zeros((4, 4)),
                            np.zeros((4, 4)))
    sigma_model, arms, work = np.full(4, np.nan), np.zeros(8), np.zeros(INVERSE_WORK)
    assert refresh_model(sigma, PACKED, sigma_model, arms, cog, J, r, M2, Minv2, work)
    assert np.array_equal(Minv2, Minv)
    assert not refresh_model(sigma, PACKED, sigma_model, arms, cog, J, r, M2, Minv2,
                             work)  # unchanged
    ok, why = hover_feasible(sigma, AF, margin=1.0)
    assert not ok and "ill-conditioned" in why
    assert SAT_ILL_CONDITIONED  # the flag exists for telemetry


def test_the_model_refresh_keeps_the_directions_of_arms_that_hold_still() -> None:
    """refresh_model recomputes only the directions of the arms that moved: after any
    sequence of one, two or four arms turning (and a -0.0 for a 0.0) its model has the bits
    of one evaluated afresh at the same angles."""
    def blocks() -> list[np.ndarray]:
        return [np.full(4, np.nan), np.zeros(8), np.zeros(3), np.zeros((3, 3)),
                np.zeros((4, 3)), np.zeros((4, 4)), np.zeros((4, 4)), np.zeros(INVERSE_WORK)]

    kept = blocks()
    sigma = np.array(CONFIG_BY_NAME["X"].sigma, dtype=np.float64)
    rng = np.random.default_rng(7)
    for step in range(30):
        if step == 11:
            sigma[1] = -0.0  # after a 0.0
        else:
            turned = rng.choice(4, size=(1, 2, 4)[step % 3], replace=False)
            sigma[turned] += rng.normal(0.0, 0.1, size=len(turned))
        if step == 10:
            sigma[1] = 0.0
        fresh = blocks()
        assert refresh_model(sigma, PACKED, *fresh[:1], *fresh[1:])
        moved = refresh_model(sigma, PACKED, *kept[:1], *kept[1:])
        assert moved == (step != 11), step  # -0.0 is no move
        for a, b in zip(kept[2:7], fresh[2:7], strict=True):
            assert a.tobytes() == b.tobytes(), step


def test_six_configurations_can_hover() -> None:
    for c in CONFIGURATIONS:
        ok, why = hover_feasible(np.array(c.sigma), AF)
        assert ok, (c.name, why)


def test_hover_feasible_refuses_what_cannot_hover_on_about_27_percent_of_a_grid() -> None:
    """model-spec §4: about 27 % of a grid over [0, pi]^4 allow no hover with all w^2 >= 0
    (the 13^4 grid is a subset of the spec's 25^4 one and gives 29.8 %)."""
    w2 = np.zeros(4)
    grid = list(itertools.product(np.linspace(0, math.pi, 13), repeat=4))
    negative = []
    for s in grid:
        sigma = np.array(s)
        hover_speeds(sigma, PACKED, w2)
        if np.any(w2 < 0):
            negative.append(sigma)
    share = len(negative) / len(grid)
    assert 0.22 <= share <= 0.34
    for sigma in negative[:: max(1, len(negative) // 200)]:
        ok, why = hover_feasible(sigma, AF, margin=1.0)
        assert not ok
        assert "stop or reverse" in why or "ill-conditioned" in why


def test_hover_feasible_honours_the_speed_margin() -> None:
    """T hovers its front rotors at 369.4 rad/s = 74 % of w_max (model-spec §4)."""
    assert hover_feasible(sigma_of("T"), AF, margin=0.75)[0]
    ok, why = hover_feasible(sigma_of("T"), AF, margin=0.7)
    assert not ok and "omega_max" in why


def test_the_condition_bound_is_never_below_the_condition_number() -> None:
    """cond_bound spares mixer_inverse the SVD; it must never say well-conditioned where
    np.linalg.cond says not: checked on random, scaled, nearly and exactly singular matrices."""
    rng = np.random.default_rng(7)
    for _ in range(2000):
        A = rng.normal(size=(4, 4)) * 10.0 ** rng.uniform(-3, 3, size=(4, 1))
        if rng.random() < 0.3:  # nearly singular: one row close to a mix of the others
            A[3] = A[0] + A[1] * rng.normal() + rng.normal(size=4) * 10.0 ** rng.uniform(-12, -2)
        cond, bound = np.linalg.cond(A), cond_bound(A)
        if cond > COND_LIMIT:  # what mixer_inverse relies on: never the fast branch here
            assert bound > COND_LIMIT * (1.0 - 1e-9)
        if cond < 1e6:  # where both are computed to far better than the margin
            assert cond * (1.0 - 1e-9) <= bound <= 4.0 * cond * (1.0 + 1e-9)
    singular = np.ones((4, 4))
    assert cond_bound(singular) == math.inf


def _openblas_core() -> str | None:
    """The kernel set SciPy's OpenBLAS chose for this CPU (None: not OpenBLAS, or unknown)."""
    import ctypes

    from scipy.linalg import cython_lapack

    lib = ctypes.CDLL(cython_lapack.__file__)  # its LAPACK's symbols resolve through it
    for name in ("scipy_openblas_get_corename", "openblas_get_corename"):
        get = getattr(lib, name, None)
        if get is not None:
            get.restype = ctypes.c_char_p
            return get().decode()
    return None


@njit(cache=True)
def _mismatches(matrices: np.ndarray) -> int:
    """How many of ``matrices`` inverse_into inverts to other bits than numba's np.linalg.inv
    (LAPACK getrf + getri), or refuses where it does not."""
    out, work, bad = np.empty((4, 4)), np.zeros(INVERSE_WORK), 0
    for n in range(matrices.shape[0]):
        try:
            expected = np.linalg.inv(matrices[n])
        except Exception:  # noqa: BLE001 (numba catches no class in particular)
            expected = np.full((4, 4), np.nan)
        try:
            inverse_into(matrices[n], out, work)
        except Exception:  # noqa: BLE001
            out[:, :] = np.nan
        for i in range(4):
            for j in range(4):
                a, b = out[i, j], expected[i, j]
                if not ((a == b and math.copysign(1.0, a) == math.copysign(1.0, b))
                        or (a != a and b != b)):
                    bad += 1
                    break
            else:
                continue
            break
    return bad


@pytest.mark.skipif(_openblas_core() != "SkylakeX",
                    reason="inverse_into follows OpenBLAS's SkylakeX kernels, not this CPU's")
def test_inverse_into_is_this_cpus_lapack_inverse_bit_for_bit() -> None:
    """inverse_into's operation order is LAPACK's (getrf + getri, as numba's np.linalg.inv
    calls them) on OpenBLAS's SkylakeX kernels, the ones this CPU runs: the same bits on the
    allocation matrices of every configuration and on random, ill-scaled, nearly singular and
    small-integer matrices (ties and exact zeros in the pivoting); a refusal where it refuses."""
    rng = np.random.default_rng(12)
    n = 4000
    sets = [np.array([model(c.sigma)[0] for c in CONFIGURATIONS]),
            rng.normal(size=(n, 4, 4)),
            rng.normal(size=(n, 4, 4)) * 10.0 ** rng.uniform(-8, 8, size=(n, 4, 1)),
            rng.normal(size=(n, 4, 4)) * 10.0 ** rng.uniform(-8, 8, size=(n, 1, 4)),
            rng.normal(size=(n, 4, 4)) * 10.0 ** rng.uniform(-6, 6, size=(n, 4, 4)),
            rng.integers(-3, 4, size=(n, 4, 4)).astype(float)]
    near = rng.normal(size=(n, 4, 4))
    near[:, 3] = (near[:, 0] + near[:, 1] * rng.normal(size=(n, 1))
                  + rng.normal(size=(n, 4)) * 10.0 ** rng.uniform(-17, -2, size=(n, 1)))
    sets.append(near)
    for matrices in sets:
        assert _mismatches(np.ascontiguousarray(matrices)) == 0


#: sha256 of inverse_into's bits on the matrices of ``_pinned_matrices``, as computed when its
#: order was fixed: fixed IEEE operations (llvm.fma included) give them on any CPU.
PINNED_INVERSES = {
    "X": "b4865a44d09eaa423568d2484ad844408229822b462a598712b8c3c9dd486c10",
    "T": "d0c15b6060daf40f750b68205f45c4db7222e09b37e602e412747049c8448f31",
    "pivoting": "462a8a44a3dea405f552ec115bf16188ceb86b03118dc8fbe8ded664ebc4f086",
}


def _pinned_matrices() -> dict[str, np.ndarray]:
    pivoting = np.array([[1e-3, 2.0, -1.0, 0.5], [3.0, -1.0, 0.25, 2.0],
                         [-2.0, 0.5, 4.0, 1.0], [0.1, 3.0, -0.7, -5.0]])
    return {"X": model(sigma_of("X"))[0], "T": model(sigma_of("T"))[0], "pivoting": pivoting}


def test_inverse_into_gives_the_same_bits_on_every_cpu() -> None:
    """Pinned bits of inverse_into on fixed matrices (whatever this CPU's LAPACK kernels), and
    that they are the inverse; a singular or non-finite matrix is refused as np.linalg.inv
    refuses it."""
    import hashlib

    out, work = np.empty((4, 4)), np.zeros(INVERSE_WORK)
    for name, M in _pinned_matrices().items():
        inverse_into(M, out, work)
        assert hashlib.sha256(out.tobytes()).hexdigest() == PINNED_INVERSES[name], name
        assert np.allclose(M @ out, np.eye(4), atol=1e-9 * np.abs(M).max() * np.abs(out).max())
    for bad, why in ((np.ones((4, 4)), "singular"), (np.full((4, 4), np.nan), "infs or NaNs")):
        with pytest.raises(np.linalg.LinAlgError, match=why):
            inverse_into(bad, out, work)
