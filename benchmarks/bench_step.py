"""Run with ``python benchmarks/bench_step.py`` (or ``rotenv bench``)."""
from rotenv.agents.bench import run_step_benchmark

if __name__ == "__main__":
    run_step_benchmark()
