"""Reference segments: boundary conditions, continuity, limits, derivative consistency."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.modes import trajectory as tj
from autopilot.reference import REF_LEN

RNG = np.random.default_rng(7)


def _ref(seg: np.ndarray, t: float) -> np.ndarray:
    r = np.zeros(REF_LEN)
    tj.evaluate(seg, t, r)
    return r


def _numeric_derivatives_agree(seg: np.ndarray, t0: float, t1: float, n: int = 400) -> None:
    """Velocity is the derivative of position and acceleration that of velocity, all along."""
    h = 1e-5
    for t in np.linspace(t0, t1, n):
        a, b = _ref(seg, t - h), _ref(seg, t + h)
        mid = _ref(seg, t)
        for p_i, v_i, a_i in ((0, 3, 6), (1, 4, 7), (2, 5, 8), (9, 10, 11)):
            assert (b[p_i] - a[p_i]) / (2 * h) == pytest.approx(mid[v_i], abs=1e-4)
            assert (b[v_i] - a[v_i]) / (2 * h) == pytest.approx(mid[a_i], abs=2e-3)


def test_quintic_meets_boundary_states() -> None:
    for _ in range(50):
        p0, v0, a0, p1, v1, a1 = RNG.normal(size=6)
        big_t = RNG.uniform(0.5, 5.0)
        c = tj.quintic_coefficients(p0, v0, a0, p1, v1, a1, big_t)
        poly = np.polynomial.Polynomial(c)
        assert poly(0) == pytest.approx(p0)
        assert poly.deriv()(0) == pytest.approx(v0)
        assert poly.deriv(2)(0) == pytest.approx(a0)
        assert poly(big_t) == pytest.approx(p1)
        assert poly.deriv()(big_t) == pytest.approx(v1)
        assert poly.deriv(2)(big_t) == pytest.approx(a1, abs=1e-8)


def test_move_is_smooth_reaches_goal_and_extrapolates() -> None:
    start = np.zeros((4, 3))
    start[:, 1] = [0.5, -0.2, 0.1, 0.0]  # moving
    limits = tj.Limits()
    seg = tj.plan_to_rest(10.0, start, np.array([5.0, 3.0, 2.0]), 1.0, limits)
    big_t = seg[tj.S_T]
    _numeric_derivatives_agree(seg, 10.0 + 1e-3, 10.0 + big_t - 1e-3)
    end = _ref(seg, 10.0 + big_t + 3.0)
    assert end[0:3] == pytest.approx([5.0, 3.0, 2.0])
    assert end[3:9] == pytest.approx(np.zeros(6), abs=1e-9)
    assert end[9] == pytest.approx(1.0)
    # a goal with a velocity continues at that velocity after the move
    goal = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [3.0, -0.7, 0.0], [0.0, 0.0, 0.0]])
    seg = tj.plan_move(0.0, np.zeros((4, 3)), lambda _t: goal, limits)
    after = _ref(seg, seg[tj.S_T] + 2.0)
    assert after[2] == pytest.approx(3.0 - 1.4)
    assert after[5] == pytest.approx(-0.7)


def test_planned_moves_respect_limits() -> None:
    limits = tj.Limits(v_xy=2.0, v_up=1.0, v_down=0.5, a_xy=1.0, a_z=1.0)
    for _ in range(20):
        start = np.zeros((4, 3))
        start[:3, 0] = RNG.uniform(-5, 5, 3)
        goal = RNG.uniform(-20, 20, 3)
        seg = tj.plan_to_rest(0.0, start, goal, RNG.uniform(-3, 3), limits)
        ts = np.linspace(0, seg[tj.S_T], 300)
        refs = np.array([_ref(seg, t) for t in ts])
        assert np.max(np.hypot(refs[:, 3], refs[:, 4])) <= 1.06 * limits.v_xy
        assert np.max(refs[:, 5]) <= 1.06 * limits.v_up
        assert -np.min(refs[:, 5]) <= 1.06 * limits.v_down
        assert np.max(np.hypot(refs[:, 6], refs[:, 7])) <= 1.12 * limits.a_xy


def test_replanning_from_the_reference_is_continuous() -> None:
    limits = tj.Limits()
    seg = tj.plan_to_rest(0.0, np.zeros((4, 3)), np.array([10.0, 0.0, 3.0]), 0.0, limits)
    t_switch = 0.4 * seg[tj.S_T]
    before = _ref(seg, t_switch)
    seg2 = tj.plan_stop(t_switch, tj.state_of(seg, t_switch), limits)
    after = _ref(seg2, t_switch)
    assert after == pytest.approx(before, abs=1e-9)
    rest = _ref(seg2, t_switch + seg2[tj.S_T] + 1.0)
    assert rest[3:6] == pytest.approx(np.zeros(3), abs=1e-9)


def test_velocity_blend_reaches_commanded_velocity() -> None:
    limits = tj.Limits()
    seg = tj.plan_velocity(0.0, np.zeros((4, 3)), np.array([1.0, -0.5, 0.2]), 0.3, limits)
    r = _ref(seg, seg[tj.S_T] + 1.0)
    assert r[3:6] == pytest.approx([1.0, -0.5, 0.2])
    assert r[10] == pytest.approx(0.3)


def test_orbit_starts_at_rest_and_circles_at_speed() -> None:
    seg = tj.orbit_segment(5.0, (1.0, 2.0), 3.0, 2.0, 0.5, 0.8, 2.0, tj.YAW_FACE_CENTER,
                           0.5 + math.pi + 2 * math.pi)
    r0 = _ref(seg, 5.0)
    assert r0[0:3] == pytest.approx([1.0 + 2 * math.cos(0.5), 2.0 + 2 * math.sin(0.5), 3.0])
    assert r0[3:9] == pytest.approx(np.zeros(6), abs=1e-12)
    assert r0[9] == pytest.approx(0.5 + 3 * math.pi)  # continues the entry heading's turns
    _numeric_derivatives_agree(seg, 5.001, 12.0)
    r = _ref(seg, 20.0)
    assert math.hypot(r[0] - 1.0, r[1] - 2.0) == pytest.approx(2.0)
    assert math.hypot(r[3], r[4]) == pytest.approx(1.6)
    assert math.hypot(r[6], r[7]) == pytest.approx(2.0 * 0.8**2)  # centripetal
    assert tj.orbit_angle(seg, 20.0) == pytest.approx(0.8 * (0.5 * 2.0 + 13.0))
