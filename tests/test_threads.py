"""rotenv.threads: per-object work on one thread while rotenv runs, the user's pools restored after, learned
models' forward passes on a pool of their own; a step's info does not depend on the process's thread count."""
import sys

import helpers
import numpy as np
import pytest

import rotenv  # noqa: F401  (registers the env ids)
from rotenv import threads


def _pools_during(fn):
    seen = []

    def wrapped(*args, **kwargs):
        seen.append(threads.pool_sizes())
        return fn(*args, **kwargs)
    return wrapped, seen


def test_a_step_runs_its_per_object_work_on_one_thread_and_restores_the_pools(monkeypatch):
    """Inside a step, GAR's queries (pykdtree, OpenMP) and the metrics' ICP (open3d, TBB) see every pool at 1
    thread; before and after, the pools are the user's 2."""
    import gymnasium as gym
    import cv2  # noqa: F401  (loaded before the pools are read, as the env and the first step would)
    import open3d  # noqa: F401
    import pykdtree.kdtree  # noqa: F401  (its OpenMP runtime loaded before the pools are read)
    import torch

    from rotenv.metrics import layout
    from rotenv.pipeline import gar

    torch.set_num_threads(2)
    env = gym.make("rotenv/FrankaWristRotation-v0", width=160, height=120, num_objects=2).unwrapped
    query, in_gar = _pools_during(gar._NearestNeighbours.query)
    icp, in_icp = _pools_during(layout._icp)
    monkeypatch.setattr(gar._NearestNeighbours, "query", query)
    monkeypatch.setattr(layout, "_icp", icp)
    with threads.pool(2):
        before = threads.pool_sizes()
        env.reset(seed=0)
        env.step(np.radians([10.0, 0.0, 0.0]))
        after = threads.pool_sizes()
    env.close()
    assert in_gar and in_icp, "GAR ran no nearest-neighbour query or the metrics no ICP"
    for seen in (in_gar, in_icp):
        assert {"openmp", "blas", "torch", "open3d", "opencv"} <= set(seen[0]), seen[0]
        assert max(max(s.values()) for s in seen) == 1, seen[:3]
    assert before == after and set(before.values()) == {2}, (before, after)


def test_a_learned_forward_pass_gets_its_own_pool():
    import torch

    from rotenv.depth.learned import LearnedDepth
    from rotenv.observation import Observation

    depth = LearnedDepth(threads=2)
    forward, seen = _pools_during(depth.model.forward)
    depth.model.forward = forward
    rgb = np.zeros((120, 160, 3), np.uint8)
    K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])
    obs = Observation(rgb=rgb, instance=np.zeros((120, 160), np.int32), K=K, n_objects=0)
    with threads.limit():
        depth(obs, np.random.default_rng(0))
        assert torch.get_num_threads() == 1
    assert seen and seen[0]["torch"] == 2, seen


def test_pool_none_is_this_processs_share_of_the_cores(monkeypatch):
    """None: the cores this process may use, or fewer where OMP_NUM_THREADS caps it (a sweep worker)."""
    import torch

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    with threads.pool(None):
        assert torch.get_num_threads() == threads.available_cores()
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    with threads.pool(None):
        assert torch.get_num_threads() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "999")
    assert threads.share() == threads.available_cores()


def test_a_steps_info_is_bit_identical_with_one_and_two_threads(monkeypatch):
    """The same episode with every pool of the process at 1 and at 2 threads during reset and step (the env's
    one-thread cap switched off, else both runs would be on one thread): each info equal bit for bit (the
    sensor depth, ICP pose stage, plane gravity and MDE metrics add open3d's ICP, plane fit and BLAS work to
    the geometric pipeline's GAR queries). So capping the per-object work changes no number. The ICP pose
    stage keeps its own cap (rotenv.threads.limit around its registration): open3d's ICP on its thousands of
    points sums in another order on 2 threads (layout_R moved by 3e-15), as a user calling the stage outside
    an env would see too."""
    import cv2  # noqa: F401  (every pool loaded before they are set: a runtime loaded later is not capped)
    import open3d  # noqa: F401
    import pykdtree.kdtree  # noqa: F401
    import torch  # noqa: F401

    import contextlib

    from rotenv.metrics import layout
    from rotenv.pipeline import gar

    from types import SimpleNamespace

    from rotenv.envs import rotation_env

    monkeypatch.setattr(rotation_env, "threads", SimpleNamespace(limit=contextlib.nullcontext))
    runs = []
    for n in (1, 2):
        query, in_gar = _pools_during(gar._NearestNeighbours.query)
        icp, in_icp = _pools_during(layout._icp)
        with monkeypatch.context() as m, threads.pool(n):
            m.setattr(gar._NearestNeighbours, "query", query)
            m.setattr(layout, "_icp", icp)
            env = helpers.make_env(width=160, height=120, num_objects=3, depth="sensor", pose_stage="icp",
                                   gravity="plane", mde_metrics=True)
            infos = [env.reset(seed=3)[1]]
            infos += [env.step(np.radians(a))[4] for a in ([10, 0, 0], [0, -15, 10])]
            env.close()
        assert in_gar and in_icp and all(set(s.values()) == {n} for s in in_gar + in_icp), (in_gar[:1], in_icp[:1])
        runs.append(infos)
    assert any(np.any(i["valid"]) for i in runs[0][1:]), "no valid object: nothing was compared"
    for a, b in zip(*runs):
        helpers.same_info(a, b)


def test_a_missing_threadpoolctl_is_one_clear_error(monkeypatch):
    """An environment installed before rotenv needed threadpoolctl: the first step says what to install, as a
    MissingDependencyError (the CLI prints it as one line), not a bare ModuleNotFoundError."""
    from rotenv.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "threadpoolctl", None)  # import threadpoolctl raises ImportError
    monkeypatch.setattr(threads, "_controller", None)
    with pytest.raises(MissingDependencyError, match=r"pip install 'threadpoolctl>=3.1'"):
        with threads.limit():
            pass
