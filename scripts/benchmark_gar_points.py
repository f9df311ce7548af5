"""Does GAR's sample size change a card's conclusion? The headline with GAR at ``n_points`` 512 (the default) and
2048 on the first scenes of rotenv-bench/1 (quick), each with its interval, and their paired difference.

    python scripts/benchmark_gar_points.py --scenes 3 --reconstructor geometric --out runs/gar_points

Each setting is a benchmark sweep (resumable) in ``OUT/n<points>/``; the result goes to ``OUT/result.json`` and
is printed.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path


def run(scenes: int, reconstructor: str, out: Path, points=(512, 2048), workers: int = 1) -> dict:
    from rotenv.agents.benchmark_card import card_figures, per_scene_series
    from rotenv.agents.benchmark_pose import pose_error_columns
    from rotenv.agents.benchmark_protocol import BenchProtocol
    from rotenv.agents.sweep import run_sweep
    from rotenv.io.records import load_records
    from rotenv.reporting.intervals import paired_difference

    p = BenchProtocol.make(quick=True)
    p = replace(p, seeds=p.seeds[:scenes])
    res: dict = {"protocol": p.name, "scenes": list(p.seeds), "reconstructor": reconstructor, "n_points": {}}
    series = {}
    for n in points:
        cfg = p.sweep_config({"reconstructor": reconstructor, "gar_kwargs": {"n_points": n}}, workers=workers)
        t0 = time.perf_counter()
        paths = run_sweep(cfg, out / f"n{n}", progress=False, object_columns=pose_error_columns)
        fig = card_figures(load_records(paths["records_parquet"]), float(p.width))
        card = {"per_scene": fig["per_scene"]}
        series[n] = per_scene_series(card, "gar_icp_c_deg")
        res["n_points"][str(n)] = {"gar_icp_c_deg": fig["headline"]["gar_icp_c_deg"],
                                   "step_ms_median": fig["time"]["step_ms_median"],
                                   "wall_s_this_run": time.perf_counter() - t0}
    a, b = points
    res["difference"] = paired_difference(series[a], series[b]).to_dict()
    ha, hb = (res["n_points"][str(n)]["gar_icp_c_deg"] for n in points)
    res["agree_within_interval"] = bool(ha["low"] <= hb["estimate"] <= ha["high"]
                                        and hb["low"] <= ha["estimate"] <= hb["high"])
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--reconstructor", default="geometric")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="runs/gar_points")
    a = ap.parse_args(argv)
    out = Path(a.out)
    res = run(a.scenes, a.reconstructor, out, workers=a.workers)
    out.mkdir(parents=True, exist_ok=True)
    (out / "result.json").write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
