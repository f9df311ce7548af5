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


def test_busy_processes_run_inside_the_block_and_are_gone_after():
    """The busy-machine benchmark's load: n live processes that each keep a core busy, all killed on exit,
    also when the block raises."""
    from rotenv.agents.bench_busy import busy_processes

    with busy_processes(2, settle_s=0.0) as procs:
        assert procs.running() == 2
        started = list(procs._procs)
    assert all(p.poll() is not None for p in started) and procs.running() == 0
    with pytest.raises(RuntimeError, match="boom"):
        with busy_processes(1, settle_s=0.0) as procs:
            kept = procs._procs[0]
            raise RuntimeError("boom")
    assert kept.poll() is not None


def test_busy_benchmark_checks_its_counts_before_work():
    from rotenv.agents.bench import run_step_benchmark
    from rotenv.agents.bench_busy import run_busy_benchmark

    with pytest.raises(InvalidConfigError, match=r"runs must be an integer >= 1.*got 0"):
        run_busy_benchmark(None, np.zeros((1, 3)), runs=0)
    with pytest.raises(InvalidConfigError, match=r"busy_runs must be an integer >= 1.*got True"):
        run_step_benchmark(busy_runs=True)


def test_gar_per_object_leaves_out_views_where_gar_refined_nothing():
    """GAR's cost per object divides by the objects GAR ran on; a view where it ran on none says nothing of its
    cost and is left out of the median (it is not a 0 ms view), in the idle/busy and the per-view-set figures."""
    from types import SimpleNamespace

    from rotenv.agents.bench_busy import gar_ms_per_object, median_or_nan

    def view(*ok):
        return SimpleNamespace(last_view=SimpleNamespace(objects=[SimpleNamespace(ok=o) for o in ok]))

    timings = [(view(True, True, False), 8.0), (view(False, False), 0.0), (view(True), 5.0), (view(), 0.0)]
    per = [gar_ms_per_object(env, {"timings_ms": {"gar": ms}}) for env, ms in timings]
    assert per == [4.0, None, 5.0, None]
    assert median_or_nan(per) == 4.5 and np.isnan(median_or_nan([None, None]))
