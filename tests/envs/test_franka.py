"""rotenv.envs.franka, the Franka wrist-camera env: gravity in every view, and ``control="joints"``.

Gravity: ``obs["gravity"]`` is the simulator's world down carried into the current camera frame
(``g_a = R_a g_0``), with its sign, in every rotation mode; GAR and privileged components get the same
vector. Expected values are computed here without rotenv's rotation code: world down from the MuJoCo model's
own ``opt.gravity``, the camera's axes from MuJoCo's ``data.cam_xmat`` and the OpenCV <-> MuJoCo axis flip
``rotenv.camera.R_MJ_CV`` (``diag(1, -1, -1)``), the action's rotation from scipy, the reference view from
the scene file's camera placement, and, as a physical check, the table's normal fitted to the rendered depth.
GAR's term ``1 - (u^T g)^2`` does not see the sign of ``g``, so env-level drift tests cannot catch a flipped
gravity: these tests can.

Joints: with ``control="joints"`` the camera follows the arm by FK and the metrics compensate the full
relative pose."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.spatial.transform import Rotation

import rotenv
import rotenv.pipeline.pipeline
from helpers import make_env
from rotenv.camera import R_MJ_CV, backproject
from rotenv.observation import PointMap
from rotenv.registry import DEPTH_SOURCES
from rotenv.sim import robot


REPO = Path(__file__).resolve().parents[2]
MODES = ("camera", "homography", "robot")
#: rotations on every axis, alone and together (roll, pitch, yaw; degrees)
ACTIONS_DEG = ((25.0, 0.0, 0.0), (-30.0, 0.0, 0.0), (0.0, -15.0, 0.0), (0.0, 20.0, 0.0), (0.0, 0.0, 15.0),
               (0.0, 0.0, -20.0), (10.0, -8.0, 12.0))
#: obs["gravity"] is float32: a unit vector's components are rounded by <= 2^-25 ~ 3e-8 (measured <= 2.9e-8)
F32_TOL = 1e-7
#: the arm reaches the scene's camera placement by IK to 1e-6 rad (rotenv.sim.robot rot_tol_rad)
IK_TOL = 1e-6 + F32_TOL
#: table normal from the rendered depth vs obs["gravity"]: re-rendered views (camera, robot) measured
#: <= 7.4e-6 deg (float32 depth); homography crops <= 0.022 deg (each pixel's point comes from the nearest
#: source pixel). A flipped gravity is 180 deg off, a gravity left in the reference frame 15-30 deg.
PLANE_TOL_DEG = {"camera": 5e-5, "homography": 0.1, "robot": 5e-5}
PROBE = "_gravity_probe"


class _GravityProbe:
    """A point-map source that declares ``uses_privileged`` (so it is given :class:`Privileged`), records
    ``privileged.gravity_cam`` of every view and returns the true depth (as ``gt`` does)."""

    uses_privileged = True

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def __call__(self, observation, rng, privileged) -> PointMap:
        self.seen.append(np.array(privileged.gravity_cam, dtype=np.float64))
        return PointMap.from_depth(privileged.depth_gt_m, observation.K)


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v)))


def _world_down(model) -> np.ndarray:
    g = np.asarray(model.opt.gravity, dtype=np.float64)
    return g / np.linalg.norm(g)


def _gravity_from_mujoco(env) -> np.ndarray:
    """World down in the OpenCV axes of the wrist camera as MuJoCo has it now: ``R_world_cam_cv^T g_world``
    with ``R_world_cam_cv = cam_xmat @ diag(1, -1, -1)``."""
    R_world_cam_mj = env.data.cam_xmat[env.source.scene.camera_id].reshape(3, 3)
    return (R_world_cam_mj @ R_MJ_CV).T @ _world_down(env.model)


def _gravity_from_scene_file() -> np.ndarray:
    """The reference view's gravity from the camera placement in scenes/tabletop/scene.json: optical axis
    towards ``look_at``, image up (-y) as close as possible to ``image_up_hint``, x = y cross z."""
    cam = json.loads((REPO / "scenes" / "tabletop" / "scene.json").read_text())["camera"]
    p, target, up = (np.array(cam[k], dtype=np.float64) for k in ("position", "look_at", "image_up_hint"))
    z = (target - p) / np.linalg.norm(target - p)
    y = -(up - (up @ z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    down = np.array([0.0, 0.0, -1.0])
    return np.array([x @ down, y @ down, z @ down])


def _table_normal_towards_camera(obs: dict) -> np.ndarray:
    """Unit normal of the dominant plane among the background pixels (the table top), pointing towards the
    camera: RANSAC (seeded) with a 2 mm band, then a least-squares refit on its inliers."""
    P = backproject(obs["depth"], obs["intrinsics"].astype(np.float64))
    X = P[(obs["segmentation"] == 0) & (obs["depth"] > 0)].astype(np.float64)
    rng = np.random.default_rng(0)
    best = (-1, None, None)
    for _ in range(200):
        a, b, c = X[rng.choice(len(X), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-12:
            continue
        n /= np.linalg.norm(n)
        count = int(np.sum(np.abs((X - a) @ n) < 0.002))
        if count > best[0]:
            best = (count, n, a)
    _, n, a = best
    inliers = X[np.abs((X - a) @ n) < 0.002]
    assert len(inliers) > 0.5 * len(X)  # the table fills most of the background
    c = inliers.mean(axis=0)
    n = np.linalg.svd(inliers - c, full_matrices=False)[2][2]
    return -n if n @ c > 0 else n  # the camera (origin) is on the side the normal points to


def _R_cur_ref_scipy(action_deg) -> np.ndarray:
    """``R_a = Rot(a)^T`` with ``Rot(a) = from_euler("ZXY", (roll, pitch, yaw))`` (docs/conventions.md)."""
    return Rotation.from_euler("ZXY", action_deg, degrees=True).as_matrix().T


@pytest.fixture(scope="module", params=MODES)
def gravity_run(request):
    """One episode per rotation mode: per view (the reference, then each action) the observation, what MuJoCo's
    camera pose gives, the table normal, what GAR was given and what ``Privileged.gravity_cam`` held."""
    mode = request.param
    probe = _GravityProbe()
    DEPTH_SOURCES.register(PROBE, lambda: probe)
    gar_calls: list[np.ndarray] = []
    real_refine = rotenv.pipeline.pipeline.refine_rotation

    def recording_refine(R, t, s, C, Y, g, config):
        gar_calls.append(np.array(g, dtype=np.float64))
        return real_refine(R, t, s, C, Y, g, config)

    views = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(rotenv.pipeline.pipeline, "refine_rotation", recording_refine)
        env = make_env(rotation_mode=mode, reconstructor="oracle", gar=True, depth=PROBE, num_objects=4)
        try:
            for action in (None,) + ACTIONS_DEG:
                n_gar, n_priv = len(gar_calls), len(probe.seen)
                if action is None:
                    obs, info = env.reset(seed=0)
                else:
                    obs, _, _, _, info = env.step(np.radians(action))
                views.append(dict(action=action, obs=obs, info=info, mujoco=_gravity_from_mujoco(env),
                                  world_down=_world_down(env.model), table_n=_table_normal_towards_camera(obs),
                                  gar=gar_calls[n_gar:], priv=probe.seen[n_priv:]))
        finally:
            env.close()
            DEPTH_SOURCES.unregister(PROBE)
    return mode, views


@pytest.mark.slow
def test_world_gravity_of_the_simulator_is_minus_z(gravity_run):
    _, views = gravity_run
    for v in views:
        np.testing.assert_array_equal(v["world_down"], [0.0, 0.0, -1.0])


@pytest.mark.slow
def test_gravity_is_world_down_in_the_camera_frame_mujoco_has(gravity_run):
    """Every component, at reset and after every rotation: ``obs["gravity"] = R_world_cam^T (0, 0, -1)``."""
    mode, views = gravity_run
    for v in views:
        g = v["obs"]["gravity"]
        assert g.dtype == np.float32 and g.shape == (3,)
        np.testing.assert_allclose(g, v["mujoco"], rtol=0, atol=F32_TOL, err_msg=f"{mode} {v['action']}")


@pytest.mark.slow
def test_reference_gravity_is_the_scene_files_camera_placement(gravity_run):
    """The reference view looks ~60 deg below the horizon with image top towards the table's far side, so
    gravity points down the image (+y) and forward (+z): (0, 0.5000, 0.8660)."""
    mode, views = gravity_run
    g0 = views[0]["obs"]["gravity"]
    expected = _gravity_from_scene_file()
    assert expected[1] > 0.49 and expected[2] > 0.86  # the sign this test is about
    np.testing.assert_allclose(g0, expected, rtol=0, atol=IK_TOL, err_msg=mode)


@pytest.mark.slow
def test_rotated_gravity_is_R_a_times_reference_gravity(gravity_run):
    """``g_a = R_a g_0`` with ``R_a`` from the requested action (scipy); in robot mode the arm achieves the
    rotation to ``camera_rotation_error_deg``, which bounds the difference (|R g - R' g| <= angle(R'^T R))."""
    mode, views = gravity_run
    g0 = views[0]["obs"]["gravity"].astype(np.float64)
    for v in views[1:]:
        tol = 2 * F32_TOL
        if mode == "robot":
            assert v["info"]["robot_ok"], v["info"]["robot_warning"]
            tol += np.radians(v["info"]["camera_rotation_error_deg"])
        np.testing.assert_allclose(v["obs"]["gravity"], _R_cur_ref_scipy(v["action"]) @ g0, rtol=0, atol=tol,
                                   err_msg=f"{mode} {v['action']}")


@pytest.mark.slow
def test_gravity_is_opposite_to_the_rendered_table_normal(gravity_run):
    """Physical check from the image alone: the table top is horizontal, so its normal (towards the camera,
    which is above it) is ``-g`` in every view."""
    mode, views = gravity_run
    for v in views:
        err = _angle_deg(-v["table_n"], v["obs"]["gravity"])
        assert err < PLANE_TOL_DEG[mode], (mode, v["action"], err)


@pytest.mark.slow
def test_gar_and_privileged_components_get_the_observed_gravity(gravity_run):
    """What GAR refines with (every object it runs on) and ``Privileged.gravity_cam`` (a registered component
    that declares ``uses_privileged``) are the observation's gravity of the same view."""
    mode, views = gravity_run
    for v in views:
        g = v["obs"]["gravity"]
        assert len(v["priv"]) == 1, (mode, v["action"])  # one point map per view
        assert len(v["gar"]) >= 1, (mode, v["action"])   # GAR ran on the valid objects
        for got in v["priv"] + v["gar"]:
            np.testing.assert_allclose(got, g, rtol=0, atol=F32_TOL, err_msg=f"{mode} {v['action']}")
            assert np.linalg.norm(got) == pytest.approx(1.0, abs=1e-12)


def test_joint_moves_are_compensated_for_the_oracle_and_reported():
    env = make_env(control="joints", reconstructor="oracle", gar=False, num_objects=5)
    env.reset(seed=0)
    q0 = env.source.scene.arm_qpos.copy()
    for dq in ([0, 0, 0, 0, 0, 0, 0.25], [0.05, -0.03, 0, 0.04, 0, -0.05, 0]):
        q = q0 + np.array(dq)
        _, _, _, _, info = env.step(q)
        assert info["valid"].sum() >= 2
        assert np.nanmedian(info["icp_c_deg"][info["valid"]]) < 0.2
        assert np.nanmax(info["trans_drift"][info["valid"]]) < 0.002
        assert np.linalg.norm(info["camera_translation_m"]) > 1e-3  # the camera really moved
    env.close()


def test_reference_pose_from_reset_options_and_bad_joint_actions():
    env = make_env(control="joints", num_objects=4)
    q0 = robot.REACH_QPOS.copy()
    q0[6] += 0.1
    env.reset(seed=1, options={"arm_qpos": q0})
    _, _, _, _, info = env.step(q0)
    np.testing.assert_allclose(info["camera_rotation_rad"], 0, atol=1e-9)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(3))
    bad = q0.copy()
    bad[3] = 0.5
    with pytest.raises(ValueError, match="joint 4"):
        env.step(bad)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(7, np.nan))
    env.close()


@pytest.mark.slow
def test_check_env_joints_control():
    env = make_env(control="joints", num_objects=3, reconstructor="oracle")
    # check_env steps with a random joint vector: far from the reach pose the objects leave the view, so
    # infos carry NaN, which Gymnasium's determinism check cannot compare (see test_env_contract).
    env.action_space = type(env.action_space)(
        np.maximum(env.action_space.low, robot.REACH_QPOS - 0.01).astype(np.float32),
        np.minimum(env.action_space.high, robot.REACH_QPOS + 0.01).astype(np.float32))
    check_env(env, skip_render_check=True)
    env.close()


def test_robot_mode_drives_joint_actions_with_the_servos_and_reports_them():
    # rotation_mode="robot", control="joints": the joints are servo targets, physics runs, the metrics
    # compensate the achieved (FK) camera pose and info carries the same robot_* keys as camera control.
    env = make_env(rotation_mode="robot", control="joints", reconstructor="oracle", gar=False, num_objects=5)
    env.reset(seed=0)
    q0 = env.source.scene.arm_qpos.copy()
    for dq in ([0, 0, 0, 0, 0, 0, 0.25], [0.05, -0.03, 0, 0.04, 0, -0.05, 0]):
        _, _, _, _, info = env.step(q0 + np.array(dq))
        assert info["robot_ok"], info["robot_warning"]
        assert info["ik_converged"] and not info["at_joint_limit"]
        assert info["arm_settle_time_s"] > 0  # servos and physics, not a kinematic jump
        assert 0 < info["camera_rotation_error_deg"] < 0.05  # finite servo gains: near, not at, the request
        assert np.linalg.norm(info["camera_translation_m"]) > 1e-3  # the camera really moved
        v = info["valid"]
        assert v.sum() >= 2
        assert np.all(info["icp_c_deg"][v] < 1e-3) and np.all(info["trans_drift"][v] < 1e-4)
    # every step starts from the reference state: the same action gives the same result in any order
    _, _, _, _, after_other = env.step(q0 + np.array([0, 0, 0, 0, 0, 0, 0.25]))  # follows the second move
    _, _, _, _, after_same = env.step(q0 + np.array([0, 0, 0, 0, 0, 0, 0.25]))
    np.testing.assert_array_equal(after_other["camera_rotation_rad"], after_same["camera_rotation_rad"])
    # a joint on its limit is reported, not raised
    q = q0.copy()
    q[3] = robot.JOINT_LIMITS_RAD[3, 0]
    _, r, _, _, info = env.step(q)
    assert info["at_joint_limit"] and not info["robot_ok"] and "joint 4" in info["robot_warning"]
    assert np.isfinite(r)
    env.close()
