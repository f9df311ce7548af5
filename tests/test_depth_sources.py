"""Depth sources: ground truth passes through; the D435-like model has the stated statistics."""
import numpy as np
import pytest

from rotenv.depth import make_depth_source
from rotenv.depth.sensor import SensorNoiseConfig, d435_sensor_depth


def test_gt_is_identity_copy():
    d = np.random.default_rng(0).uniform(0.3, 1, (10, 12)).astype(np.float32)
    out = make_depth_source("gt")(d, np.eye(3), np.random.default_rng(0))
    np.testing.assert_array_equal(out, d)
    assert not np.shares_memory(out, d)


def test_sensor_noise_std_follows_z_squared_model():
    cfg = SensorNoiseConfig(edge_dropout_prob=0.0, random_dropout_prob=0.0, depth_unit_m=1e-6)
    rng = np.random.default_rng(0)
    for z in (0.5, 1.0, 2.0):
        d = np.full((200, 200), z, dtype=np.float32)
        out = d435_sensor_depth(d, rng, cfg)
        expected = z**2 * 0.08 / (383.0 * 0.05)
        assert out.std() == pytest.approx(expected, rel=0.05)
        assert abs(out.mean() - z) < 4 * expected / 200


def test_sensor_quantises_drops_edges_and_is_seeded():
    d = np.full((60, 80), 0.6, dtype=np.float32)
    d[:, 40:] = 0.9  # a depth edge at column 40
    d[:5, :5] = 0.0  # no return
    cfg = SensorNoiseConfig(edge_dropout_prob=1.0, random_dropout_prob=0.0)
    a = d435_sensor_depth(d, np.random.default_rng(3), cfg)
    b = d435_sensor_depth(d, np.random.default_rng(3), cfg)
    np.testing.assert_array_equal(a, b)
    assert (a[:, 39:41] == 0).all()  # both sides of the edge dropped
    assert (a[:5, :5] == 0).all()
    q = a[a > 0] / 0.001
    np.testing.assert_allclose(q, np.round(q), atol=1e-3)


def test_sensor_rejects_bad_kwargs_with_the_allowed_list():
    with pytest.raises(ValueError, match="baseline_m"):
        make_depth_source("sensor", baseline=0.05)
    with pytest.raises(ValueError, match="edge_dropout_prob"):
        make_depth_source("sensor", edge_dropout_prob=2.0)
