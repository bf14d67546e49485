"""Frame conversions: round trips on random attitudes and points, and known cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot import frames

RNG = np.random.default_rng(20240611)


def _random_euler(n: int) -> np.ndarray:
    # pitch away from the gimbal-lock singularity, where Euler angles are not unique
    return np.column_stack(
        [
            RNG.uniform(-math.pi, math.pi, n),
            RNG.uniform(-1.5, 1.5, n),
            RNG.uniform(-math.pi, math.pi, n),
        ]
    )


def _angle_close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(frames.wrap_pi(a - b)) < tol


def test_rotation_matrix_is_orthonormal_and_matches_eq9() -> None:
    for roll, pitch, yaw in _random_euler(200):
        r = frames.rot_zyx(roll, pitch, yaw)
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        # the body z axis in the world: third column of eq. (9)
        expected = [
            math.cos(roll) * math.sin(pitch) * math.cos(yaw) + math.sin(yaw) * math.sin(roll),
            math.cos(roll) * math.sin(pitch) * math.sin(yaw) - math.sin(roll) * math.cos(yaw),
            math.cos(roll) * math.cos(pitch),
        ]
        assert np.allclose(r[:, 2], expected)


def test_euler_round_trip() -> None:
    for e in _random_euler(500):
        back = frames.euler_zyx(frames.rot_zyx(*e))
        assert all(_angle_close(a, b) for a, b in zip(back, e, strict=True))


def test_enu_ned_euler_round_trip_and_same_physical_attitude() -> None:
    for e in _random_euler(500):
        ned = frames.euler_enu_to_ned(*e)
        back = frames.euler_ned_to_enu(*ned)
        assert all(_angle_close(a, b, 1e-8) for a, b in zip(back, e, strict=True))
        # a body vector mapped to the world must be the same physical vector either way
        v_flu = RNG.normal(size=3)
        world_enu = frames.rot_zyx(*e) @ v_flu
        world_ned = frames.rot_zyx(*ned) @ frames.flu_to_frd(v_flu)
        assert np.allclose(frames.ned_to_enu(world_ned), world_enu)


def test_quaternion_round_trip_and_agrees_with_matrix() -> None:
    for e in _random_euler(500):
        r = frames.rot_zyx(*e)
        q = frames.quat_from_rot(r)
        assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-12)
        assert q[0] >= 0.0
        assert np.allclose(frames.rot_from_quat(q), r, atol=1e-12)
        qn = frames.quat_ned_frd(*e)
        assert np.allclose(frames.rot_from_quat(qn), frames.rot_zyx(*frames.euler_enu_to_ned(*e)))


def test_known_attitudes() -> None:
    # level, nose east (ENU yaw 0) is NED heading +90 deg
    assert frames.euler_enu_to_ned(0.0, 0.0, 0.0) == pytest.approx((0.0, 0.0, math.pi / 2))
    # level, nose north: ENU yaw +90 deg, NED heading 0
    assert frames.euler_enu_to_ned(0.0, 0.0, math.pi / 2) == pytest.approx((0.0, 0.0, 0.0))
    # nose up in FLU (pitch about +y left is nose down) -> in FRD pitch about +y right
    roll, pitch, _ = frames.euler_enu_to_ned(0.0, 0.2, math.pi / 2)
    assert roll == pytest.approx(0.0, abs=1e-12)
    assert pitch == pytest.approx(-0.2)
    # right wing down: FLU roll about forward axis is positive when the left side rises
    roll, _, _ = frames.euler_enu_to_ned(0.3, 0.0, math.pi / 2)
    assert roll == pytest.approx(0.3)


def test_vectors() -> None:
    assert frames.enu_to_ned([1.0, 2.0, 3.0]) == pytest.approx([2.0, 1.0, -3.0])
    assert frames.flu_to_frd([1.0, 2.0, 3.0]) == pytest.approx([1.0, -2.0, -3.0])
    for v in RNG.normal(size=(50, 3)):
        assert frames.ned_to_enu(frames.enu_to_ned(v)) == pytest.approx(v)
        assert frames.frd_to_flu(frames.flu_to_frd(v)) == pytest.approx(v)
    assert frames.yaw_rate_ned_to_enu(0.5) == pytest.approx(-0.5)
    assert frames.yaw_rate_enu_to_ned(frames.yaw_rate_ned_to_enu(0.3)) == pytest.approx(0.3)


def test_yaw_helpers_round_trip() -> None:
    for yaw in RNG.uniform(-math.pi, math.pi, 200):
        assert _angle_close(frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw)), yaw)
        assert _angle_close(frames.yaw_enu_to_ned(yaw), math.pi / 2 - yaw)


def test_wrap_pi() -> None:
    for a in RNG.uniform(-50, 50, 500):
        w = frames.wrap_pi(a)
        assert -math.pi < w <= math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_tangent_plane_round_trip() -> None:
    home = frames.TangentPlane(47.397742, 8.545594, 488.0)
    assert home.to_global(0.0, 0.0, 0.0) == pytest.approx((47.397742, 8.545594, 488.0))
    for east, north, up in RNG.uniform(-5000.0, 5000.0, size=(500, 3)):
        lat, lon, alt = home.to_global(east, north, up)
        back = home.to_local(lat, lon, alt)
        assert back == pytest.approx((east, north, up), abs=1e-6)


def test_tangent_plane_directions_and_scale() -> None:
    home = frames.TangentPlane(47.397742, 8.545594, 488.0)
    lat, lon, _ = home.to_global(0.0, 1000.0, 0.0)  # 1 km north
    assert lon == pytest.approx(8.545594)
    assert (lat - 47.397742) * math.pi / 180 * frames.EARTH_RADIUS_M == pytest.approx(1000.0)
    lat, lon, _ = home.to_global(1000.0, 0.0, 0.0)  # 1 km east
    assert lon > 8.545594
    assert lat == pytest.approx(47.397742, abs=1e-3)


def test_tangent_plane_rejects_bad_reference() -> None:
    for bad in ((91.0, 0.0, 0.0), (0.0, 181.0, 0.0), (0.0, 0.0, float("nan"))):
        with pytest.raises(ValueError):
            frames.TangentPlane(*bad)


def test_wire_snapshot_matches_the_reference_functions() -> None:
    for _ in range(300):
        state = np.zeros(24)
        state[0:6] = RNG.normal(size=6) * 10
        state[6:9] = _random_euler(1)[0]
        state[9:12] = RNG.normal(size=3)
        w = frames.snapshot(state)
        assert w[frames.W_POS] == pytest.approx(frames.enu_to_ned(state[0:3]))
        assert w[frames.W_VEL] == pytest.approx(frames.enu_to_ned(state[3:6]))
        assert w[frames.W_EULER] == pytest.approx(frames.euler_enu_to_ned(*state[6:9]))
        assert w[frames.W_QUAT] == pytest.approx(frames.quat_ned_frd(*state[6:9]))
        assert w[frames.W_RATES] == pytest.approx(frames.flu_to_frd(state[9:12]))
        r_ned = frames.rot_enu_flu_to_ned_frd(frames.rot_zyx(*state[6:9]))
        assert w[frames.W_ROT].reshape(3, 3) == pytest.approx(r_ned)
