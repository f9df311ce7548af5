"""rotenv.pipeline.pipeline: one view through depth source, reconstructor, pose stage and GAR, on an analytic
planar patch, and the interfaces real models plug into: what each component is given (Observation vs
Privileged, as declared), relative depth median-aligned, failing sources and reconstructors marking their
objects, batched and closable components."""
from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helpers import axis_action, make_env
from rotenv.camera import backproject
from rotenv.metrics.mde import normal_angle_error_deg
from rotenv.observation import Observation, PointMap, Privileged
from rotenv.pipeline import pipeline
from rotenv.pose.icp import IcpPoseStage
from rotenv.recon.base import ObjectRecon
from rotenv.recon.geometric import Geometric
from rotenv.registry import DEPTH_SOURCES, POSE_STAGES, RECONSTRUCTORS


def _rot(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two vectors with atan2 (accurate near 0 and 180 deg)."""
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v)))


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


OBSERVATION_FIELDS = {"rgb", "instance", "K", "n_objects", "depth_m", "point_map", "measured_gravity_cam"}


class _Spy:
    """A real model's view of the world: it records what it was given and reconstructs like geometric."""

    name = "spy"

    def __init__(self) -> None:
        self.seen: list[tuple] = []
        self._geo = Geometric()

    def reconstruct(self, observation, i, privileged=None):
        self.seen.append((observation, privileged))
        return self._geo.reconstruct(observation, i)


class _Sneaky:
    """Reads the truth without declaring it: must find nothing to read."""

    name = "sneaky"

    def reconstruct(self, observation, i, privileged=None):
        return ObjectRecon(privileged.truth[i].canonical_mesh, np.eye(3), np.zeros(3), 1.0)


class _DeclaredOracle:
    uses_privileged = True
    name = "declared"

    def __init__(self) -> None:
        self.seen: list[Privileged] = []

    def reconstruct(self, observation, i, privileged):
        self.seen.append(privileged)
        o = privileged.truth[i]
        return ObjectRecon(o.canonical_mesh, o.R_cam_obj, o.t_cam_obj, o.scale_m)


class _MonocularSpy:
    """An RGB-only source that records what it was given: a plane 1 m away, relative (not metric) depth."""

    def __init__(self) -> None:
        self.seen = []

    def __call__(self, observation, rng, privileged=None):
        self.seen.append((observation, privileged))
        return PointMap.from_depth(np.full(observation.instance.shape, 2.0, np.float32), observation.K,
                                   is_metric=False)


def test_an_undeclared_depth_source_gets_no_depth_and_relative_depth_is_median_aligned(registered):
    spy = _MonocularSpy()
    env = make_env(depth=registered(DEPTH_SOURCES, "mono_spy", lambda: spy), num_objects=4)
    try:
        env.reset(seed=3)
        _, _, _, _, info = env.step(axis_action("pitch", 5))
        depth_gt = env.protocol.observe()[0].depth_m
    finally:
        env.close()
    for observation, privileged in spy.seen:
        assert privileged is None and observation.depth_m is None and observation.point_map is None
    # AbsRel of a relative point map after the median ratio: the constant plane scaled to the median depth
    g = depth_gt[depth_gt > 0].astype(np.float64)
    expected = np.mean(np.abs(np.median(g) - g) / g)
    assert info["abs_rel"] == pytest.approx(expected, rel=1e-6) and abs(info["abs_rel"] - 1.0) > 0.1


class _Broken:
    def __call__(self, observation, rng):
        raise RuntimeError("the depth model is not loaded")


class _WrongSize:
    def __call__(self, observation, rng):
        return PointMap.from_depth(np.ones((4, 4), np.float32), observation.K)


@pytest.mark.parametrize("source, fragment", [(_Broken, "the depth model is not loaded"),
                                              (_WrongSize, "point map is 4x4 px, the image 320x240 px")])
def test_a_failing_depth_source_marks_every_object_and_the_episode_goes_on(registered, source, fragment):
    env = make_env(depth=registered(DEPTH_SOURCES, "bad_depth", source), num_objects=4)
    try:
        obs, info = env.reset(seed=0)
        _, r, _, _, info1 = env.step(axis_action("yaw", 5))
    finally:
        env.close()
    for inf in (info, info1):
        assert not inf["valid"].any()
        assert all(fragment in e for e in inf["errors"][:4] if not e.startswith("not visible"))
    assert r == 0.0 and env.observation_space["depth"].contains(obs["depth"]) and not obs["depth"].any()


def test_an_undeclared_model_sees_the_observation_only(registered):
    spy = _Spy()
    env = make_env(reconstructor=registered(RECONSTRUCTORS, "spy_test", lambda: spy), num_objects=4)
    try:
        obs, _ = env.reset(seed=2)
        env.step(axis_action("roll", 10))
    finally:
        env.close()
    assert spy.seen
    for observation, privileged in spy.seen:
        assert privileged is None
        assert {f.name for f in dataclasses.fields(observation)} == OBSERVATION_FIELDS
        for name in ("truth", "R_cur_ref", "t_cur_ref", "gravity_cam", "depth_gt_m", "env", "scene"):
            assert not hasattr(observation, name)
        assert isinstance(observation.point_map, PointMap) and observation.point_map.is_metric
        # what reconstructors see as depth is the point map's, not the renderer's
        np.testing.assert_array_equal(observation.depth_m, observation.point_map.depth_m)
    # the last view the spy saw is the one the env returned
    last = spy.seen[-1][0]
    np.testing.assert_array_equal(last.rgb, env._last_rgb)


def test_reading_the_truth_without_declaring_it_gets_nothing(registered):
    env = make_env(reconstructor=registered(RECONSTRUCTORS, "sneaky_test", _Sneaky), num_objects=4)
    try:
        _, info = env.reset(seed=2)
    finally:
        env.close()
    assert not info["valid"].any()
    assert all("'NoneType' object has no attribute 'truth'" in e for e in info["errors"][:4])


def test_a_declared_component_gets_the_views_truth_and_motion(registered):
    comp = _DeclaredOracle()
    env = make_env(reconstructor=registered(RECONSTRUCTORS, "declared_test", lambda: comp), num_objects=4)
    try:
        env.reset(seed=2)
        _, _, _, _, info = env.step(axis_action("pitch", -10))
        truth = env.last_truth
    finally:
        env.close()
    p = comp.seen[-1]
    assert p.truth is truth
    a = axis_action("pitch", -10)
    from rotenv.camera import R_rot_ref_from_action
    np.testing.assert_allclose(p.R_cur_ref, R_rot_ref_from_action(a), atol=1e-9)
    np.testing.assert_allclose(p.t_cur_ref, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(p.gravity_cam), 1.0)
    assert np.nanmax(info["icp_c_deg"]) < 1e-3  # it is an oracle


class _Batched:
    """oracle behind ``reconstruct_view``: one call per view; object 1 left out, object 2 an exception."""

    uses_privileged = True
    name = "batched"

    def __init__(self) -> None:
        self.calls: list[list[int]] = []
        self.closed = 0

    def reconstruct_view(self, observation, indices, privileged):
        self.calls.append(list(indices))
        out = {}
        for i in indices:
            o = privileged.truth[i]
            out[i] = ObjectRecon(o.canonical_mesh, o.R_cam_obj, o.t_cam_obj, o.scale_m)
        out.pop(1, None)
        if 2 in out:
            out[2] = RuntimeError("GPU out of memory")
        return out

    def reconstruct(self, observation, i, privileged):  # must not be used when reconstruct_view exists
        raise AssertionError("per-object path used")

    def close(self) -> None:
        self.closed += 1


def test_batched_reconstructor_is_called_once_per_view_and_closed(registered):
    comp = _Batched()
    env = make_env(reconstructor=registered(RECONSTRUCTORS, "batched_test", lambda: comp), num_objects=5)
    ref = make_env(reconstructor="oracle", num_objects=5)
    try:
        _, info0 = env.reset(seed=4)
        ref.reset(seed=4)
        _, _, _, _, info = env.step(axis_action("yaw", 8))
        _, _, _, _, info_ref = ref.step(axis_action("yaw", 8))
    finally:
        env.close()
        ref.close()
    assert len(comp.calls) == 2  # reset's reference view and one step
    visible = [i for i in range(5) if "not visible" not in info0["errors"][i]]
    assert comp.calls[0] == visible
    assert "returned nothing" in info["errors"][1] and "GPU out of memory" in info["errors"][2]
    assert not info["valid"][1] and not info["valid"][2]
    rest = [i for i in range(5) if i not in (1, 2) and info_ref["valid"][i]]
    assert rest and info["valid"][rest].all()
    np.testing.assert_allclose(info["icp_c_deg"][rest], info_ref["icp_c_deg"][rest], atol=1e-9)
    np.testing.assert_allclose(info["gar_R"][rest], info_ref["gar_R"][rest], atol=1e-9)
    assert comp.closed == 1


class _Closable:
    def __init__(self, inner) -> None:
        self.inner, self.closed = inner, 0

    def close(self) -> None:
        self.closed += 1


class _ClosableDepth(_Closable):
    """The true depth back-projected with intrinsics of its own (focal 10 % longer), as a model that estimates
    its own focal length would."""

    uses_privileged = True

    def __call__(self, observation, rng, privileged):
        K = observation.K.copy()
        K[0, 0] *= 1.1
        K[1, 1] *= 1.1
        self.K_used = K
        pm = PointMap.from_depth(privileged.depth_gt_m, K)
        self.last = pm
        return pm


class _ClosablePose(_Closable):
    def __init__(self) -> None:
        super().__init__(IcpPoseStage())
        self.calls = []

    def refine(self, observation, i, stage1):
        self.calls.append((observation, i, stage1))
        return self.inner.refine(observation, i, stage1)


def test_depth_source_and_pose_stage_get_the_observation_and_are_closed(registered):
    depth, pose = _ClosableDepth(None), _ClosablePose()
    env = make_env(depth=registered(DEPTH_SOURCES, "mono_test", lambda: depth),
                   pose_stage=registered(POSE_STAGES, "pose_test", lambda: pose), num_objects=4, gar=False)
    try:
        obs, info = env.reset(seed=1)
        pm_ref, n_calls = depth.last, len(pose.calls)
        _, _, _, _, info1 = env.step(axis_action("roll", 5))
        depth_gt = env.protocol.observe()[0].depth_m
    finally:
        env.close()
        env.close()  # a second close closes nothing twice
    assert depth.closed == 1 and pose.closed == 1
    # the scene metrics use the source's own points (made with its K_used), not the camera's K: the depth is
    # the true one, so AbsRel is 0 while the normals differ; with the camera's K both would be 0
    assert info1["abs_rel"] == 0.0
    expected = normal_angle_error_deg(backproject(depth_gt, depth.K_used), backproject(depth_gt, obs["intrinsics"]))
    assert expected > 1.0 and info1["normal_err_deg"] == pytest.approx(expected, rel=1e-9)
    # the point map is the source's own: its intrinsics, its validity
    np.testing.assert_array_equal(obs["depth"], pm_ref.depth_m)
    assert n_calls
    for observation, i, stage1 in pose.calls[:n_calls]:
        assert observation.point_map is pm_ref
        assert isinstance(stage1, ObjectRecon)
        np.testing.assert_array_equal(observation.object_points(i), pm_ref.points_cam[
            (observation.instance == i + 1) & pm_ref.valid])
        if info["valid"][i]:  # the icp stage's observation interface: registration on the object's segment
            again = IcpPoseStage().register(stage1, observation.object_points(i))
            np.testing.assert_allclose(info["layout_R"][i], again.R, atol=1e-9)
            np.testing.assert_allclose(info["layout_t"][i], again.t, atol=1e-12)
