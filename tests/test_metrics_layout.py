"""Layout metrics against naive and analytic cases (docs/metrics.md)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rotenv.camera import R_rot_ref_from_action
from rotenv.metrics.layout import (
    icp_c_deg,
    rot_err_deg,
    scale_drift,
    to_reference_frame,
    trans_drift,
)
from rotenv.metrics.pointcloud import chamfer_distance
from rotenv import so3


#: Measured errors of the cases below (exact inputs: the same points, exact rotations): rot_err_deg <= 1.4e-14
#: deg (matrix algebra and atan2 angles); ICP-C <= 3.6e-14 deg (ICP on exactly corresponding points converges
#: to the exact rotation). Tolerances leave ~100x (ICP ~1000x) for other machines' BLAS and open3d rounding.
EXACT_DEG = 1e-12
ICP_EXACT_DEG = 1e-10


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


def test_chamfer_matches_brute_force_double_loop() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(37, 3))
    b = rng.normal(size=(53, 3)) + 0.3
    d_ab = [min(np.sqrt(sum((p[k] - q[k]) ** 2 for k in range(3))) for q in b) for p in a]
    d_ba = [min(np.sqrt(sum((p[k] - q[k]) ** 2 for k in range(3))) for p in a) for q in b]
    expected = 0.5 * (sum(d_ab) / len(d_ab) + sum(d_ba) / len(d_ba))
    assert chamfer_distance(a, b) == pytest.approx(expected, rel=1e-12)
    assert chamfer_distance(b, a) == pytest.approx(expected, rel=1e-12)
    assert chamfer_distance(a, a) == 0.0


def test_scale_drift_analytic_and_symmetric() -> None:
    assert scale_drift(2.0, 3.0) == pytest.approx(0.5)
    assert scale_drift(3.0, 2.0) == pytest.approx(0.5)
    assert scale_drift(0.1, 0.1) == 0.0
    assert scale_drift(0.2, 0.1) == pytest.approx(1.0)
    for s0, s1 in np.random.default_rng(1).uniform(0.01, 2.0, size=(10, 2)):
        assert scale_drift(s0, s1) == pytest.approx(scale_drift(s1, s0))
        assert scale_drift(s0, s1) >= 0.0
    for bad in [(0.0, 1.0), (1.0, -1.0), (np.nan, 1.0)]:
        with pytest.raises(ValueError):
            scale_drift(*bad)


def test_trans_drift_hand_computed() -> None:
    Rz90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # ref -> rotated frame
    t_ref = np.array([1.0, 0.0, 0.0])
    # A prediction that follows the camera: t_rot = R t_ref = (0, 1, 0).
    assert trans_drift(t_ref, np.array([0.0, 1.0, 0.0]), Rz90, L_diag=2.0) == pytest.approx(0.0, abs=1e-15)
    # R^T (0, 1, 0.5) = (1, 0, 0.5): off by 0.5 m along z, over L_diag = 2 m.
    assert trans_drift(t_ref, np.array([0.0, 1.0, 0.5]), Rz90, L_diag=2.0) == pytest.approx(0.25)
    # With a camera translation t_rot_ref = (0, 0, 0.5) the same t_rot is exact again.
    assert trans_drift(
        t_ref, np.array([0.0, 1.0, 0.5]), Rz90, L_diag=2.0, t_rot_ref=np.array([0.0, 0.0, 0.5])
    ) == pytest.approx(0.0, abs=1e-15)
    with pytest.raises(ValueError):
        trans_drift(t_ref, t_ref, np.eye(3), L_diag=0.0)


def test_to_reference_frame_inverts_the_camera_motion() -> None:
    rng = np.random.default_rng(2)
    R = so3.exp(rng.normal(size=3))
    t = rng.normal(size=3)
    x_ref = rng.normal(size=(20, 3))
    x_rot = np.array([R @ x + t for x in x_ref])  # column-vector convention, point by point
    np.testing.assert_allclose(to_reference_frame(x_rot, R, t), x_ref, atol=1e-12)
    np.testing.assert_allclose(to_reference_frame(x_ref @ R.T, R), x_ref, atol=1e-12)


@pytest.mark.parametrize("theta_deg", [-25.0, 5.0, 20.0])
def test_rot_err_is_theta_when_stuck_and_zero_when_following(theta_deg: float) -> None:
    rng = np.random.default_rng(3)
    R_ref_pred = so3.exp(rng.normal(size=3))
    for axis in range(3):  # roll, pitch, yaw
        action = np.zeros(3)
        action[axis] = np.radians(theta_deg)
        R_a = R_rot_ref_from_action(action)
        # Prediction stuck to the image: it does not follow the camera -> error |theta|.
        assert rot_err_deg(R_ref_pred, R_ref_pred, R_a) == pytest.approx(abs(theta_deg), abs=EXACT_DEG)
        # Prediction that follows the camera exactly -> 0.
        assert rot_err_deg(R_ref_pred, R_a @ R_ref_pred, R_a) == pytest.approx(0.0, abs=EXACT_DEG)
        # Following a fraction (1 - alpha) of the rotation (the prior_bias model) -> alpha |theta|.
        alpha = 0.3
        R_part = so3.exp((1 - alpha) * so3.log(R_a)) @ R_ref_pred
        assert rot_err_deg(R_ref_pred, R_part, R_a) == pytest.approx(alpha * abs(theta_deg), abs=EXACT_DEG)


def _asymmetric_cloud(n: int = 1500, seed: int = 0) -> np.ndarray:
    """Points on a 1 x 0.6 x 0.3 box plus an off-centre lump (no rotational symmetry), 1.2 m ahead."""
    box = trimesh.creation.box((1.0, 0.6, 0.3))
    lump = trimesh.creation.icosphere(subdivisions=2, radius=0.15)
    lump.apply_translation([0.35, 0.2, 0.2])
    pts_box, _ = trimesh.sample.sample_surface(box, n, seed=seed)
    pts_lump, _ = trimesh.sample.sample_surface(lump, n // 3, seed=seed + 1)
    return np.vstack([pts_box, pts_lump]) + np.array([0.3, -0.1, 1.2])


def test_icp_c_is_zero_for_identical_and_translated_clouds() -> None:
    X = _asymmetric_cloud()
    assert icp_c_deg(X, X) < ICP_EXACT_DEG
    assert icp_c_deg(X, X + np.array([0.05, -0.02, 0.1])) < ICP_EXACT_DEG


def test_icp_c_is_zero_when_the_reconstruction_follows_the_camera() -> None:
    X_ref = _asymmetric_cloud()
    R_a = R_rot_ref_from_action(np.radians([20.0, -10.0, 15.0]))
    X_rot = X_ref @ R_a.T  # what the rotated camera sees of the same object
    assert icp_c_deg(X_ref, to_reference_frame(X_rot, R_a)) < ICP_EXACT_DEG


@pytest.mark.parametrize("theta_deg", [5.0, 10.0, 20.0, 30.0])
def test_icp_c_recovers_the_object_rotation(theta_deg: float) -> None:
    X_ref = _asymmetric_cloud()
    c = X_ref.mean(axis=0)
    R_a = R_rot_ref_from_action(np.radians([10.0, 5.0, -5.0]))
    for axis in ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.3, -0.8, 0.5]):
        E = so3.exp(np.radians(theta_deg) * _unit(axis))  # reconstruction error, about the object's centre
        X_rot = ((X_ref - c) @ E.T + c + np.array([0.02, 0.0, -0.03])) @ R_a.T
        assert icp_c_deg(X_ref, to_reference_frame(X_rot, R_a)) == pytest.approx(theta_deg, abs=ICP_EXACT_DEG)


def test_icp_c_rejects_empty_clouds() -> None:
    with pytest.raises(ValueError):
        icp_c_deg(np.zeros((0, 3)), np.zeros((5, 3)))
