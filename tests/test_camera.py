"""Camera conventions (docs/conventions.md) checked against independent constructions."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rotenv.camera import Intrinsics, R_rot_ref_from_action, action_from_rot, backproject, project, rot_from_action


def test_single_axis_rotations_are_about_the_stated_camera_axes():
    th = 0.3
    # roll about the optical axis z, pitch about x, yaw about y, right-handed
    np.testing.assert_allclose(rot_from_action([th, 0, 0]), Rotation.from_rotvec([0, 0, th]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rot_from_action([0, th, 0]), Rotation.from_rotvec([th, 0, 0]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rot_from_action([0, 0, th]), Rotation.from_rotvec([0, th, 0]).as_matrix(), atol=1e-12)


def test_point_mapping_is_the_transpose():
    a = np.array([0.2, -0.1, 0.15])
    R_a = R_rot_ref_from_action(a)
    # a world point fixed in space: expressed in the rotated camera axes it is Rot(a)^T x_0
    x0 = np.array([0.1, -0.2, 0.8])
    rot = rot_from_action(a)
    np.testing.assert_allclose(R_a @ x0, np.linalg.solve(rot, x0), atol=1e-12)
    np.testing.assert_allclose(action_from_rot(rot), a, atol=1e-12)


def test_positive_yaw_moves_points_left_in_the_image():
    # yaw about +y (down) turns the optical axis towards +x (right): a point straight ahead moves left
    K = Intrinsics.from_fovy(42.5, 640, 480).K
    x0 = np.array([[0.0, 0.0, 1.0]])
    u0 = project(x0, K)[0]
    ua = project((R_rot_ref_from_action([0, 0, 0.1]) @ x0.T).T, K)[0]
    assert ua[0] < u0[0] - 10


def test_intrinsics_from_fovy_are_mujocos_pinhole():
    # MuJoCo's fovy is the vertical field of view: f = (H / 2) / tan(fovy / 2), square pixels, principal point
    # at the image centre, pixel centres at integers (OpenCV): (W - 1) / 2, (H - 1) / 2
    intr = Intrinsics.from_fovy(42.5, 640, 480)
    f = 240.0 / np.tan(np.radians(42.5 / 2.0))  # 617.16 px
    assert intr.fy == pytest.approx(f, rel=1e-12) and intr.fx == intr.fy
    assert (intr.cx, intr.cy) == (319.5, 239.5)
    np.testing.assert_allclose(intr.K, [[f, 0, 319.5], [0, f, 239.5], [0, 0, 1]], rtol=1e-12)
    assert intr.fovy_deg == pytest.approx(42.5, abs=1e-12)
    # the D435 colour stream's fy ~ 614 px (vertical FOV 2 atan(240 / 614) = 42.7 deg): fovy 42.5 deg is 0.51 %
    # above it (robots/panda/panda.xml)
    assert 614.0 < f < 614.0 * 1.006
    # other sizes scale with the height
    assert Intrinsics.from_fovy(42.5, 320, 240).fy == pytest.approx(f / 2, rel=1e-12)


def test_backproject_then_project_roundtrip():
    K = Intrinsics.from_fovy(50, 64, 48).K
    depth = np.random.default_rng(0).uniform(0.3, 2.0, (48, 64)).astype(np.float32)
    pts = backproject(depth, K).reshape(-1, 3)
    uv = project(pts, K)
    vv, uu = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(uv[:, 0], uu.ravel(), atol=1e-3)
    np.testing.assert_allclose(uv[:, 1], vv.ravel(), atol=1e-3)
    np.testing.assert_allclose(pts[:, 2], depth.ravel(), rtol=1e-6)
