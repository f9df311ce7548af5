"""Direct tests of the bring-your-own-model modules the suite otherwise reaches only through the registry,
the HTTP server or the CLI: the wire codec (rotenv.remote.codec), the depth adapters' shared helpers
(rotenv.depth.adapter), their option classes (rotenv.depth.hf, rotenv.depth.moge) and the CLI
parsers of serve / export / score (rotenv.cli.byo)."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from rotenv.cli import byo as cli_byo
from rotenv.errors import InvalidConfigError
from rotenv.remote.wire import Message, decode, encode
from rotenv.depth import adapter as depth_base, hf as hf_depth, moge
from rotenv.observation import Observation, PointMap, Privileged
from rotenv.remote import codec


def _observation(h: int = 6, w: int = 8) -> Observation:
    rng = np.random.default_rng(0)
    K = np.array([[50.0, 0.0, (w - 1) / 2], [0.0, 52.0, (h - 1) / 2], [0.0, 0.0, 1.0]])
    inst = np.zeros((h, w), np.int32)
    inst[1:4, 2:5] = 1
    inst[4:6, 5:8] = 2
    return Observation(rgb=rng.integers(0, 255, (h, w, 3), dtype=np.uint8), instance=inst, K=K, n_objects=2,
                       depth_m=rng.uniform(0.4, 0.9, (h, w)).astype(np.float32))


def test_observation_survives_the_wire_bit_for_bit() -> None:
    obs = _observation()
    pm = PointMap.from_depth(obs.depth_m, obs.K)
    for o in (obs, obs.with_point_map(pm)):
        msg = Message()
        codec.put_observation(msg, o)
        back = codec.get_observation(decode(encode(msg)))
        assert back.n_objects == o.n_objects
        for name in ("rgb", "instance", "K"):
            a, b = getattr(o, name), getattr(back, name)
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        if o.point_map is None:
            assert np.array_equal(back.depth_m, o.depth_m) and back.point_map is None
        else:
            assert np.array_equal(back.point_map.points_cam, pm.points_cam)
            assert np.array_equal(back.point_map.valid, pm.valid) and back.point_map.is_metric


def test_point_map_and_rng_state_round_trip() -> None:
    obs = _observation()
    pm = PointMap.from_depth(obs.depth_m, obs.K)
    msg = Message()
    codec.put_point_map(msg, pm)
    back = codec.get_point_map(decode(encode(msg)), obs.instance.shape)
    assert np.array_equal(back.points_cam, pm.points_cam) and np.array_equal(back.K_used, pm.K_used)
    rng = np.random.default_rng(123)
    rng.normal(size=5)
    twin = codec.rng_from_state(codec.rng_state(rng))
    assert np.array_equal(rng.normal(size=7), twin.normal(size=7))  # the same draws follow


def test_resolve_align_follows_the_prediction_kind() -> None:
    assert depth_base.resolve_align("auto", "metric_depth") == "none"
    assert depth_base.resolve_align("auto", "relative_depth") == "scale_shift"
    assert depth_base.resolve_align("auto", "relative_depth", relative_default="scale") == "scale"
    assert depth_base.resolve_align("auto", "relative_disparity") == "disparity_affine"
    assert depth_base.resolve_align("scale", "metric_depth") == "scale"  # an explicit mode wins
    with pytest.raises(Exception, match="bogus"):
        depth_base.resolve_align("bogus", "metric_depth")


def test_true_depth_is_refused_without_ground_truth() -> None:
    with pytest.raises(ValueError, match="align='none'"):
        depth_base.true_depth(None, "depth='hf'", "aligns its prediction to", "use align='none'")
    with pytest.raises(InvalidConfigError, match="not a torch device"):
        depth_base.torch_device("not-a-device", "depth='hf'")


def test_adapter_options_are_checked_when_built() -> None:
    assert hf_depth.HFDepthConfig().align == "auto" and moge.MoGeConfig().device == "cpu"
    for cls in (hf_depth.HFDepthConfig, moge.MoGeConfig):
        with pytest.raises((InvalidConfigError, ValueError)):
            cls(align="sideways")


def test_byo_subcommands_parse() -> None:
    p = argparse.ArgumentParser(prog="rotenv")
    sub = p.add_subparsers(dest="command", required=True)
    cli_byo.add_parsers(sub)
    a = p.parse_args(["serve", "reconstructor", "oracle", "--port", "0"])
    assert a.command == "serve" and callable(a.func)
    a = p.parse_args(["export", "out_dir", "--format", "bop"])
    assert a.command == "export" and callable(a.func)
    a = p.parse_args(["score", "results.csv", "--views", "views_dir"])
    assert a.command == "score" and callable(a.func)


# ------------------------------------------------------------------------------------------- rotenv.evaluation.view_pair
def test_view_rng_is_a_function_of_episode_and_action_bits() -> None:
    from rotenv.envs import rotation_env as view_pair, source as view_source
    from rotenv.evaluation import evaluator

    a = np.radians([5.0, 0.0, -2.0])
    assert np.array_equal(view_pair.view_rng(7, a).normal(size=4), view_pair.view_rng(7, a.copy()).normal(size=4))
    # -0.0 and +0.0 are the same view; another action or episode draws other noise
    assert np.array_equal(view_pair.view_rng(7, np.array([-0.0, 0.0, 0.0])).normal(size=3),
                          view_pair.view_rng(7, np.zeros(3)).normal(size=3))
    assert not np.array_equal(view_pair.view_rng(7, a).normal(size=4), view_pair.view_rng(8, a).normal(size=4))


def test_reward_is_the_mean_over_valid_finite_objects() -> None:
    from rotenv.envs import rotation_env as view_pair, source as view_source
    from rotenv.evaluation import evaluator

    info = {"icp_c_deg": np.array([1.0, 3.0, 100.0, np.nan]), "valid": np.array([True, True, False, True])}
    assert evaluator.reward_from_info(info) == 2.0  # (1 + 3) / 2: the invalid 100 and the NaN are left out
    assert evaluator.reward_from_info({"icp_c_deg": np.array([5.0]), "valid": np.array([False])}) == 0.0


def test_rotation_action_bounds_name_what_was_given() -> None:
    from rotenv.envs import rotation_env as view_pair, source as view_source
    from rotenv.evaluation import evaluator
    from rotenv.errors import InvalidActionError

    lim = np.radians([30.0, 20.0, 20.0])
    assert np.array_equal(view_source.check_rotation_action([0.1, -0.2, 0.3], lim), np.array([0.1, -0.2, 0.3]))
    with pytest.raises(InvalidActionError, match=r"outside the bounds.*max_rotation_deg"):
        view_source.check_rotation_action(np.radians([0.0, 25.0, 0.0]), lim)
