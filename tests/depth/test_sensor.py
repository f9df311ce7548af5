"""Depth source ``sensor`` (rotenv.depth.sensor): the D435-like noise model on the camera depth, with the
stated statistics (z-squared noise, quantisation, edge dropout), seeded."""
import numpy as np
import pytest

from helpers import depth_only_view
from rotenv.depth.sensor import SensorNoiseConfig, d435_sensor_depth
from rotenv.registry import DEPTH_SOURCES


K_TEST = np.array([[50.0, 0.0, 5.5], [0.0, 52.0, 4.5], [0.0, 0.0, 1.0]])


def test_sensor_source_is_the_noise_model_on_the_camera_depth():
    d = np.random.default_rng(1).uniform(0.3, 1, (30, 40)).astype(np.float32)
    obs, priv = depth_only_view(d, K_TEST)
    pm = DEPTH_SOURCES.make("sensor")(obs, np.random.default_rng(5), privileged=priv)
    np.testing.assert_array_equal(pm.depth_m, d435_sensor_depth(d, np.random.default_rng(5), SensorNoiseConfig()))
    np.testing.assert_array_equal(pm.valid, pm.depth_m > 0)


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
        DEPTH_SOURCES.make("sensor", baseline=0.05)
    with pytest.raises(ValueError, match="edge_dropout_prob"):
        DEPTH_SOURCES.make("sensor", edge_dropout_prob=2.0)
