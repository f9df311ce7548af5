"""Constructor options of the env that no other test runs (docs/env.md): every ``reward=`` name, a
list-valued ``num_objects``, ``render_profile="quality"``, ``record_timings`` and the registered TimeLimit."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

import rotenv
from rotenv.envs.settings import REWARDS
from helpers import SMALL, axis_action, make_env

#: docs/env.md: the eight allowed reward names
DOCUMENTED_REWARDS = ("icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "gar_icp_c_deg", "gar_rot_err_deg",
                      "gar_trans_drift", "gar_scale_drift")
ACTION = axis_action("roll", 20.0) + axis_action("yaw", 8.0)


def _documented_reward(info: dict, name: str) -> float:
    """docs/env.md: mean of info[name] over the slots with valid[i] and a finite value, 0.0 when none."""
    vals = [v for v, ok in zip(info[name], info["valid"]) if ok and np.isfinite(v)]
    return float(np.mean(vals)) if vals else 0.0


def test_every_reward_name_is_its_documented_mean():
    """One env per allowed name, same seed and action: the reward is the mean of that name's info term over
    the valid objects, the infos agree (the name changes only the reward), and the eight rewards are not
    all equal (so a reward stuck on one term is seen)."""
    assert tuple(REWARDS) == DOCUMENTED_REWARDS
    rewards, first = {}, None
    for name in DOCUMENTED_REWARDS:
        env = make_env(reward=name)
        try:
            env.reset(seed=0)
            _, reward, terminated, truncated, info = env.step(ACTION)
        finally:
            env.close()
        assert not terminated and not truncated
        assert info["valid"].sum() >= 2
        assert reward == pytest.approx(_documented_reward(info, name), rel=1e-15, abs=0), name
        rewards[name] = reward
        if first is None:
            first = info
        for k in DOCUMENTED_REWARDS:
            np.testing.assert_array_equal(info[k], first[k])
    # GAR keeps t and s: its drift rewards are the layout's
    assert rewards["gar_trans_drift"] == rewards["trans_drift"]
    assert rewards["gar_scale_drift"] == rewards["scale_drift"]
    distinct = {rewards[k] for k in ("icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "gar_icp_c_deg",
                                     "gar_rot_err_deg")}
    assert len(distinct) == 6, rewards


def test_num_objects_range_draws_counts_in_range():
    """``num_objects=[2, 3]``: every reset has 2 or 3 objects, both counts occur over seeds, and the info
    arrays keep 3 slots (the upper bound) with the unused one empty."""
    env = make_env(num_objects=[2, 3], gar=False)
    try:
        counts = []
        for seed in range(6):
            obs, info = env.reset(seed=seed)
            n = len(env.source.scene.objects)
            counts.append(n)
            assert len(info["object_names"]) == len(info["valid"]) == info["layout_R"].shape[0] == 3
            assert [bool(s) for s in info["object_names"]] == [True] * n + [False] * (3 - n)
            assert info["errors"][n:] == ["no object in this slot"] * (3 - n)
            assert set(np.unique(obs["segmentation"])) <= set(range(n + 1))
        assert set(counts) == {2, 3}, counts
    finally:
        env.close()


@pytest.fixture(scope="module")
def profiles() -> dict:
    """The reference observation of one scene in both render profiles."""
    out = {}
    for profile in ("fast", "quality"):
        env = make_env(render_profile=profile, gar=False)
        try:
            out[profile], _ = env.reset(seed=0)
        finally:
            env.close()
    return out


def test_quality_render_profile_renders_and_differs_from_fast(profiles):
    """The same scene and view in both profiles: the same segmentation, a real image (not blank), and
    different colours (shadows, reflections, MSAA)."""
    fast, quality = profiles["fast"], profiles["quality"]
    np.testing.assert_array_equal(quality["segmentation"], fast["segmentation"])
    assert quality["rgb"].shape == fast["rgb"].shape == (SMALL["height"], SMALL["width"], 3)
    assert quality["rgb"].std() > 10
    diff = np.abs(quality["rgb"].astype(int) - fast["rgb"].astype(int))
    assert diff.mean() > 1.0 and (diff.max(axis=2) > 20).mean() > 0.01, (diff.mean(), (diff.max(axis=2) > 20).mean())


def test_quality_render_profile_keeps_the_true_depth(profiles):
    """The profile is a look (docs/env.md: shadows, reflections, MSAA); the depth, which the metrics treat as
    the truth, must not depend on it. (It did: read from the multisampled colour pass, quality's depth was off
    by a median -0.07 % everywhere and up to 0.19 m at edges against mujoco.mj_ray; it now comes from the
    segmentation pass, which MuJoCo draws without multisampling.)"""
    np.testing.assert_array_equal(profiles["quality"]["depth"], profiles["fast"]["depth"])


RESET_TIMINGS = {"build_and_settle", "render", "depth", "reconstruct", "pose_stage", "gar"}
STEP_TIMINGS = {"render", "depth", "reconstruct", "pose_stage", "gar", "layout_metrics", "penetration", "step_total"}


@pytest.mark.parametrize("depth", ["gt", "sensor"])
def test_record_timings_puts_the_documented_keys_in_info(depth):
    """``record_timings=True``: info["timings_ms"] has exactly the documented keys (``mde_scene`` with the MDE
    metrics, on by default with ``depth="sensor"``), non-negative, the step's parts within ``step_total``,
    and equal to ``last_timings_ms``; without it there is no ``timings_ms`` in info."""
    env = make_env(record_timings=True, depth=depth)
    try:
        _, info = env.reset(seed=0)
        assert set(info["timings_ms"]) == RESET_TIMINGS
        assert info["timings_ms"] == env.last_timings_ms
        _, _, _, _, info = env.step(ACTION)
        t = info["timings_ms"]
        assert set(t) == STEP_TIMINGS | ({"mde_scene"} if depth == "sensor" else set())
        assert all(np.isfinite(v) and v >= 0 for v in t.values()), t
        assert sum(v for k, v in t.items() if k != "step_total") <= t["step_total"], t
        assert t == env.last_timings_ms
    finally:
        env.close()
    env = make_env(depth=depth)
    try:
        _, info = env.reset(seed=0)
        assert "timings_ms" not in info
        _, _, _, _, info = env.step(ACTION)
        assert "timings_ms" not in info and set(env.last_timings_ms) >= STEP_TIMINGS
    finally:
        env.close()


def test_time_limit_truncates_at_max_episode_steps():
    """``gym.make`` wraps the env in a TimeLimit (registered at 200 steps); with ``max_episode_steps=3`` the
    third step is truncated, the env itself never terminates, and a reset starts the count again."""
    env = gym.make(rotenv.ENV_ID, width=160, height=120, gar=False, max_episode_steps=3)
    try:
        assert env.spec.max_episode_steps == 3
        env.reset(seed=0)
        flags = [env.step(axis_action("roll", 5.0 * (k + 1)))[2:4] for k in range(3)]
        assert flags == [(False, False), (False, False), (False, True)]
        env.reset(seed=0)
        assert env.step(axis_action("roll", 5.0))[2:4] == (False, False)
    finally:
        env.close()
    env = gym.make(rotenv.ENV_ID, width=160, height=120, gar=False)
    try:
        assert env.spec.max_episode_steps == 200
        w, limits = env, []
        while isinstance(w, gym.Wrapper):
            if isinstance(w, TimeLimit):
                limits.append(w._max_episode_steps)
            w = w.env
        assert limits == [200]
    finally:
        env.close()
