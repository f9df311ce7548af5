"""Robot-motion protocol: camera rotations reached by IK + position servos + physics, joint targets,
limits reported (not raised), exact resets and undisturbed objects."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rotenv.camera import rot_from_action
from rotenv.errors import InvalidActionError, InvalidConfigError
from rotenv.protocols.arm import ArmDriver, MotionResult, RobotMotionConfig
from rotenv.sim import robot as rb
from rotenv.protocols.camera import CameraRotator

from helpers import make_env


@pytest.fixture(scope="module")
def env():
    e = make_env(reconstructor="oracle", gar=False)
    e.reset(seed=0)
    yield e
    e.close()


@pytest.fixture(scope="module")
def driver(env) -> ArmDriver:
    return ArmDriver(env.model, env.data, env.source.scene.arm_qpos)


@pytest.fixture()
def drv(driver) -> ArmDriver:
    driver.reset()
    return driver


def _geodesic_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R1.T @ R2) - 1.0) / 2.0, -1.0, 1.0))))


def _object_poses(env) -> list[tuple[np.ndarray, np.ndarray]]:
    return [env.source.scene.object_pose_world(i) for i in range(len(env.source.scene.objects))]


def _snapshot(env) -> dict:
    d = env.data
    R, p = rb.camera_pose_world(env.model, d)
    objs = _object_poses(env)
    return {"qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "ctrl": d.ctrl.copy(), "time": d.time,
            "R_cam": R, "p_cam": p, "obj_R": np.stack([o[0] for o in objs]), "obj_p": np.stack([o[1] for o in objs])}


def _assert_reached(r: MotionResult, rot: np.ndarray) -> None:
    assert r.ik_converged and not r.at_joint_limit and r.settled, r.warning
    assert r.warning == "" and r.ok
    assert np.linalg.norm(r.residual_translation_m) < 1e-3  # optical centre held within 1 mm
    assert r.rotation_error_deg < 0.1
    assert _geodesic_deg(r.rot_achieved, rot) < 0.1  # the same, measured independently of the driver
    assert r.physics_steps > 0 and r.settle_time_s > 0


def test_roll_20_keeps_optical_centre_and_reaches_rotation(env, drv):
    rot = rot_from_action(np.radians([20.0, 0.0, 0.0]))
    r = drv.move_to_camera_rotation(rot)
    _assert_reached(r, rot)
    # The achieved pose is the camera's pose in the (forwarded) data the env renders from.
    R, p = rb.camera_pose_world(env.model, env.data)
    np.testing.assert_array_equal(R, r.R_world_cam_achieved)
    np.testing.assert_array_equal(p, r.p_world_cam_achieved)
    np.testing.assert_allclose(R[:, 2], drv.R_world_cam_ref[:, 2], atol=2e-3)  # a roll keeps the optical axis


@pytest.mark.parametrize("action_deg", [
    (0, 20, 0), (0, -20, 0), (0, 0, 20), (0, 0, -20), (30, 0, 0), (-30, 0, 0),
    (30, 20, 20), (-30, -20, 20), (15, -10, -20),
])
def test_rotations_in_the_action_box_are_reached(drv, action_deg):
    rot = rot_from_action(np.radians(action_deg))
    _assert_reached(drv.move_to_camera_rotation(rot), rot)


def test_servo_lag_is_real_and_the_reported_relative_pose_is_consistent(env, drv):
    r = drv.move_to_camera_rotation(rot_from_action(np.radians([0.0, 20.0, 0.0])))
    # Finite servo gains: the arm stops near, not at, the IK solution, so the achieved pose is not the
    # requested one; the metrics compensate the achieved one.
    lag = np.abs(r.q_achieved - r.q_target).max()
    assert 0.0 < lag < drv.config.joint_pos_tol_rad
    assert r.rotation_error_deg > 0.0 and np.linalg.norm(r.residual_translation_m) > 0.0
    # T_a0 maps reference-camera coordinates of a world point to its current-camera coordinates.
    X_world = np.array([[0.6, 0.05, 0.02], [0.7, -0.1, 0.0], [0.5, 0.0, 0.1]])
    x0 = (X_world - r.p_world_cam_ref) @ r.R_world_cam_ref
    xa = (X_world - r.p_world_cam_achieved) @ r.R_world_cam_achieved
    np.testing.assert_allclose(x0 @ r.R_cur_ref.T + r.t_cur_ref_m, xa, atol=1e-12)
    np.testing.assert_allclose(r.R_cur_ref, r.rot_achieved.T, atol=1e-15)
    np.testing.assert_allclose(r.residual_translation_m,
                               r.R_world_cam_ref.T @ (r.p_world_cam_achieved - r.p_world_cam_ref), atol=1e-15)


def test_rotation_past_joint_4_limit_is_reported_not_raised(drv):
    r = drv.move_to_camera_rotation(rot_from_action(np.radians([0.0, 60.0, 0.0])))  # tilt far up
    assert not r.ik_converged and r.at_joint_limit and not r.ok
    assert 4 in r.limited_joints
    assert "IK did not converge" in r.warning and "joint 4" in r.warning
    lo, hi = rb.JOINT_LIMITS_RAD[:, 0], rb.JOINT_LIMITS_RAD[:, 1]
    assert np.all(r.q_target >= lo) and np.all(r.q_target <= hi)
    assert np.all(r.q_achieved >= lo - 1e-3) and np.all(r.q_achieved <= hi + 1e-3)
    assert r.settled  # the arm still comes to rest at the closest pose it can reach
    # Reported, and what is reported is the true achieved pose.
    assert np.linalg.norm(r.residual_translation_m) > 1e-3 and r.rotation_error_deg > 1.0
    assert r.rotation_error_deg == pytest.approx(_geodesic_deg(r.R_world_cam_requested, r.R_world_cam_achieved),
                                                 abs=1e-6)


def test_half_turn_roll_is_reported_not_raised(drv):
    r = drv.move_to_camera_rotation(rot_from_action(np.radians([180.0, 0.0, 0.0])))
    assert not r.ik_converged and r.at_joint_limit and r.warning


def test_move_to_joints_outside_limits_clips_and_flags(drv):
    q = np.array(drv.q_ref)
    q[3], q[5] = -3.5, 4.0  # joint 4 below, joint 6 above its range
    r = drv.move_to_joints(q)
    np.testing.assert_array_equal(r.q_target, np.clip(q, rb.JOINT_LIMITS_RAD[:, 0], rb.JOINT_LIMITS_RAD[:, 1]))
    assert r.at_joint_limit and r.limited_joints == (4, 6)
    assert "clipped" in r.warning and "joint 4" in r.warning and "joint 6" in r.warning
    assert r.settled
    np.testing.assert_allclose(r.q_achieved, r.q_target, atol=1e-3)
    assert r.rotation_error_deg > 1.0  # the requested (unclipped) pose was not reached


def test_move_to_joints_within_limits_reaches_their_camera_pose(drv):
    q = np.array(drv.q_ref) + np.array([0.05, -0.05, 0.05, 0.1, -0.1, 0.1, 0.2])
    r = drv.move_to_joints(q)
    assert r.ok and r.settled and r.ik_converged and r.ik_iterations == 0, r.warning
    np.testing.assert_array_equal(r.q_target, q)
    assert r.rotation_error_deg < 0.05
    assert np.linalg.norm(r.p_world_cam_achieved - r.p_world_cam_requested) < 5e-4


def test_bad_input_raises_value_errors(drv):
    with pytest.raises(InvalidActionError, match="NaN"):
        drv.move_to_joints(np.full(7, np.nan))
    with pytest.raises(InvalidActionError, match=r"\(7,\)"):
        drv.move_to_joints(np.zeros(6))
    with pytest.raises(InvalidActionError, match="not a rotation"):
        drv.move_to_camera_rotation(2.0 * np.eye(3))
    with pytest.raises(InvalidActionError, match=r"\(3, 3\)"):
        drv.move_to_camera_rotation(np.zeros(3))
    with pytest.raises(ValueError, match="max_settle_time_s"):
        RobotMotionConfig(max_settle_time_s=0.0)
    with pytest.raises(InvalidConfigError, match="ik_max_iterations"):
        RobotMotionConfig(ik_max_iterations=0)


def test_reset_restores_the_reference_state_exactly(env, drv):
    before = _snapshot(env)
    drv.move_to_camera_rotation(rot_from_action(np.radians([25.0, -15.0, 10.0])))
    drv.move_to_joints(np.array(drv.q_ref) + 0.1)
    assert not np.array_equal(_snapshot(env)["qpos"], before["qpos"])
    drv.reset()
    after = _snapshot(env)
    for k in before:
        np.testing.assert_array_equal(after[k], before[k], err_msg=k)
    np.testing.assert_array_equal(after["qpos"][drv.idx.qpos], drv.q_ref)
    np.testing.assert_array_equal(after["ctrl"][drv.idx.actuator], drv.q_ref)
    np.testing.assert_array_equal(after["R_cam"], drv.R_world_cam_ref)
    np.testing.assert_array_equal(after["p_cam"], drv.p_world_cam_ref)


def test_identical_sequences_give_identical_results(drv):
    def run() -> list[MotionResult]:
        drv.reset()
        return [drv.move_to_camera_rotation(rot_from_action(np.radians([20.0, 0.0, 0.0]))),
                drv.move_to_camera_rotation(rot_from_action(np.radians([0.0, -20.0, 10.0]))),
                drv.move_to_joints(np.array(drv.q_ref) - 0.05)]

    for a, b in zip(run(), run()):
        for name in ("R_world_cam_achieved", "p_world_cam_achieved", "q_target", "q_achieved",
                     "residual_translation_m"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert (a.physics_steps, a.rotation_error_deg, a.warning) == (b.physics_steps, b.rotation_error_deg, b.warning)


def test_objects_on_the_table_do_not_move_during_arm_motion(env, drv):
    before = _object_poses(env)
    results = [drv.move_to_camera_rotation(rot_from_action(np.radians(a)))
               for a in ([30.0, 0, 0], [0, 20.0, 0], [0, 0, -20.0], [-30.0, -20.0, 20.0])]
    for (R0, p0), (R1, p1) in zip(before, _object_poses(env)):
        assert np.linalg.norm(p1 - p0) < 1e-4
        assert _geodesic_deg(R0, R1) < 0.01
    assert all(r.object_drift_m < 1e-4 for r in results)
    assert all(r.physics_steps > 0 for r in results)  # the objects were simulated, not frozen


def test_time_limit_reports_an_unsettled_arm(env, drv):
    short = ArmDriver(env.model, env.data, drv.q_ref, RobotMotionConfig(max_settle_time_s=0.02))
    r = short.move_to_camera_rotation(rot_from_action(np.radians([20.0, 0.0, 0.0])))
    assert not r.settled and "did not settle" in r.warning
    assert r.physics_steps == round(0.02 / env.model.opt.timestep)


def test_kinematic_mode_has_no_servo_lag(env, drv):
    kin = ArmDriver(env.model, env.data, drv.q_ref, RobotMotionConfig(step_physics=False))
    objs = _object_poses(env)
    rot = rot_from_action(np.radians([20.0, 10.0, -10.0]))
    r = kin.move_to_camera_rotation(rot)
    assert r.ok and r.physics_steps == 0 and r.settled
    assert r.rotation_error_deg < 1e-4 and np.linalg.norm(r.residual_translation_m) < 1e-6
    np.testing.assert_array_equal(r.q_achieved, r.q_target)
    for (R0, p0), (R1, p1) in zip(objs, _object_poses(env)):
        np.testing.assert_array_equal(p1, p0)
        np.testing.assert_array_equal(R1, R0)


def test_driver_refuses_a_rotated_camera_mount(env):
    rotator = CameraRotator(env.model, env.source.scene.camera_id)
    scratch = mujoco.MjData(env.model)
    try:
        rotator.set_rotation(scratch, rot_from_action(np.radians([10.0, 0.0, 0.0])))
        with pytest.raises(ValueError, match="CameraRotator"):
            ArmDriver(env.model, scratch, env.source.scene.arm_qpos)
    finally:
        rotator.reset(scratch)
    np.testing.assert_array_equal(env.model.cam_quat[env.source.scene.camera_id], rotator.quat_ref)
