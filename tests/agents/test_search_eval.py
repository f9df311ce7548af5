"""rotenv.agents.search_eval: how one evaluation's info becomes the searched value (aggregation over the
objects, clipping to the action box), checked against the env's own reward."""
import gymnasium as gym
import numpy as np
import pytest

import rotenv
from rotenv.agents.search_eval import evaluate, metric_value


# prior_bias's rotation error is exactly alpha * theta for every object (ICP-C is only the tilt for solids of
# revolution), so the reward grows with the rotation angle and peaks on corners of the box
ENV_KW = dict(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=False, width=160, height=120,
              num_objects=4, reward="rot_err_deg")


def test_metric_value_aggregation():
    info = {"valid": np.array([True, True, False]), "icp_c_deg": np.array([2.0, 4.0, 100.0]),
            "pen_rate_delta": 0.25}
    assert metric_value(info, 7.0, "reward") == (7.0, 2)
    assert metric_value(info, 7.0, "icp_c_deg") == (3.0, 2)
    assert metric_value(info, 7.0, "pen_rate_delta") == (0.25, 2)
    none = {"valid": np.zeros(3, bool), "icp_c_deg": np.full(3, np.nan), "pen_rate_delta": np.nan}
    assert metric_value(none, 0.0, "icp_c_deg") == (0.0, 0)
    assert metric_value(none, 0.0, "pen_rate_delta", invalid_value=-1.0) == (-1.0, 0)
    assert metric_value(info, 7.0, "icp_c_deg", min_valid=3) == (0.0, 2)


def test_evaluate_clips_and_matches_env_reward():
    env = gym.make(rotenv.ENV_ID, **ENV_KW)
    try:
        env.reset(seed=0)
        hi = env.action_space.high.astype(np.float64)
        a = np.array([0.2, -0.1, 0.15])
        _, reward, _, _, info = env.unwrapped.step(a)
        assert evaluate(env, a) == pytest.approx(reward)
        assert evaluate(env, a, "icp_c_deg") == pytest.approx(env.unwrapped.reward_from_info(info, "icp_c_deg"))
        far = np.array([1.0, 0.9, -0.05])  # outside the roll and pitch bounds: clipped onto them
        assert evaluate(env, far) == evaluate(env, [hi[0], hi[1], -0.05])
        with pytest.raises(ValueError):
            evaluate(env, [np.nan, 0.0, 0.0])
        with pytest.raises(ValueError):
            evaluate(env, [0.0, 0.0])
        if "abs_rel" not in info:  # an MDE term with ground-truth depth: not computed, said so
            with pytest.raises(ValueError, match="abs_rel"):
                evaluate(env, a, "abs_rel")
    finally:
        env.close()
