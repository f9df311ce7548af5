"""Depth source ``gt`` (rotenv.depth.truth): the true depth back-projected with the camera's intrinsics;
``gt`` and ``sensor`` declare that they read the true depth."""
from dataclasses import replace

import numpy as np
import pytest

from helpers import depth_only_view
from rotenv.observation import PointMap, uses_privileged
from rotenv.registry import DEPTH_SOURCES


K_TEST = np.array([[50.0, 0.0, 5.5], [0.0, 52.0, 4.5], [0.0, 0.0, 1.0]])


def test_gt_source_back_projects_the_camera_depth_with_its_intrinsics():
    d = np.random.default_rng(0).uniform(0.3, 1, (10, 12)).astype(np.float32)
    d[2, 3] = 0.0  # no reading
    obs, priv = depth_only_view(d, K_TEST)
    pm = DEPTH_SOURCES.make("gt")(obs, np.random.default_rng(0), privileged=priv)
    assert isinstance(pm, PointMap) and pm.is_metric
    np.testing.assert_array_equal(pm.K_used, K_TEST)
    np.testing.assert_array_equal(pm.depth_m, d)
    assert not np.shares_memory(pm.points_cam, d)
    assert pm.valid.sum() == d.size - 1 and not pm.valid[2, 3]
    v, u = 7, 9  # an independent pinhole back-projection of one pixel
    expected = d[v, u] * np.array([(u - 5.5) / 50.0, (v - 4.5) / 52.0, 1.0])
    np.testing.assert_allclose(pm.points_cam[v, u], expected, rtol=1e-6)


def test_gt_and_sensor_declare_that_they_read_the_true_depth():
    obs, priv = depth_only_view(np.ones((4, 4), np.float32), K_TEST)
    for name in ("gt", "sensor"):
        src = DEPTH_SOURCES.make(name)
        assert uses_privileged(src)
        with pytest.raises(ValueError, match="true depth"):
            src(obs, np.random.default_rng(0), privileged=replace(priv, depth_gt_m=None))
