"""control="joints": the camera follows the arm by FK; metrics compensate the full relative pose."""
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rotenv.sim import robot

from conftest import make_env


def test_joint_moves_are_compensated_for_the_oracle_and_reported():
    env = make_env(control="joints", reconstructor="oracle", gar=False, num_objects=5)
    env.reset(seed=0)
    q0 = env.scene.arm_qpos.copy()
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
