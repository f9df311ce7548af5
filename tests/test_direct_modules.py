"""Direct tests of modules otherwise reached only through the env or the CLI (``evaluation``, ``pipeline``,
``overlay``, ``assets``) or only with bad input (the ``oracle`` / ``prior_bias`` reconstructors, ``bench``,
``agents.study``), each against an analytic case or an independent computation.

Frames: OpenCV camera (x right, y down, z forward), metres; ``x_cur = R_a x_ref + t_a`` for the camera motion.
"""
from __future__ import annotations

from pathlib import Path

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from rotenv.envs import overlay
from rotenv.evaluation import pair as evaluation
from rotenv.pipeline import pipeline
from rotenv.sim import assets
from rotenv.metrics.physics import convex_hull3
from rotenv.observation import Observation, ObjectTruth, PointMap, Privileged
from rotenv.recon.base import ObjectRecon
from rotenv.recon.reference import Oracle, PriorBias

REPO = Path(__file__).resolve().parent.parent


def _rot(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two vectors with atan2 (accurate near 0 and 180 deg)."""
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v)))


# ------------------------------------------------------------------------------------------- rotenv.evaluation.pair

#: canonical box of unequal extents (no symmetry of revolution), inside [-0.5, 0.5]^3
_BOX = trimesh.creation.box(extents=(1.0, 0.6, 0.3))
_C = trimesh.sample.sample_surface(_BOX, 500, seed=1)[0]  # canonical samples, shared by both views


def _result(R, t, s, C=_C, gar_R=None) -> pipeline.ObjectResult:
    return pipeline.ObjectResult(ObjectRecon(_BOX, np.asarray(R, float), np.asarray(t, float), float(s)),
                                 canonical_points=C, canonical_hull=convex_hull3(_BOX.vertices), gar_R=gar_R,
                                 segment_points=np.zeros((0, 3)), observed_points=np.zeros((0, 3)))


def _view(objs) -> pipeline.ViewResult:
    return pipeline.ViewResult(PointMap(np.zeros((2, 2, 3), np.float32), np.zeros((2, 2), bool), np.eye(3)),
                               list(objs), {})


R0 = _rot((0.3, -1.0, 0.4), 35.0)
T0 = (np.array([0.12, 0.0, 1.0]), np.array([-0.12, 0.05, 1.1]))
S0 = (0.10, 0.08)
R_A = _rot((1.0, 2.0, -0.5), 12.0)        # reference -> current camera rotation (12 deg)
T_A = np.array([0.01, -0.02, 0.005])       # and a small camera translation (robot motion)


def _ref_view() -> pipeline.ViewResult:
    return _view([_result(R0, T0[k], S0[k]) for k in range(2)])


def test_compare_views_zero_for_layouts_that_follow_the_camera():
    """A reconstruction that moves exactly with the camera has zero drift in every channel."""
    cur = _view([_result(R_A @ R0, R_A @ T0[k] + T_A, S0[k], C=_C.copy()) for k in range(2)])
    m = evaluation.compare_views(_ref_view(), cur, np.array([True, True]), R_A, T_A, n_slots=2)
    assert m["valid"].tolist() == [True, True]
    # measured: rot_err 4e-15 deg, icp_c 3e-14 deg, trans_drift 8e-16, rot_can 2e-16 deg
    assert np.max(m["rot_err_deg"]) < 1e-12
    assert np.max(m["icp_c_deg"]) < 1e-10
    assert np.max(m["trans_drift"]) < 1e-13
    assert np.max(m["scale_drift"]) == 0.0
    assert np.max(m["rot_can_deg"]) < 1e-10  # equal canonical samples in distinct arrays: ICP from identity


def test_compare_views_stuck_layout_scores_the_camera_rotation():
    """A layout stuck to the image (R, t and s unchanged in camera coordinates while the camera turns by
    12 deg) scores 12 deg of rotation error and ICP-C, and a translation drift |t_0 - R_a^T (t_0 - t_a)| /
    L_diag, with L_diag computed here from the reference cloud."""
    cur = _view([_result(R0, T0[k], S0[k]) for k in range(2)])
    m = evaluation.compare_views(_ref_view(), cur, np.array([True, True]), R_A, T_A, n_slots=2)
    for k in range(2):
        assert m["rot_err_deg"][k] == pytest.approx(12.0, abs=1e-9)   # measured error 2e-15 deg
        assert m["icp_c_deg"][k] == pytest.approx(12.0, abs=1e-9)     # measured 2e-14 deg (paired samples)
        X0 = S0[k] * _C @ R0.T + T0[k]
        L = np.linalg.norm(X0.max(axis=0) - X0.min(axis=0))
        expect = np.linalg.norm(T0[k] - R_A.T @ (T0[k] - T_A)) / L
        assert m["trans_drift"][k] == pytest.approx(expect, rel=1e-12)
        assert m["scale_drift"][k] == 0.0
    grown = _view([_result(R_A @ R0, R_A @ T0[k] + T_A, S0[k] * 1.25) for k in range(2)])
    m = evaluation.compare_views(_ref_view(), grown, np.array([True, True]), R_A, T_A, n_slots=2)
    np.testing.assert_allclose(m["scale_drift"], [0.25, 0.25], atol=1e-12)
    np.testing.assert_allclose(m["rot_err_deg"], [0.0, 0.0], atol=1e-9)


def test_compare_views_accuracy_and_gar_channels():
    """tilt_err_deg is the angle between the predicted and the true upright axis R e_z in the current view;
    GAR's channels use gar_R (here: the true rotation, so 0 drift and 0 tilt)."""
    R_true = [R_A @ R0, R_A @ R0]
    tilt = _rot((1.0, 0.0, 0.0), 7.0)  # a 7 deg turn about an axis orthogonal to the object's upright axis
    R_pred = R_A @ R0 @ tilt
    ref = _view([_result(R0, T0[k], S0[k], gar_R=R0) for k in range(2)])
    cur = _view([_result(R_pred, R_A @ T0[k] + T_A, S0[k], gar_R=R_true[k]) for k in range(2)])
    truth = tuple(ObjectTruth("box", "box", "none", _BOX, S0[k], R_true[k], R_A @ T0[k] + T_A) for k in range(2))
    m = evaluation.compare_views(ref, cur, np.array([True, True]), R_A, T_A, n_slots=2, truth_cur=truth)
    expect = _angle_deg(R_pred[:, 2], R_true[0][:, 2])
    assert expect == pytest.approx(7.0, abs=1e-9)
    np.testing.assert_allclose(m["tilt_err_deg"], [expect, expect], atol=1e-9)
    np.testing.assert_allclose(m["gar_tilt_err_deg"], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(m["rot_err_deg"], [7.0, 7.0], atol=1e-9)
    assert np.max(m["gar_rot_err_deg"]) < 1e-9 and np.max(m["gar_icp_c_deg"]) < 1e-6


def test_compare_views_invalid_and_padded_slots_are_nan():
    """An object the visibility filter rejected, one whose reconstruction failed and the padding slots get NaN
    (and valid False); PenRate needs two valid objects."""
    ref = _view([_result(R0, T0[0], S0[0]), _result(R0, T0[1], S0[1]), _result(R0, T0[1], S0[1])])
    cur = _view([_result(R_A @ R0, R_A @ T0[0], S0[0]), _result(R_A @ R0, R_A @ T0[1], S0[1]),
                 pipeline.ObjectResult(None, error="boom")])
    m = evaluation.compare_views(ref, cur, np.array([True, False, True]), R_A, np.zeros(3), n_slots=5)
    assert m["valid"].tolist() == [True, False, False, False, False]
    for key in evaluation.PER_OBJECT_METRICS:
        assert np.isfinite(m[key][0]) and np.isnan(m[key][1:]).all(), key
    assert np.isnan(m["pen_rate"]) and np.isnan(m["pen_rate_delta"])


def test_compare_views_pen_rate_delta_is_current_minus_reference():
    """Two boxes apart in the reference view and interpenetrating in the current one: PenRate 1 now, 0 before,
    delta +1 (a penetration the rotation introduced); the GAR versions follow gar_R."""
    ref = _view([_result(np.eye(3), (0.0, 0.0, 1.0), 0.1, gar_R=np.eye(3)),
                 _result(np.eye(3), (0.3, 0.0, 1.0), 0.1, gar_R=np.eye(3))])
    cur = _view([_result(np.eye(3), (0.0, 0.0, 1.0), 0.1, gar_R=np.eye(3)),
                 _result(np.eye(3), (0.05, 0.0, 1.0), 0.1, gar_R=np.eye(3))])  # 50 % of 0.1 m overlap along x
    m = evaluation.compare_views(ref, cur, np.array([True, True]), np.eye(3), np.zeros(3), n_slots=2)
    assert (m["pen_rate"], m["pen_rate_ref"], m["pen_rate_delta"]) == (1.0, 0.0, 1.0)
    assert (m["gar_pen_rate"], m["gar_pen_rate_ref"], m["gar_pen_rate_delta"]) == (1.0, 0.0, 1.0)
    back = evaluation.compare_views(cur, ref, np.array([True, True]), np.eye(3), np.zeros(3), n_slots=2)
    assert back["pen_rate_delta"] == -1.0


def test_scene_depth_errors_analytic():
    """AbsRel of a depth 1 % too far is 0.01 when metric and 0 after median alignment; normals are unchanged
    by a global scale (0 deg)."""
    v, u = np.mgrid[0:48, 0:64]
    depth = (1.0 + 0.01 * u + 0.02 * v).astype(np.float32)  # a tilted plane
    K = np.array([[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]])
    far = (depth * np.float32(1.01)).astype(np.float32)
    rel, nerr = evaluation.scene_depth_errors(PointMap.from_depth(far, K), depth, K)
    assert rel == pytest.approx(0.01, abs=1e-6) and nerr < 1e-2
    rel, _ = evaluation.scene_depth_errors(PointMap.from_depth(far, K, is_metric=False), depth, K)
    assert rel < 1e-6


# --------------------------------------------------------------------------------------------- rotenv.pipeline.pipeline

_K = np.array([[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]])
_UP = np.array([0.0, -0.5, -np.sqrt(3.0) / 2.0])  # geometric's default up prior (camera frame)


def _patch_scene():
    """A 64x48 view: object 1 a fronto-parallel 30x10-pixel rectangle at 1 m, object 2 a 5x4-pixel speck
    (too few points for geometric), background invalid (depth 0)."""
    inst = np.zeros((48, 64), np.int32)
    depth = np.zeros((48, 64), np.float32)
    inst[20:30, 10:40] = 1
    depth[20:30, 10:40] = 1.0
    inst[5:9, 50:55] = 2
    depth[5:9, 50:55] = 1.5
    obs = Observation(rgb=np.zeros((48, 64, 3), np.uint8), instance=inst, K=_K, n_objects=2)
    priv = Privileged(truth=(), R_cur_ref=np.eye(3), t_cur_ref=np.zeros(3), gravity_cam=-_UP, depth_gt_m=depth)
    return obs, priv


def test_pipeline_geometric_on_a_planar_patch():
    """geometric's box for a planar rectangle, from the pixel grid: +Z = the up prior, X = the image's x axis
    (the longer side; PCA is exact by the patch's symmetry, sign towards +x), Y = Z x X; t = the centre of the
    rectangle, s = its width (29 pixel steps at 1 m); the too-small object fails with its reason."""
    obs, priv = _patch_scene()
    p = pipeline.Pipeline(pipeline.PipelineConfig(reconstructor="geometric", gar=False))
    view = p.run(obs, priv, np.random.default_rng(0))
    a, b = view.objects
    assert a.ok and not b.ok and "valid points in the mask" in b.error
    x_px = (np.arange(10, 40) - 31.5) / 50.0
    y_px = (np.arange(20, 30) - 23.5) / 50.0
    ex = np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(a.recon.R, np.stack([ex, np.cross(_UP, ex), _UP], axis=1), atol=1e-6)
    np.testing.assert_allclose(a.recon.t, [x_px.mean(), y_px.mean(), 1.0], atol=1e-6)
    width = x_px.max() - x_px.min()
    assert a.recon.s == pytest.approx(width, rel=1e-6)
    # the box's other extents: the height seen along Y = Z x X and along Z, normalised by s
    h = y_px.max() - y_px.min()
    ext = a.recon.canonical_mesh.extents
    np.testing.assert_allclose(ext, [1.0, h * np.sqrt(3.0) / 2.0 / width, h * 0.5 / width], atol=1e-5)
    # the observed segment is the rectangle's pixels back-projected (row-major), independent of the code
    uu, vv = np.meshgrid(np.arange(10, 40), np.arange(20, 30))
    expect = np.stack([(uu - 31.5) / 50.0, (vv - 23.5) / 50.0, np.ones_like(uu, float)], axis=-1).reshape(-1, 3)
    np.testing.assert_allclose(a.segment_points, expect, atol=1e-6)
    np.testing.assert_allclose(view.depth_m, priv.depth_gt_m)
    p.close()


def test_pipeline_only_mask_and_a_failing_depth_source():
    """Objects outside ``only`` are skipped with that reason; a view without true depth makes the 'gt'
    source fail, and every object carries the source's reason instead of the episode raising."""
    obs, priv = _patch_scene()
    p = pipeline.Pipeline(pipeline.PipelineConfig(reconstructor="geometric", gar=True))
    view = p.run(obs, priv, np.random.default_rng(0), only=np.array([False, True]))
    assert view.objects[0].error.startswith("skipped") and not view.objects[1].ok
    no_depth = Privileged(truth=(), R_cur_ref=np.eye(3), t_cur_ref=np.zeros(3), gravity_cam=-_UP)
    view = p.run(obs, no_depth, np.random.default_rng(0))
    assert all(not o.ok and "depth source 'gt' failed" in o.error for o in view.objects)
    assert not view.point_map.valid.any()
    p.close()


def test_pipeline_gar_returns_a_rotation_that_honours_gravity():
    """With GAR on, gar_R is a proper rotation; with a strong gravity weight its upright axis is parallel to
    the given gravity (the term is sign-invariant: 1 - (u.g)^2)."""
    obs, priv = _patch_scene()
    g = _rot((1.0, 0.0, 0.0), 10.0) @ -_UP  # gravity 10 deg away from the up prior
    p = pipeline.Pipeline(pipeline.PipelineConfig(reconstructor="geometric", gar=True,
                                                  gar_kwargs={"lambda_grav": 100.0}))
    R = p.run(obs, replace(priv, gravity_cam=g), np.random.default_rng(0)).objects[0].gar_R
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
    assert min(_angle_deg(R[:, 2], g), _angle_deg(R[:, 2], -g)) < 0.5
    p.close()


# ---------------------------------------------------------------------------------------- rotenv.recon.reference

def _truth(R, t=(0.0, 0.1, 0.9), s=0.07):
    return Privileged(truth=(ObjectTruth("box", "box", "none", _BOX, s, R, np.asarray(t, float)),),
                      R_cur_ref=R_A, t_cur_ref=np.zeros(3), gravity_cam=np.array([0.0, 0.0, 1.0]))


def test_oracle_returns_the_truth_as_copies():
    priv = _truth(R_A @ R0)
    r = Oracle().reconstruct(None, 0, privileged=priv)
    np.testing.assert_array_equal(r.R, priv.truth[0].R_cam_obj)
    np.testing.assert_array_equal(r.t, priv.truth[0].t_cam_obj)
    assert r.s == 0.07 and r.canonical_mesh is _BOX
    r.R[0, 0] = 99.0  # the reconstruction does not alias the simulator's truth
    assert priv.truth[0].R_cam_obj[0, 0] != 99.0


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, 1.0])
def test_prior_bias_lags_alpha_of_the_camera_rotation(alpha):
    """R_pred(a) = Exp(-alpha Log R_a) R_gt(a), checked with scipy's rotation vectors: the prediction lags the
    truth by alpha * 12 deg about R_a's own axis, and after undoing R_a the error against the reference truth
    is the same angle."""
    priv = _truth(R_A @ R0)
    r = PriorBias(alpha=alpha).reconstruct(None, 0, privileged=priv)
    lag = Rotation.from_matrix(r.R @ priv.truth[0].R_cam_obj.T).as_rotvec()
    np.testing.assert_allclose(lag, -alpha * Rotation.from_matrix(R_A).as_rotvec(), atol=1e-12)
    err = Rotation.from_matrix(R0.T @ (R_A.T @ r.R)).magnitude()
    assert np.degrees(err) == pytest.approx(alpha * 12.0, abs=1e-9)


# ---------------------------------------------------------------------------------------------- rotenv.envs.overlay

def test_draw_layouts_draws_the_boxes_where_the_layouts_project():
    """The red outline's corners are the projected corners of the current layout (computed here with the
    pinhole model), the green one's those of the reference layout carried by (R_a, t_a); pixels far from both
    boxes and the input image are untouched; an invalid object is drawn grey, a failed one not at all."""
    K = np.array([[200.0, 0.0, 159.5], [0.0, 200.0, 119.5], [0.0, 0.0, 1.0]])
    rgb = np.full((240, 320, 3), 10, np.uint8)
    before = rgb.copy()
    R_a = _rot((0.0, 1.0, 0.0), 4.0)
    ref = _view([_result(np.eye(3), (0.0, 0.0, 1.0), 0.2)])
    cur = _view([_result(R0, (0.25, 0.1, 1.5), 0.25)])  # apart from the reference box: no outline overlaps
    img = overlay.draw_layouts(rgb, K, ref, cur, R_a, np.zeros(3), np.array([True]))
    assert np.array_equal(rgb, before)

    def corners(R, t, s):
        c = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.3, 0.3) for z in (-0.15, 0.15)])  # _BOX bounds
        X = s * c @ R.T + t
        return np.stack([K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2], K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]], axis=1)

    def near(im, uv, colour) -> bool:
        """A pixel of ``colour`` (anti-aliased: within 60 per channel) in the 3x3 window around ``uv``."""
        u, v = np.round(uv).astype(int)
        win = im[max(v - 1, 0): v + 2, max(u - 1, 0): u + 2].reshape(-1, 3).astype(int)
        return bool((np.abs(win - np.array(colour)).max(axis=1) <= 60).any())

    red = corners(R0, np.array([0.25, 0.1, 1.5]), 0.25)
    green = corners(R_a, R_a @ np.array([0.0, 0.0, 1.0]), 0.2)
    assert all(near(img, p, overlay.RED) for p in red)
    assert all(near(img, p, overlay.GREEN) for p in green)
    # the reference box left where it was in the reference view (R_a not applied) is not what is drawn
    assert not all(near(img, p, overlay.GREEN) for p in corners(np.eye(3), np.array([0.0, 0.0, 1.0]), 0.2))
    allc = np.vstack([red, green])
    lo, hi = np.floor(allc.min(axis=0)).astype(int) - 3, np.ceil(allc.max(axis=0)).astype(int) + 3
    outside = np.ones(img.shape[:2], bool)
    outside[max(lo[1], 0): hi[1], max(lo[0], 0): hi[0]] = False
    assert np.array_equal(img[outside], before[outside])

    grey = overlay.draw_layouts(rgb, K, None, cur, np.eye(3), np.zeros(3), np.array([False]))
    assert all(near(grey, p, (150, 150, 150)) and not near(grey, p, overlay.RED) for p in red)
    failed = overlay.draw_layouts(rgb, K, ref, _view([pipeline.ObjectResult(None, error="x")]), np.eye(3),
                                  np.zeros(3), np.array([True]))
    assert np.array_equal(failed, before)


# ----------------------------------------------------------------------------------------------- rotenv.sim.assets

def test_assets_find_the_data_folders():
    """robots_dir / scenes_dir are the repository's robots/ and scenes/ (editable install) or the installed
    package's copies; either way they hold the shipped files."""
    assert (assets.robots_dir() / "panda").is_dir()
    assert (assets.scenes_dir() / "tabletop" / "objects.json").is_file()


def test_assets_fallback_and_missing_folder(monkeypatch, tmp_path):
    """Without the package mapping, the folders next to the package are used; a missing one is named."""
    def no_spec(name):
        raise ModuleNotFoundError(name)

    monkeypatch.setattr(assets.importlib.util, "find_spec", no_spec)
    assert assets.robots_dir() == assets._REPO / "robots"
    monkeypatch.setattr(assets, "_REPO", tmp_path)
    with pytest.raises(FileNotFoundError, match="'scenes' not found"):
        assets.scenes_dir()


# ------------------------------------------------------------------------------------- rotenv.agents.bench, agents.study

def test_bench_views_cover_the_bounds_in_5_degree_steps():
    """'sweep': every single-axis view at multiples of 5 deg inside the bounds (0 excluded), thinned evenly to
    ``steps``; 'all-visible': seeded small rotations within +-5 deg on each axis."""
    from rotenv.agents import bench

    views = np.degrees(bench.bench_views("sweep", 1000, (30.0, 20.0, 20.0), seed=0))
    assert len(views) == 12 + 8 + 8  # roll +-30, pitch and yaw +-20, in 5 deg steps without 0
    assert np.all(np.count_nonzero(np.abs(views) > 1e-9, axis=1) == 1)
    np.testing.assert_allclose(views, np.round(views / 5.0) * 5.0, atol=1e-9)
    assert np.all(np.abs(views) <= np.array([30.0, 20.0, 20.0]) + 1e-9)
    assert len({tuple(v) for v in views.round(6)}) == len(views)
    few = np.degrees(bench.bench_views("sweep", 4, (30.0, 20.0, 20.0), seed=0))
    assert len(few) == 4 and {tuple(v) for v in few.round(6)} <= {tuple(v) for v in views.round(6)}
    small = np.degrees(bench.bench_views("all-visible", 50, (30.0, 20.0, 20.0), seed=3))
    assert small.shape == (50, 3) and np.all(np.abs(small) <= 5.0)
    np.testing.assert_array_equal(small, np.degrees(bench.bench_views("all-visible", 50, (30.0, 20.0, 20.0), seed=3)))
    with pytest.raises(ValueError, match="unknown view set 'nope'"):
        bench.bench_views("nope", 3, (30.0, 20.0, 20.0), seed=0)


def test_study_pipelines_are_the_product_of_its_choices():
    """(geometric, prior_bias) x (gt, sensor) depth and (learned upright, learned augmented) x (gt, learned)
    depth, each x (one-stage, icp): 16 distinct pipelines, each with GAR and the MDE metrics on, the pose stage
    only where named, the user's env kwargs passed through; the demo suite is its three one-stage pipelines."""
    from rotenv.agents.study import StudyConfig

    plan = StudyConfig(width=160, height=120, num_objects=3, env_kwargs={"render_profile": "fast"}).pipelines()
    names = [n for n, _ in plan]
    assert len(set(names)) == 16
    combos = {(kw["reconstructor"], kw["reconstructor_kwargs"].get("weights"), kw.get("pose_stage"), kw["depth"])
              for _, kw in plan}
    assert combos == ({(r, None, p, d) for r in ("geometric", "prior_bias") for p in (None, "icp") for d in ("gt", "sensor")}
                      | {("learned", w, p, d) for w in (None, "augmented") for p in (None, "icp") for d in ("gt", "learned")})
    demo = StudyConfig(suite="demo").pipelines()
    assert [n for n, _ in demo] == ["gt-geometric", "gt-learned", "learned-learned"]
    assert all("pose_stage" not in kw and kw["gar"] for _, kw in demo)
    for name, kw in plan:
        assert kw["gar"] and kw["mde_metrics"] and (kw["width"], kw["height"], kw["num_objects"]) == (160, 120, 3)
        assert kw["render_profile"] == "fast" and name.startswith(kw["depth"]) and name.endswith("-icp") == ("pose_stage" in kw)
        if kw["reconstructor"] == "prior_bias":
            assert kw["reconstructor_kwargs"] == {"alpha": 0.5}
