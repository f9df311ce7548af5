"""rotenv.envs.rotation_env.RotationEnv, the Gymnasium env (docs/env.md): check_env, determinism, memory,
reward, bad input, the constructor options (every ``reward=`` name, a list-valued ``num_objects``,
``render_profile="quality"``, ``record_timings``, the registered TimeLimit), the view's noise generator keyed
by episode and view, the three protocol calls the env makes, and Gymnasium's async vector env."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import TimeLimit

import rotenv
from helpers import SMALL, axis_action, make_env, nan_aware_equivalence
from rotenv.envs.rotation_env import RotationEnv
from rotenv.envs.settings import REWARDS
from rotenv.errors import InvalidConfigError, RotenvInputError
from rotenv.protocols.camera import CameraReRender
from rotenv.recon.base import ObjectRecon
from rotenv.registry import RECONSTRUCTORS, ROTATION_PROTOCOLS


@pytest.mark.slow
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


@pytest.mark.slow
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
    monkeypatch.setattr(checker, "data_equivalence", nan_aware_equivalence)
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


#: docs/env.md: the eight allowed reward names
DOCUMENTED_REWARDS = ("icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "gar_icp_c_deg", "gar_rot_err_deg",
                      "gar_trans_drift", "gar_scale_drift")
ACTION = axis_action("roll", 20.0) + axis_action("yaw", 8.0)


def _documented_reward(info: dict, name: str) -> float:
    """docs/env.md: mean of info[name] over the slots with valid[i] and a finite value, 0.0 when none."""
    vals = [v for v, ok in zip(info[name], info["valid"]) if ok and np.isfinite(v)]
    return float(np.mean(vals)) if vals else 0.0


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_quality_render_profile_renders_and_differs_from_fast(profiles):
    """The same scene and view in both profiles: the same segmentation, a real image (not blank), and
    different colours (shadows, reflections, MSAA)."""
    fast, quality = profiles["fast"], profiles["quality"]
    np.testing.assert_array_equal(quality["segmentation"], fast["segmentation"])
    assert quality["rgb"].shape == fast["rgb"].shape == (SMALL["height"], SMALL["width"], 3)
    assert quality["rgb"].std() > 10
    diff = np.abs(quality["rgb"].astype(int) - fast["rgb"].astype(int))
    assert diff.mean() > 1.0 and (diff.max(axis=2) > 20).mean() > 0.01, (diff.mean(), (diff.max(axis=2) > 20).mean())


@pytest.mark.slow
def test_quality_render_profile_keeps_the_true_depth(profiles):
    """The profile is a look (docs/env.md: shadows, reflections, MSAA); the depth, which the metrics treat as
    the truth, must not depend on it. The depth comes from the segmentation pass, which MuJoCo draws without
    multisampling; read from the multisampled colour pass, quality's depth would be off by a median -0.07 %
    everywhere and up to 0.19 m at edges against mujoco.mj_ray."""
    np.testing.assert_array_equal(profiles["quality"]["depth"], profiles["fast"]["depth"])


RESET_TIMINGS = {"build_and_settle", "render", "depth", "reconstruct", "pose_stage", "gar"}
STEP_TIMINGS = {"render", "depth", "reconstruct", "pose_stage", "gar", "layout_metrics", "penetration", "step_total"}


@pytest.mark.slow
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


def test_view_rng_is_a_function_of_episode_and_action_bits() -> None:
    from rotenv.envs import rotation_env

    a = np.radians([5.0, 0.0, -2.0])
    assert np.array_equal(rotation_env.view_rng(7, a).normal(size=4), rotation_env.view_rng(7, a.copy()).normal(size=4))
    # -0.0 and +0.0 are the same view; another action or episode draws other noise
    assert np.array_equal(rotation_env.view_rng(7, np.array([-0.0, 0.0, 0.0])).normal(size=3),
                          rotation_env.view_rng(7, np.zeros(3)).normal(size=3))
    assert not np.array_equal(rotation_env.view_rng(7, a).normal(size=4), rotation_env.view_rng(8, a).normal(size=4))


class _CountingProtocol(CameraReRender):
    """The camera protocol, counting the protocol calls the env makes."""

    name = "counting"

    def __init__(self, render, control="camera", label="none"):
        super().__init__(render, control)
        self.calls: list[str] = []
        self.label = label

    def reset(self, scene, arm_qpos=None):
        self.calls.append("reset")
        return super().reset(scene, arm_qpos)

    def apply(self, action):
        self.calls.append("apply")
        return super().apply(action)

    def observe(self):
        self.calls.append("observe")
        return super().observe()


def test_a_registered_rotation_protocol_drives_the_env_through_three_calls(registered):
    name = registered(ROTATION_PROTOCOLS, "counting_test", _CountingProtocol)
    env = make_env(rotation_mode=name, reconstructor="prior_bias", num_objects=4, rotation_kwargs={"label": "x"})
    base = make_env(reconstructor="prior_bias", num_objects=4)
    assert env.protocol.label == "x"
    with pytest.raises(InvalidConfigError, match=r"unknown keys \['colour'\].*label"):
        make_env(rotation_mode=name, rotation_kwargs={"colour": 1})
    try:
        env.reset(seed=5)
        base.reset(seed=5)
        out = [env.step(axis_action("roll", d))[4] for d in (10, -20)]
        ref = [base.step(axis_action("roll", d))[4] for d in (10, -20)]
        calls = env.protocol.calls
    finally:
        env.close()
        base.close()
    assert calls == ["reset", "observe", "apply", "observe", "apply", "observe"]
    for a, b in zip(out, ref):
        np.testing.assert_array_equal(a["icp_c_deg"], b["icp_c_deg"])


SMALL_ENV = dict(width=320, height=240, num_objects=4, reconstructor="prior_bias",
                 reconstructor_kwargs={"alpha": 0.5}, gar=False)


# ------------------------------------------------------------------------------------------ determinism
def _random_dropout(depth_sensor: np.ndarray, depth_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dropped, support): the pixels where the true depth is smooth (every 4-neighbour within 5 mm; the
    model's edges are jumps over 20 mm) and well inside the sensor's range, and those of them the noise
    model read as 0. On such pixels only its random dropout acts (probability 0.002 per pixel, drawn from
    the view's generator)."""
    z = depth_true.astype(np.float64)
    pad = np.pad(z, 1, mode="edge")
    jump = np.zeros(z.shape, dtype=bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        jump |= np.abs(pad[dy:dy + z.shape[0], dx:dx + z.shape[1]] - z) > 0.005
    support = (z > 0.3) & (z < 5.0) & ~jump
    return support & (depth_sensor == 0), support


def _overlap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    """Fraction of the random dropouts on the pixels both views support that fall on the same pixel."""
    both = a[1] & b[1]
    da, db = a[0] & both, b[0] & both
    assert da.sum() > 40 and db.sum() > 40  # enough dropouts for the fraction to mean something
    return (da & db).sum() / min(da.sum(), db.sum())


@pytest.mark.slow
def test_sensor_noise_is_a_function_of_episode_and_view():
    """The noise a view gets depends on (episode seed, view) only: the same view again in the episode, or
    first after a new reset on the seed, gets the same depth bit for bit, whatever came before it; another
    view or another episode gets independent noise. Independent dropout draws share a pixel with
    probability 0.002 (a generator not keyed by the view or the episode repeats them: overlap ~1)."""
    a, b = axis_action("roll", 10.0), axis_action("pitch", -10.0)
    kw = dict(num_objects=4, reconstructor="oracle", gar=False)
    noisy, true = make_env(depth="sensor", **kw), make_env(depth="gt", **kw)
    try:
        obs0, _ = noisy.reset(seed=5)
        d_a = noisy.step(a)[0]["depth"]
        d_b = noisy.step(b)[0]["depth"]
        np.testing.assert_array_equal(noisy.step(a)[0]["depth"], d_a)  # the same view again
        noisy.reset(seed=5)
        np.testing.assert_array_equal(noisy.step(b)[0]["depth"], d_b)  # first after a reset
        t0, _ = true.reset(seed=5)
        t_a = true.step(a)[0]["depth"]
        assert not np.array_equal(d_a, t_a)
        drop_ref, drop_a = _random_dropout(obs0["depth"], t0["depth"]), _random_dropout(d_a, t_a)
        assert _overlap(drop_ref, drop_a) < 0.05  # another view: fresh noise
        other, _ = noisy.reset(seed=6)
        t_other, _ = true.reset(seed=6)
        assert _overlap(drop_ref, _random_dropout(other["depth"], t_other["depth"])) < 0.05  # another episode
    finally:
        noisy.close()
        true.close()


# ---------------------------------------------------------------------------------------- vector envs
@pytest.mark.slow
def test_make_vec_async_resets_steps_and_stacks_infos():
    # "spawn": this test process has rendered with EGL already (other tests); forking a process that has
    # rendered can hang the child's first render, so the workers start fresh.
    envs = gym.make_vec(rotenv.ENV_ID, num_envs=2, vectorization_mode="async",
                        vector_kwargs={"context": "spawn"}, **SMALL_ENV)
    try:
        obs, infos = envs.reset(seed=[11, 12])
        assert obs["rgb"].shape == (2, 240, 320, 3) and obs["depth"].shape == (2, 240, 320)
        action = np.zeros((2, 3), dtype=np.float32)
        action[0, 0] = np.radians(10.0)
        action[1, 1] = np.radians(-10.0)
        obs, reward, term, trunc, infos = envs.step(action)
        n_slots = 4  # num_objects=4: the scene's max objects
        assert reward.shape == (2,) and np.isfinite(reward).all()
        assert infos["object_names"].shape == (2, n_slots) and infos["object_names"].dtype == object
        assert all(isinstance(n, str) and n for n in infos["object_names"].ravel())
        assert infos["valid"].shape == (2, n_slots) and infos["valid"].dtype == bool
        assert infos["icp_c_deg"].shape == (2, n_slots) and infos["pen_rate"].shape == (2,)
        assert infos["layout_R"].shape == (2, n_slots, 3, 3)
        assert infos["errors"].shape == (2,) and all(len(e) == n_slots for e in infos["errors"])
        np.testing.assert_allclose(infos["camera_rotation_rad"][0], [np.radians(10.0), 0, 0], atol=1e-6)
        # the prior_bias reconstructor's rotation error is alpha * angle on every valid object, both envs; the
        # angle is the float32 action's (measured error <= 2.1e-14 deg; alpha 0.485 would be 0.15 deg off)
        for k in range(2):
            v = infos["valid"][k]
            assert v.any()
            theta_deg = np.degrees(np.abs(action[k].astype(np.float64)).max())
            np.testing.assert_allclose(infos["rot_err_deg"][k][v], 0.5 * theta_deg, rtol=0, atol=1e-12)
    finally:
        envs.close()
