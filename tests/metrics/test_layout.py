"""Layout metrics (rotenv.metrics.layout) against naive and analytic cases (docs/metrics.md), and ICP-C on
solids of revolution: it does not count a turn about the axis and counts every other rotation.

The two views carry the same canonical samples in the symmetry cases, as they do in the env for a
reconstructor that returns one mesh for both views (oracle, prior_bias): that is the case in which plain
point-to-point ICP can undo such a turn exactly and would count it. Expected values come from the
construction (the turn, the tilt of the axis), and which kinds are solids of revolution from the object
set's own symmetry labels."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from rotenv import so3
from rotenv.camera import R_rot_ref_from_action
from rotenv.metrics.canonical import revolution_axes
from rotenv.metrics.layout import (
    angle_modulo_revolution_deg,
    icp_c_deg,
    rot_err_deg,
    scale_drift,
    to_reference_frame,
    trans_drift,
)
from rotenv.metrics.pointcloud import sample_surface
from rotenv.sim import objects as O


#: Measured errors of the cases below (exact inputs: the same points, exact rotations): rot_err_deg <= 1.4e-14
#: deg (matrix algebra and atan2 angles); ICP-C <= 3.6e-14 deg (ICP on exactly corresponding points converges
#: to the exact rotation). Tolerances leave ~100x (ICP ~1000x) for other machines' BLAS and open3d rounding.
EXACT_DEG = 1e-12
ICP_EXACT_DEG = 1e-10


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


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


AXIAL_KINDS = ("can", "bowl", "bottle", "cup")
ASYMMETRIC_KINDS = ("mug", "wedge", "l_block", "box", "book", "example_drill")
#: a placement of the reference view's layout (canonical -> camera), 35 deg about a generic axis
R0 = Rotation.from_rotvec(np.radians(35.0) * np.array([0.6, -0.3, 0.74]) / np.linalg.norm([0.6, -0.3, 0.74])).as_matrix()
T0 = np.array([0.05, -0.02, 0.6])
#: the known camera motion between the views, undone before the comparison
R_CAM = R_rot_ref_from_action(np.radians([-20.0, 8.0, 5.0]))
#: exact ICP on paired samples leaves ~1e-13 deg (measured on these cases: <= 5e-14 for the solids of
#: revolution, <= 1.3e-12 for the others)
PAIRED_ICP_EXACT_DEG = 1e-10


def _rot(axis: np.ndarray, deg: float) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, dtype=float) / np.linalg.norm(axis)).as_matrix()


def _asset(kind: str, seed: int) -> O.ObjectAsset:
    return O.sample_object(kind, np.random.default_rng(seed))


def _views(asset: O.ObjectAsset, E_canon: np.ndarray, n: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X_ref, X_rot_in_ref, C): the same canonical samples C placed by the reference layout ``R0`` and by a
    rotated-view layout that is off by ``E_canon`` in the canonical frame, seen by the moved camera and brought
    back to the reference frame."""
    C = sample_surface(asset.canonical_mesh, n, seed=3)
    s = asset.scale_m
    X_ref = s * C @ R0.T + T0
    X_rot = (s * C @ (R0 @ E_canon).T + T0) @ R_CAM.T  # what the rotated camera's reconstruction holds
    return X_ref, to_reference_frame(X_rot, R_CAM), C


def _axes_cam(asset: O.ObjectAsset, R_layout: np.ndarray = R0) -> np.ndarray:
    return R_layout[:, list(revolution_axes(asset.canonical_mesh))].T


@pytest.mark.parametrize("kind", AXIAL_KINDS)
def test_icp_c_does_not_count_a_turn_about_the_axis(kind: str) -> None:
    for seed in (0, 1):
        a = _asset(kind, seed)
        for turn in (5.0, 12.0, 20.0, 30.0, 45.0):
            X_ref, X_back, _ = _views(a, _rot([0, 0, 1], turn))
            assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) < PAIRED_ICP_EXACT_DEG, (kind, seed, turn)
        # what the fix is about: the same paired clouds without the symmetry give the turn exactly
        X_ref, X_back, _ = _views(a, _rot([0, 0, 1], 8.0))
        assert icp_c_deg(X_ref, X_back) == pytest.approx(8.0, abs=PAIRED_ICP_EXACT_DEG)


@pytest.mark.parametrize("kind", AXIAL_KINDS)
def test_icp_c_counts_the_tilt_of_the_axis(kind: str) -> None:
    a = _asset(kind, 2)
    for turn, tilt_axis, tilt in ((0.0, [1, 0, 0], 10.0), (25.0, [0.3, 1, 0], 6.0), (-15.0, [1, -1, 0], 14.0)):
        X_ref, X_back, _ = _views(a, _rot(tilt_axis, tilt) @ _rot([0, 0, 1], turn))
        assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) == pytest.approx(tilt, abs=PAIRED_ICP_EXACT_DEG)
    # prior_bias-like: the rotated view follows half of a 20 deg camera roll; only the axis' tilt counts
    w = 0.5 * Rotation.from_matrix(R_CAM).as_rotvec()
    E_cam = Rotation.from_rotvec(-w).as_matrix()  # error in the reference camera frame
    u = R0[:, 2]
    expected = np.degrees(np.arccos(np.clip(u @ (E_cam @ u), -1.0, 1.0)))
    X_ref, X_back, _ = _views(a, R0.T @ E_cam @ R0)
    assert expected > 2.0
    assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) == pytest.approx(expected, abs=PAIRED_ICP_EXACT_DEG)


@pytest.mark.parametrize("kind", ASYMMETRIC_KINDS)
def test_icp_c_counts_the_same_turn_of_an_asymmetric_object(kind: str) -> None:
    a = _asset(kind, 0)
    assert revolution_axes(a.canonical_mesh) == ()
    for turn in (5.0, 12.0, 20.0):
        X_ref, X_back, _ = _views(a, _rot([0, 0, 1], turn))
        assert icp_c_deg(X_ref, X_back, symmetry_axes=_axes_cam(a)) == pytest.approx(turn, abs=PAIRED_ICP_EXACT_DEG), turn


def test_a_sphere_shows_no_rotation() -> None:
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    C = sample_surface(ball, 300, seed=1)
    X_ref = 0.1 * C @ R0.T + T0
    X_rot = 0.1 * C @ (R0 @ _rot([1, 2, 3], 8.0)).T + T0
    axes = R0[:, list(revolution_axes(ball))].T
    assert icp_c_deg(X_ref, X_rot, symmetry_axes=axes) == 0.0
    assert icp_c_deg(X_ref, X_rot) == pytest.approx(8.0, abs=PAIRED_ICP_EXACT_DEG)  # paired samples: plain ICP sees it


def test_angle_modulo_revolution_analytic() -> None:
    u = np.array([0.0, 0.6, 0.8])
    w = np.array([1.0, 0.0, 0.0])  # perpendicular to u
    for turn in (-170.0, -30.0, 0.0, 1e-5, 45.0, 179.0):
        assert angle_modulo_revolution_deg(_rot(u, turn), u) == pytest.approx(0.0, abs=1e-9)
        for tilt in (1e-7, 3.0, 60.0, 179.9):
            for R in (_rot(w, tilt) @ _rot(u, turn), _rot(u, turn) @ _rot(w, tilt)):
                assert angle_modulo_revolution_deg(R, 5.0 * u) == pytest.approx(tilt, rel=1e-9, abs=1e-12)
    R = _rot([1, 2, 3], 33.0)
    assert angle_modulo_revolution_deg(R) == pytest.approx(33.0, abs=1e-9)
    assert angle_modulo_revolution_deg(R, np.zeros((0, 3))) == pytest.approx(33.0, abs=1e-9)
    assert angle_modulo_revolution_deg(R, np.array([u, w])) == 0.0
    for bad in (np.zeros(3), np.array([u, 2 * u]), np.array([[np.nan, 0, 1]]), np.ones((2, 2))):
        with pytest.raises(ValueError):
            angle_modulo_revolution_deg(R, bad)
