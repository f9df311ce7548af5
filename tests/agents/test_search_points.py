"""rotenv.agents.search_points: regular grid points over the action box within a budget."""
import numpy as np

from rotenv.agents.search_points import grid_points, grid_shape


def test_grid_points_regular_and_within_budget():
    lo, hi = -np.radians([30, 20, 20]), np.radians([30, 20, 20])
    for b in (8, 24, 60):
        g = grid_points(b, lo, hi)
        assert len(g) <= b and len(g) == np.prod(grid_shape(b, lo, hi))
        assert np.all(g >= lo) and np.all(g <= hi)
    assert np.prod(grid_shape(60, lo, hi)) == 60 and np.prod(grid_shape(24, lo, hi)) == 24
