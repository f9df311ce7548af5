"""rotation_mode="robot" in the env: the arm moves the camera; metrics compensate the achieved pose."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import axis_action, make_env


@pytest.mark.parametrize("recon, kw", [("oracle", {}), ("prior_bias", {"alpha": 0.5})])
def test_robot_mode_compensates_the_achieved_pose(recon, kw):
    env = make_env(rotation_mode="robot", reconstructor=recon, reconstructor_kwargs=kw, gar=False, num_objects=5)
    env.reset(seed=0)
    n = 0
    for axis, angle in (("roll", 20), ("pitch", -20), ("yaw", 20), ("roll", -30)):
        _, _, _, _, info = env.step(axis_action(axis, angle))
        assert info["robot_ok"], info["robot_warning"]
        achieved = np.degrees(info["camera_rotation_rad"])
        assert abs(achieved[("roll", "pitch", "yaw").index(axis)] - angle) < 0.1
        assert np.linalg.norm(info["camera_translation_m"]) < 1e-3  # optical centre held within 1 mm
        v = info["valid"]
        n += v.sum()
        if recon == "oracle":
            assert np.all(info["icp_c_deg"][v] < 0.2) and np.all(info["trans_drift"][v] < 0.002)
        else:
            theta = np.degrees(np.linalg.norm(Rotation.from_euler("ZXY", info["camera_rotation_rad"]).as_rotvec()))
            np.testing.assert_allclose(info["rot_err_deg"][v], 0.5 * theta, atol=0.05)
    assert n >= 6
    env.close()


def test_robot_mode_reports_unreachable_targets_without_crashing():
    env = make_env(rotation_mode="robot", num_objects=4, max_rotation_deg=(30.0, 80.0, 20.0))
    env.reset(seed=0)
    _, r, _, _, info = env.step(axis_action("pitch", 70))
    assert not info["robot_ok"] and info["robot_warning"]
    assert np.isfinite(r)
    env.close()
