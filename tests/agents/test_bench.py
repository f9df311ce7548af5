"""rotenv.agents.bench: the benchmark's view sets and its own check of the step count."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv.errors import InvalidConfigError


def test_bench_views_cover_the_bounds_in_5_degree_steps():
    """'sweep': every single-axis view at multiples of 5 deg inside the bounds (0 excluded), thinned evenly to
    ``steps``; 'all-visible': seeded small rotations within +-5 deg on each axis."""
    from rotenv.agents import bench

    views = np.degrees(bench.bench_views("sweep", 1000, (30.0, 20.0, 20.0), seed=0))
    assert len(views) == 12 + 8 + 8  # roll +-30, pitch and yaw +-20, in 5 deg steps without 0
    assert np.all(np.count_nonzero(np.abs(views) > 1e-9, axis=1) == 1)
    np.testing.assert_allclose(views, np.round(views / 5.0) * 5.0, atol=1e-9)
    assert np.all(np.abs(views) <= np.array([30.0, 20.0, 20.0]) + 1e-9)
    assert len({tuple(v) for v in views.round(6)}) == len(views)
    few = np.degrees(bench.bench_views("sweep", 4, (30.0, 20.0, 20.0), seed=0))
    assert len(few) == 4 and {tuple(v) for v in few.round(6)} <= {tuple(v) for v in views.round(6)}
    small = np.degrees(bench.bench_views("all-visible", 50, (30.0, 20.0, 20.0), seed=3))
    assert small.shape == (50, 3) and np.all(np.abs(small) <= 5.0)
    np.testing.assert_array_equal(small, np.degrees(bench.bench_views("all-visible", 50, (30.0, 20.0, 20.0), seed=3)))
    with pytest.raises(ValueError, match="unknown view set 'nope'"):
        bench.bench_views("nope", 3, (30.0, 20.0, 20.0), seed=0)


def test_bench_steps_checked_by_the_library():
    from rotenv.agents.bench import run_step_benchmark

    with pytest.raises(InvalidConfigError, match=r"steps must be an integer >= 1.*got 0"):
        run_step_benchmark(steps=0)
