"""The implicit discretisation of the super-twisting's sign terms (ST_DISC = 1,
``autopilot.controllers.kernel.implicit_sign``): its closed form's properties, and the
nominal loop it closes landing on the sliding surface where explicit Euler chatters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.controllers.kernel import implicit_sign

H = 1e-3  #: the autopilot's step [s]


def _implicit_step(s: float, v: float, k1: float, k2: float) -> tuple[float, float, float]:
    """One step of the nominal loop s' = u, u = -k1 r xi + v - h k2 xi: (s, v, u) after it."""
    xi, r = implicit_sign(s, v, H, k1, k2)
    v_next = v - H * k2 * xi
    u = -k1 * r * xi + v_next
    return s + H * u, v_next, u


def _explicit_step(s: float, v: float, k1: float, k2: float) -> tuple[float, float, float]:
    sgn = math.copysign(1.0, s) if s != 0.0 else 0.0
    u = -k1 * math.sqrt(abs(s)) * sgn + v
    return s + H * u, v - H * k2 * sgn, u


@pytest.mark.parametrize("k1,k2", [(40.0, 0.01), (3.0, 0.2), (3.0, 0.0), (0.0, 5.0)])
def test_the_implicit_sign_is_bounded_and_is_sign_far_from_the_surface(k1: float,
                                                                       k2: float) -> None:
    rng = np.random.default_rng(0)
    for s, v in rng.normal(0.0, 1.0, (500, 2)) * np.logspace(-9, 1, 500)[:, None]:
        xi, r = implicit_sign(s, v, H, k1, k2)
        assert -1.0 <= xi <= 1.0 and r >= 0.0
        z = s + H * v
        if abs(z) > H * H * k2:
            assert xi == math.copysign(1.0, z)
            # r is |s_next|^(1/2): the step's end satisfies the implicit equation.
            s_next = math.copysign(r * r, z)
            assert s_next + H * k1 * r * xi + H * H * k2 * xi == pytest.approx(z, rel=1e-12,
                                                                               abs=1e-300)


def test_within_reach_the_step_lands_exactly_on_the_surface() -> None:
    """|s + h v| <= h^2 k2: the sign is the projection z / (h^2 k2) and s_next is 0."""
    k1, k2 = 40.0, 2.0
    for s in (1.5e-6, -1.0e-6, 3e-7, 0.0):
        v = 0.0
        xi, r = implicit_sign(s, v, H, k1, k2)
        assert r == 0.0 and xi == pytest.approx(s / (H * H * k2))
        s_next, _, u = _implicit_step(s, v, k1, k2)
        assert abs(s_next) <= 1e-21 and u == pytest.approx(-s / H)


def test_the_implicit_loop_reaches_the_surface_in_finite_steps_and_stays() -> None:
    """The yaw channel's gains of Table 4 (lambda1 40, lambda2 0.01) from rho2 = 0.1: the
    implicit loop reaches s = 0 (to rounding) and its control stops switching; explicit Euler
    keeps s switching sign every step with |s| near (h lambda1 / 2)^2 and u by ~h lambda1^2."""
    k1, k2 = 40.0, 0.01
    imp = exp = (0.1, 0.0)
    imp_s, exp_s, imp_u, exp_u = [], [], [], []
    for _ in range(2000):
        s, v, u = _implicit_step(*imp, k1, k2)
        imp, imp_s, imp_u = (s, v), [*imp_s, s], [*imp_u, u]
        s, v, u = _explicit_step(*exp, k1, k2)
        exp, exp_s, exp_u = (s, v), [*exp_s, s], [*exp_u, u]
    assert max(abs(s) for s in imp_s[-1000:]) < 1e-15
    assert np.abs(np.diff(imp_u[-1000:])).max() < 1e-12
    tail = np.array(exp_s[-1000:])
    assert np.all(np.sign(tail[1:]) != np.sign(tail[:-1]))  # switching every step
    assert np.abs(tail).max() == pytest.approx((H * k1 / 2) ** 2, rel=0.5)
    assert np.abs(np.diff(exp_u[-1000:])).mean() == pytest.approx(H * k1 * k1, rel=0.5)


def test_st_disc_is_a_parameter_of_the_st_with_the_paper_s_default() -> None:
    from autopilot.params import parse_assignment
    from autopilot.vehicle import onboard_specs

    spec = {s.name: s for s in onboard_specs()}["ST_DISC"]
    assert spec.default == 0.0
    assert parse_assignment("ST_DISC=1", onboard_specs()) == ("ST_DISC", 1.0)
    for bad in ("ST_DISC=2", "ST_DISC=0.5", "ST_DISC=nan"):
        with pytest.raises(ValueError, match="ST_DISC"):
            parse_assignment(bad, onboard_specs())
