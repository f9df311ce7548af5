"""Serial vs 2 workers on a default-size sweep, with a fresh worker's start-up (benchmark, not a test).

Run ``python benchmarks/bench_sweep.py [EPISODES]`` (default 2, ``rotenv sweep``'s default); ``rotenv bench``
runs the same measurement (``--sweep-episodes``).
"""
import sys

from rotenv.agents.bench import run_sweep_benchmark

if __name__ == "__main__":
    run_sweep_benchmark(episodes=int(sys.argv[1]) if len(sys.argv) > 1 else 2)
