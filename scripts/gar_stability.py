"""Is GAR's answer a function of the problem? A measurement, not a test (docs/metrics.md, "GAR stability").

Runs the Franka env over a sweep (seeds x the study's axes: roll +-30, pitch and yaw +-20 deg) once per
*variant* of the GAR call and compares the per-object info terms between variants:

* ``base``: GAR as configured (the reference);
* ``f32``: every GAR input (R, t, s, C, Y, g) rounded to float32 first, as it comes back through BOP files,
  PLY and HTTP;
* ``n256``, ``n2048``: ``n_points`` 256 and 2048 instead of the configured value.

Only GAR's inputs change between variants (the renders, reconstructions and metrics are the same code on the
same seeds), so every difference in a ``gar_*`` term is GAR's. For each variant and metric it prints the max,
median and 90th percentile of ``|variant - base|`` over the object views valid in both, the max change of the
refined rotation itself (deg, call by call), the median and mean of ``gar_icp_c_deg``, the accuracy against
the simulator's truth (``gar_tilt_err_deg``; the rotation error to the truth modulo the object's declared
symmetry) and GAR's time per object.

Usage::

    python scripts/gar_stability.py [--seeds 0 1 2 3 4 5] [--reconstructors geometric oracle]
        [--gar-module path/to/gar.py] [--json out.json]

``--gar-module`` runs another implementation of ``refine_rotation`` (e.g. an older ``gar.py`` taken with
``git show REV:rotenv/pipeline/gar.py``) in place of the installed one.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import sys
import time

import numpy as np

import rotenv
import rotenv.pipeline.pipeline as pipeline_module
from rotenv import so3

METRICS = ("gar_icp_c_deg", "gar_tilt_err_deg", "gar_rot_err_deg", "gar_truth_rot_deg")
VARIANTS = ("base", "f32", "n256", "n2048")


def study_views(roll=30, pitch=20, yaw=20, step=10) -> list[tuple[float, float, float]]:
    """The study's single-axis views (deg, roll/pitch/yaw), 0 excluded (it is the reference)."""
    views = []
    for k, lim in enumerate((roll, pitch, yaw)):
        for a in np.arange(-lim, lim + 1e-9, step):
            if a != 0:
                v = [0.0, 0.0, 0.0]
                v[k] = float(a)
                views.append(tuple(v))
    return views


def f32(a):
    return np.asarray(np.asarray(a, dtype=np.float64).astype(np.float32), dtype=np.float64)


class GarCall:
    """Stands in for ``refine_rotation`` in the pipeline: applies the variant, times and records each call."""

    def __init__(self, solver, variant: str) -> None:
        self.solver, self.variant = solver, variant
        self.R_out: list[np.ndarray] = []
        self.ms: list[float] = []
        self.inputs: list[tuple] = []  # the variant's inputs of each call (R, t, s, C, Y, g, config)

    def __call__(self, R, t, s, C, Y, g, config, **kw):
        if self.variant == "f32":
            R, t, C, Y, g = f32(R), f32(t), f32(C), f32(Y), f32(g)
            s = float(np.float32(s))
        elif self.variant.startswith("n"):
            config = dataclasses.replace(config, n_points=int(self.variant[1:]))
        self.inputs.append((R, t, s, C, Y, g, config))
        t0 = time.perf_counter()
        res = self.solver(R, t, s, C, Y, g, config, **kw)
        self.ms.append(1e3 * (time.perf_counter() - t0))
        self.R_out.append(np.array(res.R))
        return res


def truth_rot_deg(R_pred: np.ndarray, R_true: np.ndarray, symmetry: str) -> float:
    """Rotation error (deg) to the truth modulo the object's declared symmetry about canonical Z."""
    if symmetry == "axial_z":
        return float(so3.vector_angle_deg(R_pred[:, 2], R_true[:, 2]))
    cands = [np.eye(3)] + ([np.diag([-1.0, -1.0, 1.0])] if symmetry == "z2" else [])
    return float(min(so3.angle_deg(R_true.T @ R_pred @ S) for S in cands))


def run_variant(reconstructor: str, seeds, views, variant: str, solver) -> tuple[dict, GarCall]:
    import gymnasium as gym

    call = GarCall(solver, variant)
    saved = pipeline_module.refine_rotation
    pipeline_module.refine_rotation = call
    rows: dict = {}
    try:
        env = gym.make(rotenv.ENV_ID, scene="tabletop", reconstructor=reconstructor,
                       max_rotation_deg=(30.0, 20.0, 20.0)).unwrapped
        try:
            for seed in seeds:
                env.reset(seed=int(seed))
                for v in views:
                    _, _, _, _, info = env.step(np.radians(np.asarray(v)))
                    truth = env.last_truth
                    objs = env.last_view.objects if env.last_view is not None else []
                    for i in range(len(objs)):
                        vals = {m: float(np.asarray(info[m])[i]) for m in METRICS if m in info}
                        o = objs[i]
                        vals["gar_truth_rot_deg"] = (truth_rot_deg(o.gar_R, truth[i].R_cam_obj, truth[i].symmetry)
                                                     if o.gar_R is not None and np.isfinite(vals["gar_icp_c_deg"])
                                                     else np.nan)
                        vals["kind"] = truth[i].symmetry
                        rows[(int(seed), v, i)] = vals
        finally:
            env.close()
    finally:
        pipeline_module.refine_rotation = saved
    return rows, call


def compare(base: dict, other: dict) -> dict:
    out = {}
    keys = [k for k in base if k in other]
    for m in METRICS:
        d = np.array([abs(other[k][m] - base[k][m]) for k in keys
                      if np.isfinite(base[k][m]) and np.isfinite(other[k][m])])
        if len(d):
            worst = keys[int(np.nanargmax([abs(other[k][m] - base[k][m]) if np.isfinite(base[k][m] - other[k][m])
                                           else -1 for k in keys]))]
            out[m] = {"n": int(len(d)), "max": float(d.max()), "median": float(np.median(d)),
                      "p90": float(np.percentile(d, 90)), "worst": [worst[0], list(worst[1]), worst[2],
                                                                     base[worst][m], other[worst][m]]}
    return out


def summarise(rows: dict) -> dict:
    out = {}
    for m in METRICS:
        x = np.array([r[m] for r in rows.values() if np.isfinite(r[m])])
        out[m] = {"n": int(len(x)), "median": float(np.median(x)) if len(x) else np.nan,
                  "mean": float(np.mean(x)) if len(x) else np.nan}
    return out


def load_solver(path: str | None):
    if path is None:
        from rotenv.pipeline.gar import refine_rotation

        return refine_rotation
    spec = importlib.util.spec_from_file_location("gar_alt", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gar_alt"] = mod
    spec.loader.exec_module(mod)
    return mod.refine_rotation


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    p.add_argument("--reconstructors", nargs="+", default=["geometric", "oracle"])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS))
    p.add_argument("--step-deg", type=float, default=10.0)
    p.add_argument("--gar-module", default=None)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    solver = load_solver(a.gar_module)
    views = study_views(step=a.step_deg)
    report = {"seeds": a.seeds, "views": views, "gar_module": a.gar_module or "installed", "reconstructors": {}}
    for rec in a.reconstructors:
        runs = {}
        for var in a.variants:
            t0 = time.perf_counter()
            runs[var] = run_variant(rec, a.seeds, views, var, solver)
            print(f"[{rec}] {var}: {len(runs[var][0])} object views, {len(runs[var][1].ms)} GAR calls, "
                  f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
        base_rows, base_call = runs["base"]
        r = {"summary": {v: summarise(runs[v][0]) for v in runs},
             "ms_per_object": {v: float(np.median(runs[v][1].ms)) for v in runs},
             "changes": {}}
        for var in runs:
            if var == "base":
                continue
            rows, call = runs[var]
            ch = compare(base_rows, rows)
            if len(call.R_out) == len(base_call.R_out):
                dR = np.array([so3.angle_deg(A.T @ B) for A, B in zip(base_call.R_out, call.R_out)])
                ch["refined_R_deg"] = {"n": int(len(dR)), "max": float(dR.max()), "median": float(np.median(dR)),
                                       "p90": float(np.percentile(dR, 90))}
            r["changes"][var] = ch
        report["reconstructors"][rec] = r
        print(format_report(rec, r))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(report, f, indent=1, default=float)
    return report


def format_report(rec: str, r: dict) -> str:
    lines = [f"## {rec}", "", "| variant | metric | n | max | median | p90 |", "|---|---|---|---|---|---|"]
    for var, ch in r["changes"].items():
        for m, d in ch.items():
            lines.append(f"| {var} | {m} | {d['n']} | {d['max']:.4f} | {d['median']:.4f} | {d['p90']:.4f} |")
    lines += ["", "| variant | ms/object | " + " | ".join(f"{m} median / mean" for m in METRICS) + " |",
              "|---|---|" + "---|" * len(METRICS)]
    for var, s in r["summary"].items():
        lines.append(f"| {var} | {r['ms_per_object'][var]:.2f} | "
                     + " | ".join(f"{s[m]['median']:.3f} / {s[m]['mean']:.3f}" for m in METRICS) + " |")
    for var, ch in r["changes"].items():
        for m in ("gar_icp_c_deg", "gar_tilt_err_deg"):
            if m in ch:
                lines.append(f"worst {var} {m}: seed, view, object, base, variant = {ch[m]['worst']}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
