"""Inference time of the learned models against their targets, on reference views of held-out scenes.

Run ``python benchmarks/bench_learned.py`` (``--help`` for options). For each scene seed (small seeds: never
used in training), the env renders the reference view at 640x480; then ``depth="learned"`` is timed on the
view (RGB -> PointMap, ms per frame) and ``reconstructor="learned"`` on all its objects in one
``reconstruct_view`` call (ms per object), each the median of ``reps`` repetitions after one warm-up. Also the
raw render of the same view (the env's renderer), so the costs can be read as ratios measured in one run.
Targets (2 cores): depth <= 60 ms per frame, recon <= 10 ms per object.
"""
from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", default="0,1,2", help="comma-separated scene seeds")
    p.add_argument("--reps", type=int, default=10, help="timed repetitions per view")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's setting)")
    a = p.parse_args(argv)
    from rotenv.agents.bench import run_learned_benchmark

    run_learned_benchmark(seeds=tuple(int(s) for s in a.seeds.split(",")), reps=a.reps, threads=a.threads)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
