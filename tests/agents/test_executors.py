"""rotenv.agents.executors: Ray missing is a clear error before anything is written, and pool workers start
with their share of the cores."""
import os
import sys
from pathlib import Path

import pytest

from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.errors import InvalidConfigError


SMALL_ENV = dict(width=320, height=240, num_objects=4, reconstructor="prior_bias",
                 reconstructor_kwargs={"alpha": 0.5}, gar=False)


def test_ray_missing_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    cfg = SweepConfig(axes=("roll",), step_deg=30.0, episodes=1, env_kwargs=SMALL_ENV, executor="ray")
    with pytest.raises(InvalidConfigError, match=r"pip install 'rotenv\[ray\]'"):
        run_sweep(cfg, tmp_path / "r", progress=False)
    assert not (tmp_path / "r").exists()  # checked before the output folder is made


def _report_worker_threads(task, emit) -> None:
    """Run in a pool worker: the environment the process started with (/proc/self/environ, before any
    import) and open3d's thread cap."""
    import open3d

    start_env = dict(kv.split("=", 1) for kv in Path("/proc/self/environ").read_text().split("\0") if "=" in kv)
    emit({k: start_env.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "LP_NUM_THREADS")}
         | {"open3d_max_threads": open3d.utility.get_max_threads(), "pid": os.getpid()})


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs Linux /proc")
def test_pool_workers_start_with_their_share_of_the_cores(monkeypatch):
    """2 workers: each starts with every thread pool capped at cores // 2 (so numpy's BLAS, which reads its
    cap when numpy is imported, gets it too), open3d's own cap included; the parent's environment is left
    as it was."""
    from rotenv.agents import executors

    for k in executors.THREAD_VARS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setattr(executors, "available_cores", lambda: 4)
    got = []
    executors.run_tasks(_report_worker_threads, [0, 1], lambda task, item: got.append(item),
                        executor="process", workers=2)
    assert len(got) == 2 and got[0]["pid"] != os.getpid()
    for item in got:
        assert (item["OPENBLAS_NUM_THREADS"], item["OMP_NUM_THREADS"], item["LP_NUM_THREADS"]) == ("2", "2", "2")
        assert item["open3d_max_threads"] == 2
    assert not any(k in os.environ for k in executors.THREAD_VARS)
