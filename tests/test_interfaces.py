"""The interfaces real models plug into: Observation vs Privileged, point-map sources, batched and closable
reconstructors, pose stages on the observation, rotation protocols as one family."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from helpers import axis_action, make_env
from rotenv.camera import backproject
from rotenv.errors import InvalidConfigError
from rotenv.metrics.mde import normal_angle_error_deg
from rotenv.observation import Observation, PointMap, Privileged
from rotenv.recon.base import ObjectRecon
from rotenv.recon.geometric import Geometric
from rotenv.pose.icp import IcpPoseStage
from rotenv.registry import DEPTH_SOURCES, POSE_STAGES, RECONSTRUCTORS, ROTATION_PROTOCOLS
from rotenv.protocols.camera import CameraReRender

OBSERVATION_FIELDS = {"rgb", "instance", "K", "n_objects", "depth_m", "point_map", "measured_gravity_cam"}


@pytest.fixture
def registered():
    """Register test components under throw-away names; unregister them afterwards."""
    added = []

    def add(registry, name, factory, **meta):
        registry.register(name, factory, source="tests", **meta)
        added.append((registry, name))
        return name

    yield add
    for registry, name in added:
        registry.unregister(name)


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


def test_a_plugin_with_a_missing_dependency_is_one_line_in_the_cli(registered, capsys):
    from rotenv.cli.main import main

    registered(RECONSTRUCTORS, "needs_extra", "rotenv_no_such_pkg:Model", requires=("rotenv_no_such_pkg",),
               install="pip install rotenv-no-such-pkg")
    code = main(["sweep", "--reconstructor", "needs_extra", "--episodes", "1", "--axes", "roll", "--step-deg", "30",
                 "--width", "160", "--height", "120", "--quiet", "--out", str(pytest.importorskip("tempfile").mkdtemp())])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "needs rotenv_no_such_pkg" in err and "pip install rotenv-no-such-pkg" in err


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


class _CountingProtocol(CameraReRender):
    """The camera protocol, counting the protocol calls the env makes."""

    name = "counting"

    def __init__(self, render, control="camera", label="none"):
        super().__init__(render, control)
        self.calls: list[str] = []
        self.label = label

    def reset(self, scene, arm_qpos=None):
        self.calls.append("reset")
        return super().reset(scene, arm_qpos)

    def apply(self, action):
        self.calls.append("apply")
        return super().apply(action)

    def observe(self):
        self.calls.append("observe")
        return super().observe()


def test_a_registered_rotation_protocol_drives_the_env_through_three_calls(registered):
    name = registered(ROTATION_PROTOCOLS, "counting_test", _CountingProtocol)
    env = make_env(rotation_mode=name, reconstructor="prior_bias", num_objects=4, rotation_kwargs={"label": "x"})
    base = make_env(reconstructor="prior_bias", num_objects=4)
    assert env.protocol.label == "x"
    with pytest.raises(InvalidConfigError, match=r"unknown keys \['colour'\].*label"):
        make_env(rotation_mode=name, rotation_kwargs={"colour": 1})
    try:
        env.reset(seed=5)
        base.reset(seed=5)
        out = [env.step(axis_action("roll", d))[4] for d in (10, -20)]
        ref = [base.step(axis_action("roll", d))[4] for d in (10, -20)]
        calls = env.protocol.calls
    finally:
        env.close()
        base.close()
    assert calls == ["reset", "observe", "apply", "observe", "apply", "observe"]
    for a, b in zip(out, ref):
        np.testing.assert_array_equal(a["icp_c_deg"], b["icp_c_deg"])


@pytest.mark.parametrize("mode", ["camera", "homography", "robot"])
def test_built_in_protocols_start_at_the_identity_and_report_the_rotation(mode):
    env = make_env(rotation_mode=mode, reconstructor="oracle", gar=False, num_objects=4)
    try:
        env.reset(seed=0)
        a = axis_action("yaw", 12)
        m = env.protocol.apply(a)
        frame, valid = env.protocol.observe()
    finally:
        env.close()
    from scipy.spatial.transform import Rotation

    # the requested rotation, independently: Rot(a) = Rz(roll) Rx(pitch) Ry(yaw) and R_cur_ref = Rot(a)^T
    R_req = Rotation.from_euler("ZXY", a).as_matrix().T
    gap_deg = np.degrees(Rotation.from_matrix(m.R_cur_ref.T @ R_req).magnitude())
    assert gap_deg < (0.05 if mode == "robot" else 1e-9)
    assert frame.rgb.shape == (240, 320, 3) and frame.instance.shape == (240, 320)
    assert (valid is None) == (mode != "homography")
    assert set(m.info) == ({"robot_ok", "robot_warning", "camera_rotation_error_deg", "ik_converged",
                            "at_joint_limit", "arm_settle_time_s"} if mode == "robot" else set())


def test_observation_needs_its_point_map_for_object_points():
    obs = Observation(rgb=np.zeros((4, 4, 3), np.uint8), instance=np.ones((4, 4), np.int32), K=np.eye(3),
                      n_objects=1, depth_m=np.ones((4, 4), np.float32))
    with pytest.raises(ValueError, match="no point map"):
        obs.object_points(0)
    pm = PointMap.from_depth(obs.depth_m, np.eye(3))
    assert obs.with_point_map(pm).object_points(0).shape == (16, 3)
    with pytest.raises(ValueError, match="bool valid mask"):
        PointMap(np.zeros((4, 4, 3), np.float32), np.ones((4, 4)), np.eye(3))
