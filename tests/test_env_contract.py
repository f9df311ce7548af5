"""The Gymnasium contract (docs/env.md): check_env, determinism, memory, reward, bad input."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rotenv
from rotenv.envs.rotation_env import RotationEnv
from rotenv.errors import RotenvInputError
from rotenv.recon.base import ObjectRecon
from rotenv.registry import RECONSTRUCTORS

from helpers import SMALL, axis_action, make_env


def test_check_env_on_registered_id():
    """Gymnasium's checker compares step infos with np.allclose without equal_nan (NaN != NaN), so it runs on
    a configuration where every object stays valid (asserted first, so the check is not vacuous); the
    NaN-bearing determinism is covered by test_seeded_determinism_same_seed_same_actions."""
    env = gym.make(rotenv.ENV_ID, **SMALL, num_objects=4, max_rotation_deg=(3.0, 3.0, 3.0),
                   render_mode="rgb_array")
    env.unwrapped.action_space.seed(123)
    env.unwrapped.reset(seed=123)
    _, _, _, _, info = env.unwrapped.step(env.unwrapped.action_space.sample())
    assert info["valid"].all()
    assert all(np.isfinite(v).all() for k, v in info.items() if isinstance(v, (float, np.ndarray)) and k != "object_names"
               and np.asarray(v).dtype.kind == "f")
    check_env(env.unwrapped)
    frame = env.unwrapped.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    env.close()


def _nan_aware_equivalence(a, b, exact: bool = False) -> bool:
    """gymnasium's data_equivalence, except that NaN equals NaN (its np.allclose has no equal_nan)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_nan_aware_equivalence(a[k], b[k], exact) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_nan_aware_equivalence(x, y, exact) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        if a.dtype == object:
            return all(_nan_aware_equivalence(x, y, exact) for x, y in zip(a, b))
        if a.dtype.kind not in "fc":
            return bool(np.all(a == b))
        return bool(np.array_equal(a, b, equal_nan=True)) if exact else np.allclose(a, b, 1e-5, 1e-5, equal_nan=True)
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return bool(a == b)


def test_check_env_on_the_default_configuration(monkeypatch):
    """The registered id with its defaults, full action box: check_env's random action leaves objects
    invalid, so info holds NaN ('not computed', docs/env.md), and gymnasium's determinism check
    compares infos with np.allclose without equal_nan. With that one comparison made NaN-aware the whole
    checker passes; unpatched, the only failure allowed is that one (should gymnasium compare NaN-aware one
    day, the unpatched run simply passes too)."""
    import gymnasium.utils.env_checker as checker

    env = gym.make(rotenv.ENV_ID, **SMALL).unwrapped
    env.action_space.seed(123)
    env.reset(seed=123)
    *_, info = env.step(env.action_space.sample())
    assert np.isnan(info["icp_c_deg"]).any()  # the case this test is about
    try:
        check_env(env)
    except AssertionError as e:
        assert "step info are not equivalent" in str(e), e
    monkeypatch.setattr(checker, "data_equivalence", _nan_aware_equivalence)
    check_env(env)
    env.close()


def test_registered_with_time_limit_and_json_kwargs():
    spec = gym.spec(rotenv.ENV_ID)
    assert spec.max_episode_steps is not None
    env = gym.make(rotenv.ENV_ID, **SMALL, num_objects=4, reconstructor="prior_bias",
                   reconstructor_kwargs={"alpha": 0.5})
    assert isinstance(env.unwrapped, RotationEnv)
    env.close()


def test_seeded_determinism_same_seed_same_actions():
    actions = [axis_action("roll", 10), axis_action("pitch", -15), np.radians([5.0, 5.0, -5.0])]

    def run():
        env = make_env(num_objects=5, depth="sensor")
        obs0, _ = env.reset(seed=11)
        out = [obs0]
        infos = []
        for a in actions:
            obs, r, *_ , info = env.step(a)
            out.append(obs)
            infos.append((r, info))
        env.close()
        return out, infos

    o1, i1 = run()
    o2, i2 = run()
    for a, b in zip(o1, o2):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for (r1, f1), (r2, f2) in zip(i1, i2):
        assert r1 == r2
        assert f1.keys() == f2.keys()
        for k in f1:  # every info term, NaN where not computed counting as equal
            np.testing.assert_array_equal(f1[k], f2[k], err_msg=k)


def test_observations_do_not_share_memory_between_steps():
    env = make_env(num_objects=4)
    obs0, _ = env.reset(seed=2)
    obs1, *_ = env.step(axis_action("roll", 5))
    obs2, *_ = env.step(axis_action("roll", 5))
    for k in obs0:
        assert not np.shares_memory(obs0[k], obs1[k]), k
        assert not np.shares_memory(obs1[k], obs2[k]), k
    env.close()


def test_rerender_at_angle_zero_reproduces_reference_exactly():
    env = make_env(num_objects=5)
    obs0, _ = env.reset(seed=4)
    env.step(axis_action("pitch", 15))
    obs, *_ = env.step(np.zeros(3))
    for k in obs0:
        np.testing.assert_array_equal(obs[k], obs0[k], err_msg=k)
    env.close()


def test_reward_equals_mean_icp_c_over_valid_objects():
    env = make_env(num_objects=5)
    env.reset(seed=5)
    for a in (axis_action("roll", 20), axis_action("yaw", -10)):
        _, r, term, trunc, info = env.step(a)
        v = info["icp_c_deg"][info["valid"]]
        assert r == pytest.approx(float(np.mean(v)) if len(v) else 0.0)
        assert not term and not trunc
    env.close()


def test_info_keys_shapes_and_observation_in_space():
    env = make_env(num_objects=4)
    obs0, _ = env.reset(seed=6)
    obs, r, _, _, info = env.step(axis_action("yaw", 10))
    assert env.observation_space.contains(obs)
    n = env.n_slots
    for k, shape in {"object_names": (n,), "valid": (n,), "layout_R": (n, 3, 3), "layout_t": (n, 3),
                     "layout_s": (n,), "gar_R": (n, 3, 3), "icp_c_deg": (n,), "rot_err_deg": (n,),
                     "trans_drift": (n,), "scale_drift": (n,), "gar_icp_c_deg": (n,), "gar_rot_err_deg": (n,),
                     "gar_trans_drift": (n,), "gar_scale_drift": (n,), "camera_rotation_rad": (3,),
                     "camera_translation_m": (3,)}.items():
        assert np.shape(info[k]) == shape, k
    for k in ("pen_rate", "pen_rate_ref", "pen_rate_delta"):
        assert np.isscalar(info[k])
    assert len(info["errors"]) == n and "timings_ms" not in info  # only with record_timings=True
    assert env.last_timings_ms["step_total"] > 0
    np.testing.assert_allclose(info["camera_rotation_rad"], [0, 0, np.radians(10)], atol=1e-6)
    np.testing.assert_allclose(info["camera_translation_m"], 0, atol=1e-9)
    # gravity observation is the world's down in the current camera frame: g_a = R_a g_0 with R_a = Rot(a)^T,
    # Rot(a) = scipy from_euler("ZXY", (roll, pitch, yaw)) (float32: 1e-7); its sign and frame against MuJoCo's
    # camera pose are checked in test_gravity.py
    from scipy.spatial.transform import Rotation
    R_a = Rotation.from_euler("ZXY", [0.0, 0.0, 10.0], degrees=True).as_matrix().T
    assert obs["gravity"].dtype == np.float32 and np.linalg.norm(obs["gravity"]) == pytest.approx(1, abs=1e-6)
    np.testing.assert_allclose(obs["gravity"], R_a @ obs0["gravity"].astype(np.float64), rtol=0, atol=1e-7)
    assert obs0["gravity"][1] > 0.4 and obs0["gravity"][2] > 0.8  # the camera looks down: down the image, ahead
    env.close()


@pytest.mark.parametrize("action, fragment", [
    (np.array([np.nan, 0, 0]), "NaN"),
    (np.zeros(2), "shape"),
    (np.zeros((3, 1)), "shape"),
    (np.radians([45.0, 0, 0]), "outside the bounds"),
    ("roll", "not numeric"),
])
def test_bad_actions_raise_clear_value_errors(action, fragment):
    env = make_env(num_objects=4)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=fragment) as e:
        env.step(action)
    assert "roll" in str(e.value) or "expected" in str(e.value)
    env.close()


@pytest.mark.parametrize("kwargs, fragment", [
    ({"scene": "no_such_scene"}, "tabletop"),
    ({"reconstructor": "sam9d"}, "geometric"),
    ({"depth": "lidar"}, "sensor"),
    ({"rotation_mode": "teleport"}, "camera"),
    ({"reward": "happiness"}, "icp_c_deg"),
    ({"reward": "gar_icp_c_deg", "gar": False}, "gar=False computes none"),
    ({"reconstructor": "prior_bias", "reconstructor_kwargs": {"beta": 1}}, "alpha"),
    ({"reconstructor": "prior_bias", "reconstructor_kwargs": {"alpha": 1.5}}, r"alpha must be in \[0, 1\], got 1.5"),
    ({"depth": "sensor", "depth_kwargs": {"baseline_m": -1}}, "baseline_m must be > 0, got -1"),
    ({"gar_kwargs": {"n_points": 0}}, "n_points must be an int >= 1, got 0"),
    ({"gar_kwargs": {"lambda": 1}}, "lambda_grav"),
    ({"render_profile": "cinematic"}, "fast"),
])
def test_bad_config_names_what_exists(kwargs, fragment):
    """Unknown names and out-of-range values in any config: a RotenvInputError (a ValueError) that
    names what was given and what is allowed, raised when the env is made."""
    with pytest.raises(RotenvInputError, match=fragment):
        gym.make(rotenv.ENV_ID, **SMALL, **kwargs)


class _Flaky:
    """Raises for object 0, returns NaN for object 1, empty mesh for object 2; oracle otherwise."""

    name = "flaky"
    uses_privileged = True

    def reconstruct(self, observation, i, privileged):
        import trimesh
        o = privileged.truth[i]
        if i == 0:
            raise RuntimeError("model crashed")
        if i == 1:
            return ObjectRecon(o.canonical_mesh, np.full((3, 3), np.nan), o.t_cam_obj, o.scale_m)
        if i == 2:
            return ObjectRecon(trimesh.Trimesh(), o.R_cam_obj, o.t_cam_obj, o.scale_m)
        return ObjectRecon(o.canonical_mesh, o.R_cam_obj, o.t_cam_obj, o.scale_m)


def test_failing_reconstructor_marks_objects_invalid_and_goes_on():
    RECONSTRUCTORS.register("flaky", _Flaky, source="user")
    try:
        env = make_env(reconstructor="flaky", num_objects=5)
        env.reset(seed=1)
        for a in (axis_action("roll", 5), axis_action("roll", 10)):
            _, r, _, _, info = env.step(a)
            assert not info["valid"][:3].any()
            assert "model crashed" in info["errors"][0]
            assert "NaN" in info["errors"][1]
            assert "empty" in info["errors"][2]
            assert np.isnan(info["icp_c_deg"][:3]).all()
            assert np.isfinite(r)
        env.close()
    finally:
        RECONSTRUCTORS.unregister("flaky")
