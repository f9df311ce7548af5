"""rotenv.evaluation.evaluator: the reward is the mean over the valid, finite objects."""
from __future__ import annotations

import numpy as np


def test_reward_is_the_mean_over_valid_finite_objects() -> None:
    from rotenv.evaluation import evaluator

    info = {"icp_c_deg": np.array([1.0, 3.0, 100.0, np.nan]), "valid": np.array([True, True, False, True])}
    assert evaluator.reward_from_info(info) == 2.0  # (1 + 3) / 2: the invalid 100 and the NaN are left out
    assert evaluator.reward_from_info({"icp_c_deg": np.array([5.0]), "valid": np.array([False])}) == 0.0
