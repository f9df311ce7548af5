"""rotenv.so3 against closed forms (Rodrigues, known axis-angle rotations), over the whole angle range."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rotenv import so3


def _rodrigues(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Independent rotation matrix: I + sin(a) K + (1 - cos(a)) K^2."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1 - np.cos(angle_rad)) * K @ K


def _random_axes(n: int, seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


#: angles (rad) near both ends of the range, where arccos((tr - 1) / 2) loses half its digits
ANGLES_RAD = [0.0, 1e-7, np.radians(1e-4), np.radians(0.5), np.radians(30.0), np.radians(90.0),
              np.radians(179.0), np.pi - np.radians(1e-4), np.pi - 1e-7, np.pi]


@pytest.mark.parametrize("angle_rad", ANGLES_RAD)
def test_geodesic_angle_is_accurate_over_the_whole_range(angle_rad: float) -> None:
    # measured: <= 3e-14 deg everywhere (the arccos formula: 1.2e-6 deg at 180, 6e-8 deg at 1e-7 rad)
    for axis in np.vstack([np.eye(3), _random_axes(20)]):
        R = _rodrigues(axis, angle_rad)
        for M in (R, R.T):
            assert abs(so3.angle_rad(M) - angle_rad) <= 1e-12 * max(angle_rad, 1e-3)
            assert so3.angle_deg(M) == pytest.approx(np.degrees(angle_rad), abs=1e-10)


def test_arccos_formula_fails_where_so3_does_not() -> None:
    """The bug this module fixes: at 180 deg about a generic axis arccos is off by ~1e-6 deg."""
    worst_arccos = worst_so3 = 0.0
    for axis in _random_axes(50, 7):
        R = _rodrigues(axis, np.pi)
        c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
        worst_arccos = max(worst_arccos, abs(np.degrees(np.arccos(c)) - 180.0))
        worst_so3 = max(worst_so3, abs(so3.angle_deg(R) - 180.0))
    assert worst_arccos > 1e-8 and worst_so3 < 1e-10


def test_angle_of_slightly_scaled_matrices_is_not_nan() -> None:
    assert so3.angle_deg(np.eye(3) * (1 + 1e-12)) == 0.0
    assert so3.angle_deg(np.diag([1.0, -1.0, -1.0]) * (1 + 1e-12)) == pytest.approx(180.0, abs=1e-12)


def test_batched_angles_match_single_ones() -> None:
    Rs = Rotation.random(30, random_state=3).as_matrix()
    single = np.array([so3.angle_deg(R) for R in Rs])
    np.testing.assert_allclose(so3.angle_deg(Rs), single, atol=0)
    np.testing.assert_allclose(single, np.degrees(Rotation.from_matrix(Rs).magnitude()), atol=1e-10)


def test_relative_angle_is_angle_of_R1T_R2_and_left_invariant() -> None:
    rng = np.random.default_rng(1)
    for a1, a2 in zip(_random_axes(6, 2), _random_axes(6, 3)):
        R1 = _rodrigues(a1, rng.uniform(0, np.pi))
        R2 = _rodrigues(a2, rng.uniform(0, np.pi))
        Q = _rodrigues(rng.normal(size=3), rng.uniform(0, np.pi))
        expected = np.degrees(Rotation.from_matrix(R1.T @ R2).magnitude())  # scipy's quaternion route
        assert so3.relative_angle_deg(R1, R2) == pytest.approx(expected, abs=1e-10)
        assert so3.relative_angle_deg(R2, R1) == pytest.approx(expected, abs=1e-10)
        assert so3.relative_angle_deg(Q @ R1, Q @ R2) == pytest.approx(expected, abs=1e-10)
    axis = np.array([0.0, 0.0, 1.0])
    assert so3.relative_angle_deg(_rodrigues(axis, 0.3), _rodrigues(axis, 0.8)) == pytest.approx(np.degrees(0.5))


@pytest.mark.parametrize("angle_rad", [0.0, 1e-12, 1e-9, 1e-7, 1e-3, 1.0, 3.0, np.pi - 1e-6])
def test_exp_matches_rodrigues_and_scipy_and_log_inverts_it(angle_rad: float) -> None:
    for axis in _random_axes(10, 5):
        w = axis * angle_rad
        R = so3.exp(w)
        np.testing.assert_allclose(R, _rodrigues(axis, angle_rad), atol=1e-15)
        np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-15)
        np.testing.assert_allclose(so3.log(R), w, atol=1e-12)
    np.testing.assert_allclose(so3.log(np.eye(3)), np.zeros(3), atol=1e-15)


def test_exp_is_batched() -> None:
    w = np.random.default_rng(2).normal(size=(4, 5, 3))
    R = so3.exp(w)
    assert R.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(R[2, 3], so3.exp(w[2, 3]), atol=1e-15)  # batch path vs one-vector path
    np.testing.assert_allclose(so3.skew(w)[1, 2] @ np.ones(3), np.cross(w[1, 2], np.ones(3)), atol=1e-15)


def test_rotation_vector_between_takes_current_onto_target() -> None:
    rng = np.random.default_rng(8)
    for _ in range(10):
        Rc = so3.exp(rng.normal(size=3))
        w = rng.normal(size=3)
        w *= rng.uniform(0, 3.0) / np.linalg.norm(w)
        np.testing.assert_allclose(so3.rotation_vector_between(so3.exp(w) @ Rc, Rc), w, atol=1e-10)


def test_vector_angle_is_accurate_near_0_and_180() -> None:
    u = np.array([1.0, 0.0, 0.0])
    for a in (0.0, 1e-9, 1e-7, 0.3, np.pi - 1e-7, np.pi):
        v = 2.5 * np.array([np.cos(a), np.sin(a), 0.0])
        assert so3.vector_angle_deg(u, v) == pytest.approx(np.degrees(a), abs=1e-12)


def test_project_gives_proper_rotation() -> None:
    rng = np.random.default_rng(6)
    R = _rodrigues(rng.normal(size=3), 1.1)
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    P = so3.project(noisy)
    np.testing.assert_allclose(P.T @ P, np.eye(3), atol=1e-12)
    assert np.linalg.det(P) == pytest.approx(1.0)
    assert so3.relative_angle_deg(P, R) < 0.2
    # A scaled rotation projects back onto the rotation; a reflection never comes out as one.
    np.testing.assert_allclose(so3.project(2.5 * R), R, atol=1e-12)
    assert np.linalg.det(so3.project(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)
    stack = so3.project(np.stack([noisy, np.diag([1.0, 1.0, -1.0])]))
    np.testing.assert_allclose(np.linalg.det(stack), [1.0, 1.0])


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="3, 3"):
        so3.angle_deg(np.eye(4))
    with pytest.raises(ValueError, match="finite"):
        so3.exp(np.array([np.nan, 0.0, 0.0]))
