"""The constant-FOV crop (rotenv.protocols.crop): its configuration (the paper's target scaled to the image,
values checked), the sampling map and homography against the paper's ray formula, the warp on analytic
frames (identity, a roll as an image rotation, depth recomputed in the rotated frame, invalid corners)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from helpers import axis_action
from rotenv.camera import Intrinsics, R_rot_ref_from_action, rot_from_action
from rotenv.protocols.crop import HomographyConfig, homography_matrix, source_coords, target_rays, warp_view
from rotenv.protocols.homography import make_source_renderer, source_camera_fovy_deg
from rotenv.sim.render import Frame


K240 = Intrinsics.from_fovy(42.5, 320, 240)


def test_env_default_is_the_papers_target_scaled_to_the_image():
    cfg = HomographyConfig.paper(640, 480)
    t, s = cfg.target, cfg.source
    assert t.fx == t.fy == pytest.approx(1300 * 640 / 1408) == pytest.approx(590.91, abs=0.01)
    assert (t.cx, t.cy, t.width, t.height) == (319.5, 239.5, 640, 480)
    assert cfg.target_fov_deg[0] == pytest.approx(56.9, abs=0.05)  # the paper's 56.9 deg horizontally
    assert s.fx == pytest.approx(610.94 * 640 / 1408) and (s.width, s.height) == (641, 641)
    assert cfg.source_fov_deg[0] == pytest.approx(98.1, abs=0.1)


def test_default_config_scales_the_paper():
    t = Intrinsics.from_fovy(42.5, 640, 480)
    cfg = HomographyConfig.default_for(t)
    s = cfg.source
    assert s.fx == pytest.approx(t.fy * 610.94 / 1300)
    assert s.fx == pytest.approx(290.04, abs=0.01)
    assert (s.width, s.height) == (669, 669) == (math.ceil(2 * s.fx * math.tan(math.radians(49.05))),) * 2
    assert (s.cx, s.cy) == (334.0, 334.0)
    assert source_camera_fovy_deg(cfg) == pytest.approx(98.1, abs=0.1)
    assert cfg.source_fov_deg[0] > cfg.target_fov_deg[0] and cfg.source_fov_deg[1] > cfg.target_fov_deg[1]


def test_config_validation_names_values():
    with pytest.raises(ValueError, match=r"must exceed the target's.*42\.50"):
        HomographyConfig(source=Intrinsics.from_fovy(30.0, 320, 240), target=K240)
    with pytest.raises(ValueError, match="Intrinsics"):
        HomographyConfig(source=np.eye(3), target=K240)
    off_centre = Intrinsics(145.0, 145.0, 100.0, 167.0, 335, 335)
    cfg = HomographyConfig(source=off_centre, target=K240)  # fine for warping ...
    with pytest.raises(ValueError, match="principal point"):  # ... but MuJoCo cannot render it
        make_source_renderer(None, np.zeros(0, np.int32), cfg)


def _smooth_frame(K: Intrinsics, seed: int = 0) -> Frame:
    """A smooth RGB image (so tiny sampling differences give tiny intensity differences), blocky ids,
    and a plane's depth."""
    h, w = K.height, K.width
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rgb = np.stack([127 + 100 * np.sin(u / 17.0 + seed), 127 + 100 * np.cos(v / 13.0),
                    127 + 100 * np.sin((u + v) / 29.0)], axis=-1).round().astype(np.uint8)
    inst = ((u // 40) + 3 * (v // 40)).astype(np.int32) % 7
    depth = (1.0 + 0.001 * u + 0.002 * v).astype(np.float32)
    return Frame(rgb=rgb, depth_m=depth, instance=inst)


def test_identity_reproduces_source_exactly():
    src = _smooth_frame(K240)
    out, valid = warp_view(src, K240, K240, np.eye(3), (320, 240), margin_px=0.0)
    assert valid.all()
    np.testing.assert_array_equal(out.rgb, src.rgb)
    np.testing.assert_array_equal(out.instance, src.instance)
    np.testing.assert_array_equal(out.depth_m, src.depth_m)
    # the default 1 px margin: only the outermost ring is invalid (and zeroed); the rest is exact
    out, valid = warp_view(src, K240, K240, np.eye(3), (320, 240))
    assert valid[1:-1, 1:-1].all() and not valid[0].any() and not valid[-1].any()
    assert not valid[:, 0].any() and not valid[:, -1].any()
    np.testing.assert_array_equal(out.rgb[1:-1, 1:-1], src.rgb[1:-1, 1:-1])
    np.testing.assert_array_equal(out.depth_m[1:-1, 1:-1], src.depth_m[1:-1, 1:-1])
    assert not out.rgb[0].any() and not out.depth_m[0].any() and not out.instance[0].any()


def test_sampling_map_is_the_papers_ray_formula():
    """Eq. 2 (normalised rays, then projection) == Eq. 4 (the homography) used by warp_view."""
    cfg = HomographyConfig.default_for(K240)
    R_a = R_rot_ref_from_action(np.radians([12.0, -7.0, 9.0]))
    x, y, wz = source_coords(cfg.source, cfg.target, R_a, (320, 240))
    r = target_rays(cfg.target, (320, 240))
    np.testing.assert_allclose(np.linalg.norm(r, axis=1), 1.0, atol=1e-12)
    p = (r @ R_a) @ cfg.source.K.T  # rows: K_s R_a^T r
    np.testing.assert_allclose(x.ravel(), p[:, 0] / p[:, 2], atol=2e-3)
    np.testing.assert_allclose(y.ravel(), p[:, 1] / p[:, 2], atol=2e-3)
    H = homography_matrix(cfg.source, cfg.target, R_a)
    np.testing.assert_allclose(H, cfg.source.K @ R_a.T @ np.linalg.inv(cfg.target.K))


def test_roll_is_an_image_rotation_about_the_principal_point():
    """Derivation of the sign. With K_s = K_t = K (square pixels) and R_a = Rot(a)^T, Rot(roll) = Rz(theta):
    u_s - c = Rz2(theta) (u - c), Rz2(t) = [[cos t, -sin t], [sin t, cos t]], i.e. dst(u) = src(c + Rz2(theta)
    (u - c)). cv2.getRotationMatrix2D(c, angle, 1) has linear part [[cos, sin], [-sin, cos]] = Rz2(-angle),
    and warpAffine without WARP_INVERSE_MAP samples dst(u) = src(M^-1 u) = src(c + Rz2(angle) (u - c)).
    So warp_view with roll +theta equals warpAffine with getRotationMatrix2D(c, +theta_deg, 1)."""
    K = K240
    src = _smooth_frame(K)
    theta_deg = 17.0
    R_a = R_rot_ref_from_action(np.array([math.radians(theta_deg), 0.0, 0.0]))
    out, valid = warp_view(src, K, K, R_a, (K.width, K.height))
    M = cv2.getRotationMatrix2D((K.cx, K.cy), theta_deg, 1.0)
    ref = cv2.warpAffine(src.rgb, M, (K.width, K.height), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    inner = cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert inner.mean() > 0.6
    diff = np.abs(out.rgb.astype(int) - ref.astype(int))[inner]
    assert diff.max() <= 2, diff.max()
    wrong = cv2.warpAffine(src.rgb, cv2.getRotationMatrix2D((K.cx, K.cy), -theta_deg, 1.0), (K.width, K.height))
    assert np.abs(out.rgb.astype(int) - wrong.astype(int))[inner].mean() > 20  # the other sign is far off
    # ids by nearest neighbour: the same rotation (up to rounding ties on block edges)
    ids = cv2.warpAffine(src.instance.astype(np.float32), M, (K.width, K.height), flags=cv2.INTER_NEAREST)
    assert np.mean(out.instance[inner] == ids[inner].astype(np.int32)) > 0.99


def _plane_depth(K: np.ndarray, n: np.ndarray, d: float, shape: tuple[int, int]) -> np.ndarray:
    """Planar depth of the plane n . X = d seen by a camera K: z = d / (n . K^-1 (u, v, 1))."""
    h, w = shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    q = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(K).T
    return d / (q @ n)


@pytest.mark.parametrize("n", [(0.0, 0.0, 1.0), (0.0, -0.5, 1.0), (0.3, 0.2, 1.0)])
@pytest.mark.parametrize("axis,angle_deg", [("pitch", 20.0), ("yaw", -20.0), ("roll", 30.0)])
def test_depth_is_recomputed_in_the_rotated_frame(n, axis, angle_deg):
    cfg = HomographyConfig.default_for(K240)
    s, t = cfg.source, cfg.target
    n = np.asarray(n) / np.linalg.norm(n)
    d = 0.8
    depth_s = _plane_depth(s.K, n, d, (s.height, s.width)).astype(np.float32)
    src = Frame(rgb=np.zeros((s.height, s.width, 3), np.uint8), depth_m=depth_s,
                instance=np.ones((s.height, s.width), np.int32))
    R_a = R_rot_ref_from_action(axis_action(axis, angle_deg))
    out, valid = warp_view(src, s, t, R_a, (t.width, t.height))
    assert valid.mean() > 0.95
    # the plane in the rotated frame: n_a . X_a = d with n_a = R_a n
    truth = _plane_depth(t.K, R_a @ n, d, (t.height, t.width))[valid]
    rel = np.abs(out.depth_m[valid] - truth) / truth
    # nearest-neighbour quantisation: the point is a true plane point within ~0.7 source px of the ray
    assert rel.max() < 5e-3 and np.median(rel) < 2e-3
    # naive: warp the source z itself (nearest neighbour) -- differs unless the rotation is a roll
    x, y, _ = source_coords(s, t, R_a, (t.width, t.height))
    naive = depth_s[np.rint(y[valid]).astype(int), np.rint(x[valid]).astype(int)]
    naive_rel = np.abs(naive - truth) / truth
    if axis == "roll":  # z is invariant under a roll: recomputed == naive
        np.testing.assert_allclose(out.depth_m[valid], naive, rtol=1e-6)
    else:
        assert np.median(naive_rel) > 0.02
        assert np.median(rel) < 0.1 * np.median(naive_rel)


def test_roll_30_with_equal_intrinsics_leaves_corners_invalid():
    K = K240
    src = _smooth_frame(K)
    R_a = R_rot_ref_from_action(np.array([math.radians(30.0), 0.0, 0.0]))
    out, valid = warp_view(src, K, K, R_a, (K.width, K.height))
    h, w = valid.shape
    for (v, u) in [(0, 0), (0, w - 1), (h - 1, 0), (h - 1, w - 1)]:
        assert not valid[v, u]
    assert valid[h // 2 - 20: h // 2 + 20, w // 2 - 20: w // 2 + 20].all()
    assert 0.05 < 1 - valid.mean() < 0.5
    inv = ~valid
    assert not out.rgb[inv].any() and not out.depth_m[inv].any() and not out.instance[inv].any()
    # the same rotation from the wide default source leaves nothing invalid
    cfg = HomographyConfig.default_for(K)
    _, valid_wide = warp_view(_smooth_frame(cfg.source), cfg.source, K, R_a, (K.width, K.height))
    assert valid_wide.all()


def test_true_rerender_and_homography_use_the_same_rotation_convention():
    """Rot(a) moves the camera, R_a = Rot(a)^T moves the points: a world point straight ahead at a = 0
    must appear where the homography puts it."""
    R_a = R_rot_ref_from_action(axis_action("yaw", 15.0))
    X0 = np.array([0.0, 0.0, 1.0])  # on the reference optical axis
    Xa = R_a @ X0
    u_t = K240.K @ Xa / Xa[2]  # where the rotated camera sees it
    H = homography_matrix(K240, K240, R_a)
    u_s = H @ u_t
    np.testing.assert_allclose(u_s[:2] / u_s[2], [K240.cx, K240.cy], atol=1e-9)
    # yawing the camera right (+yaw about y: z turns towards +x) moves the point to the image's left
    assert np.allclose(rot_from_action(axis_action("yaw", 15.0)) @ [0, 0, 1],
                       [math.sin(math.radians(15)), 0, math.cos(math.radians(15))])
    assert u_t[0] < K240.cx
