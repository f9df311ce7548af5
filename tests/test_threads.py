"""rotenv.threads: per-object work on one thread while rotenv runs, the user's pools restored after, learned
models' forward passes on a pool of their own; a step's info does not depend on the process's thread count."""
import json
import os
import subprocess
import sys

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
    import gymnasium as gym
    import pykdtree.kdtree  # noqa: F401  (its OpenMP runtime loaded before the pools are read)
    import torch

    from rotenv.pipeline import gar

    torch.set_num_threads(2)
    env = gym.make("rotenv/FrankaWristRotation-v0", width=160, height=120).unwrapped
    query, seen = _pools_during(gar._NearestNeighbours.query)
    monkeypatch.setattr(gar._NearestNeighbours, "query", query)
    with threads.pool(2):
        before = threads.pool_sizes()
        env.reset(seed=0)
        env.step(np.radians([10.0, 0.0, 0.0]))
        after = threads.pool_sizes()
    env.close()
    assert seen, "GAR ran no nearest-neighbour query"
    assert {"openmp", "blas", "torch"} <= set(seen[0])
    assert max(max(s.values()) for s in seen) == 1, seen[:3]
    assert before == after and before["openmp"] == before["torch"] == 2, (before, after)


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


def test_pool_none_is_the_cores_this_process_may_use():
    with threads.pool(None):
        import torch
        assert torch.get_num_threads() == threads.available_cores()


_STEP = """
import json, sys, numpy as np, gymnasium as gym, rotenv
env = gym.make("rotenv/FrankaWristRotation-v0", width=160, height=120, depth="sensor", pose_stage="icp",
               gravity="plane", mde_metrics=True)
_, info0 = env.reset(seed=3)
out = []
for a in ([10, 0, 0], [0, -15, 0], [30, 20, 20]):
    _, r, _, _, info = env.step(np.radians(a))
    out.append({k: np.asarray(v).tolist() for k, v in sorted(info.items()) if np.asarray(v).dtype.kind in "fiub"})
print(json.dumps(out))
"""


@pytest.mark.slow
def test_a_steps_info_is_bit_identical_with_one_and_two_threads(tmp_path):
    runs = []
    for n in ("1", "2"):
        env = {**os.environ, "OMP_NUM_THREADS": n, "OPENBLAS_NUM_THREADS": n, "MKL_NUM_THREADS": n}
        p = subprocess.run([sys.executable, "-c", _STEP], capture_output=True, text=True, env=env, cwd=tmp_path,
                           timeout=600)
        assert p.returncode == 0, p.stderr[-2000:]
        runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
    assert runs[0] == runs[1]
