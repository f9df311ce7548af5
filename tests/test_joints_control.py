"""control="joints": the camera follows the arm by FK; metrics compensate the full relative pose."""
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rotenv.sim import robot

from helpers import make_env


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
