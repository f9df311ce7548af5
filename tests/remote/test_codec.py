"""rotenv.remote.codec: observations, point maps and generator states survive the wire bit for bit."""
from __future__ import annotations

import numpy as np

from rotenv.observation import Observation, PointMap
from rotenv.remote import codec
from rotenv.remote.wire import Message, decode, encode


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
