"""rotation_mode="homography" in the env: the paper's constant-FOV crops feed the same pipeline."""
import numpy as np
import pytest

from conftest import axis_action, make_env


def test_homography_mode_oracle_zero_drift_and_prior_bias_alpha_theta():
    for recon, kw in (("oracle", {}), ("prior_bias", {"alpha": 0.5})):
        env = make_env(rotation_mode="homography", reconstructor=recon, reconstructor_kwargs=kw, gar=False,
                       width=640, height=480, num_objects=5)
        env.reset(seed=2)
        n = 0
        for axis, angle in (("roll", 20), ("pitch", -15), ("yaw", 15)):
            _, _, _, _, info = env.step(axis_action(axis, angle))
            v = info["valid"]
            n += v.sum()
            if recon == "oracle":
                assert np.all(info["icp_c_deg"][v] < 0.2) and np.all(info["trans_drift"][v] < 0.002)
            else:
                np.testing.assert_allclose(info["rot_err_deg"][v], 0.5 * angle if angle > 0 else -0.5 * angle, atol=0.5)
        assert n >= 5
        env.close()


def test_homography_mode_reference_is_the_crop_and_bad_config_is_refused():
    env = make_env(rotation_mode="homography", num_objects=4, width=640, height=480)
    obs0, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(3))
    for k in obs0:
        np.testing.assert_array_equal(obs[k], obs0[k], err_msg=k)
    env.close()
    with pytest.raises(ValueError, match="control='camera'"):
        make_env(rotation_mode="homography", control="joints")
    env = make_env(rotation_mode="homography", homography_kwargs={"fov": 90}, num_objects=4)
    with pytest.raises(ValueError, match="source"):
        env.reset(seed=0)
