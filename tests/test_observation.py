"""rotenv.observation: an Observation's object points come from its point map; a PointMap's valid mask
is a bool array."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv.observation import Observation, PointMap


def test_observation_needs_its_point_map_for_object_points():
    obs = Observation(rgb=np.zeros((4, 4, 3), np.uint8), instance=np.ones((4, 4), np.int32), K=np.eye(3),
                      n_objects=1, depth_m=np.ones((4, 4), np.float32))
    with pytest.raises(ValueError, match="no point map"):
        obs.object_points(0)
    pm = PointMap.from_depth(obs.depth_m, np.eye(3))
    assert obs.with_point_map(pm).object_points(0).shape == (16, 3)
    with pytest.raises(ValueError, match="bool valid mask"):
        PointMap(np.zeros((4, 4, 3), np.float32), np.ones((4, 4)), np.eye(3))
