"""The Panda model and its wrist camera: kinematics against franka_description, camera frames, IK, servos."""
from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from rotenv.camera import Intrinsics, R_MJ_CV, rot_from_action
from rotenv.sim import robot as rb


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return rb.panda_spec().compile()


@pytest.fixture()
def data(model: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(model)
    rb.set_arm_qpos(model, d, rb.READY_QPOS)
    return d


def _geodesic_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R1.T @ R2) - 1.0) / 2.0, -1.0, 1.0))))


def test_flange_at_ready_matches_franka_description(model, data):
    # libfranka/franka_ros: the ready pose puts the flange at (0.307, 0, 0.590) and the TCP 0.1034 lower.
    np.testing.assert_allclose(data.site(rb.FLANGE_SITE).xpos, [0.307, 0.0, 0.590], atol=2e-3)
    np.testing.assert_allclose(data.body("panda_hand").xpos, [0.307, 0.0, 0.590], atol=2e-3)
    np.testing.assert_allclose(data.site(rb.TCP_SITE).xpos, [0.307, 0.0, 0.590 - 0.1034], atol=2e-3)
    # At ready the hand points straight down with its fingers opening along world y.
    R_world_hand = data.body("panda_hand").xmat.reshape(3, 3)
    np.testing.assert_allclose(R_world_hand, np.diag([1.0, -1.0, -1.0]), atol=1e-6)


def test_base_at_world_origin(model, data):
    np.testing.assert_allclose(data.body("panda_link0").xpos, 0.0, atol=1e-12)
    np.testing.assert_allclose(data.body("panda_link1").xpos, [0.0, 0.0, 0.333], atol=1e-12)


def test_camera_intrinsics_are_d435_colour(model):
    cam = model.camera(rb.CAMERA_NAME)
    assert cam.fovy[0] == pytest.approx(42.5)
    assert tuple(model.cam_resolution[cam.id]) == (640, 480)
    K = Intrinsics.from_fovy(float(cam.fovy[0]), 640, 480)
    # MuJoCo's fovy camera: f = (H / 2) / tan(fovy / 2) = 240 / tan(21.25 deg) = 617.16 px (a D435's colour
    # stream reads about 614 px: 0.5 % off, see panda.xml)
    assert K.fy == pytest.approx(240.0 / np.tan(np.radians(21.25)), rel=1e-12)
    assert K.fx == K.fy


@pytest.mark.parametrize("which", ["ready", "random"])
def test_camera_and_site_frames_coincide(model, data, which):
    if which == "random":
        rng = np.random.default_rng(3)
        q = rng.uniform(rb.JOINT_LIMITS_RAD[:, 0], rb.JOINT_LIMITS_RAD[:, 1])
        rb.set_arm_qpos(model, data, q)
    cam_id, site_id = model.camera(rb.CAMERA_NAME).id, model.site(rb.CAMERA_SITE).id
    np.testing.assert_allclose(data.site_xmat[site_id], data.cam_xmat[cam_id], atol=1e-12)
    np.testing.assert_allclose(data.site_xpos[site_id], data.cam_xpos[cam_id], atol=1e-12)


def test_camera_mount_in_hand_frame(model, data):
    R_world_hand = data.body("panda_hand").xmat.reshape(3, 3)
    p_world_hand = data.body("panda_hand").xpos
    R_world_cam_cv, p_world_cam = rb.camera_pose_world(model, data)
    np.testing.assert_allclose(R_world_hand.T @ (p_world_cam - p_world_hand), [0.05, -0.0325, 0.04], atol=1e-9)
    R_hand_cam_cv = R_world_hand.T @ R_world_cam_cv
    np.testing.assert_allclose(R_hand_cam_cv[:, 2], [0, 0, 1], atol=1e-9)   # optical axis = approach
    np.testing.assert_allclose(-R_hand_cam_cv[:, 1], [1, 0, 0], atol=1e-9)  # image up = hand +x


def test_camera_pose_world_is_opencv_rotation(model, data):
    for q in (rb.READY_QPOS, rb.REACH_QPOS):
        rb.set_arm_qpos(model, data, q)
        R, p = rb.camera_pose_world(model, data)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
        R_mj = data.cam_xmat[model.camera(rb.CAMERA_NAME).id].reshape(3, 3)
        np.testing.assert_allclose(R[:, 2], -R_mj[:, 2], atol=1e-12)
        np.testing.assert_allclose(R, R_mj @ R_MJ_CV, atol=1e-12)
        np.testing.assert_allclose(p, data.cam_xpos[model.camera(rb.CAMERA_NAME).id])


def test_ik_roll_about_optical_axis_from_reach_pose(model, data):
    rb.set_arm_qpos(model, data, rb.REACH_QPOS)
    R0, p0 = rb.camera_pose_world(model, data)
    qpos_before = data.qpos.copy()
    R_target = R0 @ rot_from_action(np.radians([20.0, 0.0, 0.0]))
    result = rb.solve_camera_ik(model, data, R_target, p0, rb.REACH_QPOS)
    assert result.converged and not result.at_limit
    assert result.pos_err_m < 1e-3 and result.rot_err_deg < 0.1
    assert result.iterations <= 10
    np.testing.assert_array_equal(data.qpos, qpos_before)  # the given data is left alone
    # The residual it reports is the residual one gets by FK.
    rb.set_arm_qpos(model, data, result.qpos)
    R1, p1 = rb.camera_pose_world(model, data)
    assert np.linalg.norm(p1 - p0) < 1e-3
    assert _geodesic_deg(R1, R_target) < 0.1
    np.testing.assert_allclose(R1[:, 2], R0[:, 2], atol=1e-3)  # a roll keeps the optical axis


def test_ik_covers_the_action_box_corners_at_reach(model, data):
    rb.set_arm_qpos(model, data, rb.REACH_QPOS)
    R0, p0 = rb.camera_pose_world(model, data)
    for roll, pitch, yaw in itertools.product((-30.0, 30.0), (-20.0, 20.0), (-20.0, 20.0)):
        result = rb.solve_camera_ik(model, data, R0 @ rot_from_action(np.radians([roll, pitch, yaw])), p0,
                                    rb.REACH_QPOS)
        assert result.converged and not result.at_limit, (roll, pitch, yaw, result)


def test_ik_unreachable_target_reports_instead_of_raising(model, data):
    R0, _ = rb.camera_pose_world(model, data)
    result = rb.solve_camera_ik(model, data, R0, np.array([1.5, 0.0, 0.5]), rb.READY_QPOS, max_iterations=50)
    assert not result.converged and result.pos_err_m > 0.3
    assert np.all(result.qpos >= rb.JOINT_LIMITS_RAD[:, 0]) and np.all(result.qpos <= rb.JOINT_LIMITS_RAD[:, 1])
    with pytest.raises(rb.IKNotConvergedError, match="out of reach"):
        rb.look_at_qpos(model, data, np.array([1.5, 0.0, 0.5]), np.array([2.0, 0.0, 0.0]), np.array([1.0, 0, 0]))


def test_reach_pose_looks_at_target_with_image_top_far(model, data):
    p_cam, target, up = rb.reach_camera_pose()
    np.testing.assert_allclose(p_cam, rb.REACH_CAMERA_POSITION)
    q = rb.look_at_qpos(model, data, p_cam, target, up)
    np.testing.assert_allclose(q, rb.REACH_QPOS, atol=1e-5)
    rb.set_arm_qpos(model, data, q)
    R, p = rb.camera_pose_world(model, data)
    np.testing.assert_allclose(p, p_cam, atol=1e-5)
    axis = (target - p) / np.linalg.norm(target - p)
    assert np.degrees(np.arccos(np.clip(R[:, 2] @ axis, -1, 1))) < 1e-3
    assert np.degrees(np.arcsin(-R[2, 2])) == pytest.approx(rb.REACH_DEPRESSION_DEG, abs=1e-3)
    image_up = -R[:, 1]
    assert image_up[0] > 0.8 and abs(image_up[1]) < 1e-6  # image top towards +x, no roll
    assert data.ncon == 0  # no self-contact


def test_joint_limits_compiled(model):
    ids = [model.joint(n).id for n in rb.ARM_JOINTS]
    np.testing.assert_array_equal(model.jnt_range[ids], rb.JOINT_LIMITS_RAD)
    assert all(model.jnt_limited[ids])
    np.testing.assert_allclose(model.jnt_axis[ids], np.tile([0.0, 0.0, 1.0], (7, 1)))
    act = [model.actuator(n).id for n in rb.ARM_ACTUATORS]
    np.testing.assert_array_equal(model.actuator_ctrlrange[act], rb.JOINT_LIMITS_RAD)
    np.testing.assert_array_equal(model.actuator_trnid[act, 0], ids)
    assert model.nq == 7 and model.nu == 7  # fingers are welded open


def test_gravcomp_compiled_on_every_robot_body(model):
    for name in rb.ROBOT_BODIES:
        assert model.body_gravcomp[model.body(name).id] == 1.0, name


def test_servos_hold_ready_for_one_second(model):
    d = mujoco.MjData(model)
    rb.set_arm_qpos(model, d, rb.READY_QPOS)
    idx = rb.arm_indices(model)
    worst = 0.0
    for _ in range(int(round(1.0 / model.opt.timestep))):
        mujoco.mj_step(model, d)
        worst = max(worst, float(np.max(np.abs(d.qpos[idx.qpos] - rb.READY_QPOS))))
    assert worst < 1e-3
    assert d.ncon == 0


def test_servos_track_a_camera_rotation(model):
    d = mujoco.MjData(model)
    rb.set_arm_qpos(model, d, rb.REACH_QPOS)
    R0, p0 = rb.camera_pose_world(model, d)
    q_target = rb.solve_camera_ik(model, d, R0 @ rot_from_action(np.radians([0.0, 10.0, 0.0])), p0).qpos
    d.ctrl[rb.arm_indices(model).actuator] = q_target
    for _ in range(int(round(1.5 / model.opt.timestep))):
        mujoco.mj_step(model, d)
    np.testing.assert_allclose(d.qpos[:7], q_target, atol=2e-3)


def test_scene_can_add_bodies_before_compiling():
    spec = rb.panda_spec()
    body = spec.worldbody.add_body(name="probe", pos=[0.6, 0.0, 0.05])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, 0.02])
    m = spec.compile()
    assert m.nq == 14 and m.body_gravcomp[m.body("panda_hand").id] == 1.0
    np.testing.assert_allclose(m.key("ready").qpos[:7], rb.READY_QPOS, atol=1e-7)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_missing_gymnasium_robotics_names_pip(monkeypatch):
    real = rb.importlib.util.find_spec
    monkeypatch.setattr(rb.importlib.util, "find_spec",
                        lambda name, *a: None if name == "gymnasium_robotics" else real(name, *a))
    with pytest.raises(ModuleNotFoundError, match="pip install gymnasium-robotics"):
        rb.franka_mesh_dir()


def test_mesh_dir_found_without_importing_gymnasium_robotics():
    import sys

    assert (rb.franka_mesh_dir() / "collision" / "finger.stl").is_file()
    before = set(sys.modules)
    rb.franka_mesh_dir()
    assert not any(m.startswith("gymnasium_robotics") for m in set(sys.modules) - before)


def test_servos_settle_after_a_large_saturating_move(model):
    # READY -> REACH saturates several servos; they must settle without chattering (kv vs force limit).
    d = mujoco.MjData(model)
    rb.set_arm_qpos(model, d, rb.READY_QPOS)
    d.ctrl[rb.arm_indices(model).actuator] = rb.REACH_QPOS
    for _ in range(int(round(3.0 / model.opt.timestep))):
        mujoco.mj_step(model, d)
    np.testing.assert_allclose(d.qpos[:7], rb.REACH_QPOS, atol=1e-3)
    assert np.max(np.abs(d.qvel[:7])) < 1e-3
