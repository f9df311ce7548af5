"""rotenv.envs.wrappers.CompactObservation: a flat observation for rotation-search agents (docs/rl.md)."""
import itertools
import re
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import FlattenObservation, FrameStackObservation, RescaleAction

import rotenv
from rotenv.errors import RotenvInputError
from rotenv.envs.wrappers import CompactObservation

TINY = dict(width=160, height=120)
DOCS = Path(__file__).resolve().parents[2] / "docs" / "rl.md"


def _normalised(env):
    return RescaleAction(env, np.float32(-1.0), np.float32(1.0))


def _corner_and_random_actions(seed: int, n_random: int) -> list[np.ndarray]:
    """The 8 corners of the normalised box (objects leave the view there) and uniform samples."""
    corners = [np.array(c, np.float32) for c in itertools.product((-1.0, 1.0), repeat=3)]
    rng = np.random.default_rng(seed)
    return corners + [rng.uniform(-1, 1, 3).astype(np.float32) for _ in range(n_random)]


def test_reset_vector_is_the_reference_view_with_fill_and_reference_validity():
    env = CompactObservation(gym.make(rotenv.ENV_ID, **TINY), fill=-1.0)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4 + 3 * env.n_slots,)
    assert env.observation_space.contains(obs)  # fill=-1 lies outside the metrics' natural [0, 1]
    p = env.split(obs)
    np.testing.assert_array_equal(p["rotation"], 0.0)
    np.testing.assert_array_equal(p["measured"], 0.0)
    np.testing.assert_array_equal(p["icp_c_deg"], -1.0)
    np.testing.assert_array_equal(p["gar_icp_c_deg"], -1.0)
    np.testing.assert_array_equal(p["valid"], info["valid"].astype(np.float32))
    assert len(env.entry_names) == obs.shape[0] and env.entry_names[3] == "measured"
    env.close()


def test_every_step_vector_is_in_space_and_matches_info_over_random_and_corner_actions():
    """Corners of the action box make objects leave the view (invalid, NaN in info): asserted, so the
    fill / validity path is exercised; every vector is compared with info computed independently."""
    keys = ("icp_c_deg", "gar_icp_c_deg", "trans_drift")
    env = _normalised(CompactObservation(gym.make(rotenv.ENV_ID, **TINY), keys=keys, fill=-1.0))
    base = env.unwrapped
    obs, _ = env.reset(seed=3)
    split = env.get_wrapper_attr("split")
    n = base.n_slots
    seen_invalid = seen_valid = 0
    for a in _corner_and_random_actions(seed=3, n_random=12):
        obs, reward, _, _, info = env.step(a)
        assert env.observation_space.contains(obs), (a, obs)
        p = split(obs)
        valid = info["valid"]
        n_objects = int(np.count_nonzero(info["object_names"] != ""))
        seen_invalid += int((~valid[:n_objects]).sum())
        seen_valid += int(valid.sum())
        # the achieved rotation over the bounds is the normalised action (camera control)
        np.testing.assert_allclose(p["rotation"], np.degrees(info["camera_rotation_rad"]) / np.array([30, 20, 20]),
                                   atol=1e-5)
        np.testing.assert_allclose(p["rotation"], a, atol=1e-5)
        assert p["measured"][0] == 1.0
        np.testing.assert_array_equal(p["valid"], valid.astype(np.float32))
        for k in keys:
            scale = 180.0 if k.endswith("_deg") else 1.0
            expected = [info[k][i] / scale if valid[i] else -1.0 for i in range(n)]
            np.testing.assert_allclose(p[k], expected, rtol=1e-6, atol=1e-7, err_msg=k)
        assert np.isnan(info["icp_c_deg"][~valid]).all()  # info keeps its NaN
    assert seen_invalid > 0 and seen_valid > 0
    env.close()


def _nan_as_sentinel(x):
    """NaN -> a sentinel, recursively, so that gymnasium's data_equivalence (np.allclose without
    equal_nan) treats NaN as equal to NaN and nothing else changes."""
    if isinstance(x, dict):
        return {k: _nan_as_sentinel(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_nan_as_sentinel(v) for v in x)
    if isinstance(x, np.ndarray) and x.dtype.kind == "f":
        return np.where(np.isnan(x), np.asarray(-123456.0, x.dtype), x)
    if isinstance(x, float) and np.isnan(x):
        return -123456.0
    return x


@pytest.mark.slow
def test_gymnasium_check_env_passes_with_nan_aware_info_comparison(monkeypatch):
    """Full action box (objects go invalid, info holds NaN); check_env's warnings (e.g. an observation
    outside its space) are failures here, except the one saying the env is wrapped."""
    import gymnasium.utils.env_checker as checker
    from gymnasium.utils.env_checker import check_env

    original = checker.data_equivalence
    monkeypatch.setattr(checker, "data_equivalence",
                        lambda a, b, exact=False: original(_nan_as_sentinel(a), _nan_as_sentinel(b), exact))
    env = _normalised(CompactObservation(gym.make(rotenv.ENV_ID, **TINY).unwrapped))
    env.action_space.seed(123)
    env.reset(seed=123)
    *_, info = env.step(np.ones(3, np.float32))
    assert np.isnan(info["icp_c_deg"]).any()  # the case the NaN-aware comparison is for
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    others = [str(w.message) for w in caught if "different from the unwrapped version" not in str(w.message)]
    assert others == []
    env.close()


@pytest.mark.slow
def test_sb3_check_env_passes_without_warnings():
    """The raw env draws SB3's "symmetric and normalized Box action space" warning and an unconventional
    (2-D) observation shape; the compact, normalised env draws none, and SB3's NaN/inf check of the
    observations (VecCheckNan) stays silent."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = _normalised(CompactObservation(gym.make(rotenv.ENV_ID, **TINY, max_episode_steps=8)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []
    env.close()


def _docs_example() -> str:
    text = DOCS.read_text()
    m = re.search(r"<!-- the block below is run by tests/(?:envs/)?test_wrappers.py -->\n```python\n(.*?)```", text, re.S)
    assert m, f"no marked python block in {DOCS}"
    return m.group(1)


@pytest.mark.slow
def test_docs_example_trains_a_small_ppo_policy(capsys):
    """docs/rl.md's SB3 example, run as written: MlpPolicy on the compact vector is small (< 100k
    parameters, > 100x fewer than MultiInputPolicy on the raw images at the same size) and learn()
    makes gradient updates."""
    pytest.importorskip("stable_baselines3")
    ns: dict = {}
    exec(compile(_docs_example(), str(DOCS), "exec"), ns)
    model = ns["model"]
    n_params = sum(p.numel() for p in model.policy.parameters())
    n_raw = sum(p.numel() for p in ns["raw"].policy.parameters())
    assert n_params == ns["n_params"] < 100_000
    assert n_raw > 100 * n_params
    assert model.num_timesteps >= 256 and model._n_updates > 0
    printed = capsys.readouterr().out
    assert "parameters: MlpPolicy on the compact observation" in printed
    # what the page says it prints is what it prints (the rewards of the three steps included)
    m = re.search(r"It prints [^\n]*:\n\n```text\n(.*?)```", DOCS.read_text(), re.S)
    assert m, f"no printed output block in {DOCS}"
    documented = [x for x in m.group(1).splitlines() if x.startswith(("parameters:", "rotation"))]
    got = [x for x in printed.splitlines() if x.startswith(("parameters:", "rotation"))]
    assert got == documented


class _StubEnv(gym.Env):
    """Only the public behaviour CompactObservation reads: ``n_slots``, a (3,) rotation action box and
    the info keys ``valid``, ``camera_rotation_rad`` and the metrics. Steps replay ``infos``."""

    n_slots = 2

    def __init__(self, infos: list[dict]) -> None:
        self.action_space = gym.spaces.Box(-0.5, 0.5, (3,), np.float32)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self._infos, self._t = infos, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return np.zeros(1, np.float32), {"valid": np.array([True, False])}

    def step(self, action):
        info = self._infos[self._t % len(self._infos)]
        self._t += 1
        return np.zeros(1, np.float32), 0.0, False, False, dict(info)


def _info(rot, icp, valid=(True, False)):
    return {"valid": np.array(valid), "camera_rotation_rad": np.array(rot, float),
            "icp_c_deg": np.array(icp, float), "gar_icp_c_deg": np.array([9.0, np.nan])}


def test_achieved_rotation_past_the_bounds_is_clipped_into_the_space():
    """rotation_mode="robot" reports the achieved rotation, which may overshoot the action bounds."""
    env = CompactObservation(_StubEnv([_info([0.6, -0.7, 0.25], [18.0, np.nan])]))
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(3, np.float32))
    assert env.observation_space.contains(obs)
    np.testing.assert_allclose(env.split(obs)["rotation"], [1.0, -1.0, 0.5])
    np.testing.assert_allclose(env.split(obs)["icp_c_deg"], [0.1, 0.0])
    # the bounds come from env.unwrapped, so a RescaleAction inside gives the same vector
    inner = CompactObservation(_normalised(_StubEnv([_info([0.6, -0.7, 0.25], [18.0, np.nan])])))
    inner.reset(seed=0)
    np.testing.assert_array_equal(inner.step(np.zeros(3, np.float32))[0], obs)
    batch = env.split(np.stack([obs, obs]))  # a vector env's batch: entries on the last axis
    np.testing.assert_allclose(batch["rotation"], [[1.0, -1.0, 0.5]] * 2)
    np.testing.assert_allclose(batch["valid"], [[1.0, 0.0]] * 2)


def test_a_finite_metric_of_an_invalid_slot_reads_fill():
    """The vector's contract rests on info["valid"], not on the env putting NaN into invalid slots."""
    env = CompactObservation(_StubEnv([_info([0, 0, 0], [36.0, 7.0])]), fill=-0.25)
    env.reset(seed=0)
    obs, *_ = env.step(np.zeros(3, np.float32))
    np.testing.assert_allclose(env.split(obs)["icp_c_deg"], [0.2, -0.25])
    np.testing.assert_allclose(env.split(obs)["gar_icp_c_deg"], [0.05, -0.25])


def test_nan_metric_of_a_valid_object_reads_fill_and_warns_once():
    """gar_* with gar=False: NaN for valid objects."""
    env = CompactObservation(_StubEnv([_info([0, 0, 0], [np.nan, np.nan])]), keys=("icp_c_deg",), fill=-0.5)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="'icp_c_deg' is not finite for valid objects") as caught:
        obs, *_ = env.step(np.zeros(3, np.float32))
        env.step(np.zeros(3, np.float32))
    assert len(caught) == 1
    np.testing.assert_array_equal(env.split(obs)["icp_c_deg"], [-0.5, -0.5])
    np.testing.assert_array_equal(env.split(obs)["valid"], [1.0, 0.0])
    assert env.observation_space.contains(obs)


def test_frame_stacked_compact_vectors_pass_sb3_check_env():
    """docs/rl.md's memory recipe: FlattenObservation(FrameStackObservation(env, 4))."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = FlattenObservation(FrameStackObservation(
        _normalised(CompactObservation(_StubEnv([_info([0.1, 0.2, -0.1], [18.0, np.nan])]))), 4))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4 * (4 + 3 * 2),)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("kwargs, fragment", [
    ({"keys": ("icp_c",)}, r"keys \['icp_c'\] are not per-object metrics; known: icp_c_deg"),
    ({"keys": ("pen_rate",)}, "not per-object metrics"),
    ({"keys": ()}, "at least one per-object metric"),
    ({"keys": ("icp_c_deg", "icp_c_deg")}, "must not repeat"),
    ({"fill": float("nan")}, "fill must be a finite number, got nan"),
    ({"deg_scale": 0.0}, "deg_scale must be a finite number > 0, got 0.0"),
    ({"scale": 2.0}, r"unknown keys \['scale'\]; allowed keys .*deg_scale"),
])
def test_bad_options_give_one_clear_line(kwargs, fragment):
    env = gym.make(rotenv.ENV_ID, **TINY)
    with pytest.raises(RotenvInputError, match=fragment) as e:
        CompactObservation(env, **kwargs)
    assert "\n" not in str(e.value)
    env.close()


def test_joint_control_is_refused_with_one_clear_line():
    env = gym.make(rotenv.ENV_ID, **TINY, control="joints")
    with pytest.raises(RotenvInputError, match=r"needs control='camera'.*\(7,\)") as e:
        CompactObservation(env)
    assert "\n" not in str(e.value)
    env.close()


def test_a_metric_the_env_does_not_compute_is_named_at_the_first_step():
    """sc_niod is an MDE metric: with depth="gt" (mde_metrics off) it is not in info."""
    env = CompactObservation(gym.make(rotenv.ENV_ID, **TINY), keys=("sc_niod",))
    env.reset(seed=0)
    fragment = r"'sc_niod' is not in this env's step info.*mde_metrics.*icp_c_deg"
    with pytest.raises(RotenvInputError, match=fragment) as e:
        env.step(np.zeros(3, np.float32))
    assert "\n" not in str(e.value)
    env.close()
