"""Rotation primitives against closed forms (Rodrigues, known axis-angle rotations)."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv.metrics.rotation import (
    geodesic_angle_deg,
    project_to_so3,
    relative_angle_deg,
    so3_exp,
    so3_log,
)


def _rodrigues(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Independent rotation matrix: I + sin(a) K + (1 - cos(a)) K^2."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1 - np.cos(angle_rad)) * K @ K


def _random_axes(n: int, seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


@pytest.mark.parametrize("angle_deg", [0.0, 0.5, 5.0, 30.0, 90.0, 135.0, 179.0, 180.0])
def test_geodesic_angle_of_known_axis_angle(angle_deg: float) -> None:
    for axis in np.vstack([np.eye(3), _random_axes(5)]):
        R = _rodrigues(axis, np.radians(angle_deg))
        assert geodesic_angle_deg(R) == pytest.approx(angle_deg, abs=1e-6)
        assert geodesic_angle_deg(R.T) == pytest.approx(angle_deg, abs=1e-6)


def test_geodesic_angle_is_clipped_not_nan() -> None:
    # trace slightly above 3 or below -1 from rounding must give 0 / 180, not NaN.
    assert geodesic_angle_deg(np.eye(3) * (1 + 1e-12)) == 0.0
    assert geodesic_angle_deg(np.diag([1.0, -1.0, -1.0]) * (1 + 1e-12)) == pytest.approx(180.0)


def test_relative_angle_is_angle_of_R1T_R2_and_left_invariant() -> None:
    rng = np.random.default_rng(1)
    for a1, a2 in zip(_random_axes(6, 2), _random_axes(6, 3)):
        R1 = _rodrigues(a1, rng.uniform(0, np.pi))
        R2 = _rodrigues(a2, rng.uniform(0, np.pi))
        Q = _rodrigues(rng.normal(size=3), rng.uniform(0, np.pi))
        expected = geodesic_angle_deg(R1.T @ R2)
        assert relative_angle_deg(R1, R2) == pytest.approx(expected, abs=1e-9)
        assert relative_angle_deg(R2, R1) == pytest.approx(expected, abs=1e-6)
        assert relative_angle_deg(Q @ R1, Q @ R2) == pytest.approx(expected, abs=1e-6)
    axis = np.array([0.0, 0.0, 1.0])
    assert relative_angle_deg(_rodrigues(axis, 0.3), _rodrigues(axis, 0.8)) == pytest.approx(np.degrees(0.5))


def test_so3_exp_matches_rodrigues_and_log_inverts_it() -> None:
    rng = np.random.default_rng(4)
    for axis in _random_axes(10, 5):
        angle = rng.uniform(0.0, np.pi - 1e-3)
        w = axis * angle
        np.testing.assert_allclose(so3_exp(w), _rodrigues(axis, angle), atol=1e-12)
        np.testing.assert_allclose(so3_log(so3_exp(w)), w, atol=1e-9)
    np.testing.assert_allclose(so3_exp(np.zeros(3)), np.eye(3))
    np.testing.assert_allclose(so3_log(np.eye(3)), np.zeros(3), atol=1e-15)


def test_project_to_so3_gives_proper_rotation() -> None:
    rng = np.random.default_rng(6)
    R = _rodrigues(rng.normal(size=3), 1.1)
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    P = project_to_so3(noisy)
    np.testing.assert_allclose(P.T @ P, np.eye(3), atol=1e-12)
    assert np.linalg.det(P) == pytest.approx(1.0)
    assert relative_angle_deg(P, R) < 0.2
    # A scaled rotation projects back onto the rotation; a reflection never comes out as one.
    np.testing.assert_allclose(project_to_so3(2.5 * R), R, atol=1e-12)
    assert np.linalg.det(project_to_so3(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError):
        geodesic_angle_deg(np.eye(4))
    with pytest.raises(ValueError):
        so3_exp(np.array([np.nan, 0.0, 0.0]))
