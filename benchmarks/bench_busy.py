"""The step idle and beside as many busy processes as cores, with rotenv's thread policy and, for comparison
only, without it; alternating, back to back, in one process (benchmark, not a test).

Run ``python benchmarks/bench_busy.py [RUNS]`` (default 3 runs of each); ``rotenv bench`` runs the policy's half
(``--busy-runs``). "Without" replaces :func:`rotenv.threads.limit` by a no-op, so every pool keeps its own size
(the machine's cores) inside the step, as before the policy. 640x480, 5 objects, geometric + GAR, the bench's
all-visible views.
"""
import contextlib
import sys

import gymnasium as gym
import numpy as np

import rotenv
from rotenv import threads
from rotenv.agents.bench import bench_views
from rotenv.agents.bench_busy import format_busy_benchmark, run_busy_benchmark


def main(runs: int = 3, steps: int = 8) -> dict:
    env = gym.make(rotenv.ENV_ID, num_objects=5, reconstructor="geometric", gar=True, record_timings=True).unwrapped
    env.reset(seed=0)
    actions = bench_views("all-visible", steps, np.degrees(env.max_rotation_rad), seed=0)
    for a in actions[:3]:
        env.step(a)  # warm-up
    policy_limit, out = threads.limit, {"on": [], "off": []}
    try:
        for _ in range(runs):
            for mode in ("on", "off"):
                threads.limit = policy_limit if mode == "on" else contextlib.nullcontext
                try:
                    out[mode].append(run_busy_benchmark(env, actions, runs=1, verbose=False))
                finally:
                    threads.limit = policy_limit
    finally:
        env.close()
    for mode, rs in out.items():
        print(f"thread policy {mode}:")
        for k, r in enumerate(rs):
            print(format_busy_benchmark(r).splitlines()[1].replace("run 1", f"run {k + 1}"))
    return out


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
