"""The study's tables from pooled sweep records, one DataFrame each.

Pooling follows the paper: medians over valid (object, rotated view) pairs of all three axes for the layout
errors, the mean over rotated views for PenRate and the scene-level MDE deltas; the reference view (angle 0)
is left out. Every pipeline gives two rows, without and with GAR (its ``gar_*`` columns), as in Table II.

* Table I (MDE): SC-nIoD median per axis, scene AbsRel and normal-angle error deltas (rotated - reference,
  means per axis), per depth source.
* Table II (layout/physics): ICP-C, translation drift, scale drift (medians), PenRate delta (mean).
* Table III (propagation): per axis and channel, Pearson r and Spearman rho (with p-value stars) between
  the MDE-side (Sim(3) of the object point clouds) and layout-side (relative layout transform) channels.
* PDE-style triple per axis on the upright-axis error against ground truth (``tilt_err_deg``): mean error
  over the sweep, instability (standard deviation over the sweep) and inconsistency with the base view
  (mean |e(theta) - e(0)|), averaged over objects.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rotenv.camera import AXES
from rotenv.reporting.grouping import (has_values, pipeline_groups, pipeline_label, rotated_views, scene_rows,
                                       stage_label, sweep_axes)

AXIS_LETTER = {"roll": "r", "pitch": "p", "yaw": "y"}
#: the columns of each table, also when it has no rows (its CSV is then the header alone)
LAYOUT_COLUMNS = ("stage", "pipeline", "rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift",
                  "pen_rate_delta", "valid_pairs", "all_pairs")
PER_AXIS_COLUMNS = ("pipeline", "axis", "icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "valid_pairs")
MDE_COLUMNS = ("depth",) + tuple(f"{m}_{AXIS_LETTER[a]}" for m in ("sc_niod", "abs_rel_delta", "normal_err_delta_deg")
                                 for a in AXES)
PDE_COLUMNS = ("pipeline", "axis", "mean_err_deg", "instability_deg", "inconsistency_deg", "series")
PROPAGATION_COLUMNS = ("pipeline", "axis", "channel", "pearson_r", "pearson_p", "spearman_rho", "spearman_p", "n",
                       "stars", "spearman_stars")


def layout_table(df: pd.DataFrame) -> pd.DataFrame:
    """Table II: one row per pipeline and GAR variant, with the number of valid pairs."""
    rows = []
    rot = rotated_views(df)
    for meta, g in pipeline_groups(rot):
        v = g[g["valid"]]
        scene = scene_rows(g)
        variants = [(False, "")] + ([(True, "gar_")] if has_values(v, "gar_icp_c_deg") else [])
        for with_gar, p in variants:
            rows.append({
                "stage": stage_label(meta),
                "pipeline": pipeline_label(meta, with_gar),
                "rot_icp_c_deg": v[f"{p}icp_c_deg"].median(),
                "rot_err_deg": v[f"{p}rot_err_deg"].median(),
                "trans_drift": v[f"{p}trans_drift"].median(),
                "scale_drift": v[f"{p}scale_drift"].median(),
                "pen_rate_delta": scene[f"{p}pen_rate_delta"].mean(),
                "valid_pairs": int(len(v)),
                "all_pairs": int(len(g)),
            })
    out = pd.DataFrame(rows, columns=list(LAYOUT_COLUMNS))
    return out.sort_values(["stage", "pipeline"], kind="stable").reset_index(drop=True) if len(out) else out


def per_axis_table(df: pd.DataFrame) -> pd.DataFrame:
    """Medians per axis of the layout errors (valid rotated pairs), per pipeline."""
    rows = []
    for meta, g in pipeline_groups(rotated_views(df)):
        v = g[g["valid"]]
        for axis in sweep_axes(v):
            a = v[v["axis"] == axis]
            row = {"pipeline": pipeline_label(meta, False), "axis": axis, "icp_c_deg": a["icp_c_deg"].median()}
            if has_values(a, "gar_icp_c_deg"):
                row["gar_icp_c_deg"] = a["gar_icp_c_deg"].median()
            row.update(rot_err_deg=a["rot_err_deg"].median(), trans_drift=a["trans_drift"].median(),
                       scale_drift=a["scale_drift"].median(), valid_pairs=int(len(a)))
            rows.append(row)
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=list(PER_AXIS_COLUMNS))


def mde_table(df: pd.DataFrame) -> pd.DataFrame:
    """Table I: per depth source, SC-nIoD median per axis and scene AbsRel / NormErr delta means per axis."""
    if not has_values(df, "sc_niod"):
        return pd.DataFrame(columns=list(MDE_COLUMNS))
    rows = []
    rot = rotated_views(df)
    for depth, g in rot.groupby("depth", sort=True):
        row = {"depth": pipeline_label({"depth": depth, "reconstructor": ""}, False).rstrip("-")}
        v = g[g["valid"]]
        scene = scene_rows(g)
        for axis in AXES:
            row[f"sc_niod_{AXIS_LETTER[axis]}"] = v.loc[v["axis"] == axis, "sc_niod"].median()
        for axis in AXES:
            row[f"abs_rel_delta_{AXIS_LETTER[axis]}"] = scene.loc[scene["axis"] == axis, "abs_rel_delta"].mean() \
                if "abs_rel_delta" in scene else np.nan
        for axis in AXES:
            row[f"normal_err_delta_deg_{AXIS_LETTER[axis]}"] = \
                scene.loc[scene["axis"] == axis, "normal_err_delta_deg"].mean() if "normal_err_delta_deg" in scene else np.nan
        rows.append(row)
    return pd.DataFrame(rows, columns=list(MDE_COLUMNS))


def pde_table(df: pd.DataFrame, col: str = "tilt_err_deg") -> pd.DataFrame:
    """Per pipeline, GAR variant and axis: (mean error, instability, inconsistency) of ``col`` over sweeps.

    Per (scene, seed, episode, object, axis) series e(theta) over the sweep's valid views (episodes count from 0
    in every scene and object names repeat, so a series is keyed by all of them): mean error = mean e;
    instability = std e; inconsistency = mean |e(theta) - e(0)| over rotated views. Averaged over series."""
    if not has_values(df, col):
        return pd.DataFrame(columns=list(PDE_COLUMNS))
    rows = []
    series_keys = [k for k in ("run", "scene", "seed", "episode", "object") if k in df]
    for meta, g in pipeline_groups(df):
        variants = [(False, col)] + ([(True, f"gar_{col}")] if has_values(g, f"gar_{col}") else [])
        for with_gar, c in variants:
            for axis in sweep_axes(g):
                trip = []
                for _, s in g[(g["axis"] == axis) & g["valid"]].groupby(series_keys):
                    base = s.loc[s["angle_deg"] == 0, c]
                    e = s[c].dropna()
                    if len(e) < 2 or base.empty or not np.isfinite(base.iloc[0]):
                        continue
                    rotv = s.loc[s["angle_deg"] != 0, c].dropna()
                    trip.append((e.mean(), e.std(ddof=0), (rotv - base.iloc[0]).abs().mean()))
                if trip:
                    m = np.mean(trip, axis=0)
                    rows.append({"pipeline": pipeline_label(meta, with_gar), "axis": axis, "mean_err_deg": m[0],
                                 "instability_deg": m[1], "inconsistency_deg": m[2], "series": len(trip)})
    return pd.DataFrame(rows, columns=list(PDE_COLUMNS))


def propagation_tables(df: pd.DataFrame) -> pd.DataFrame:
    """Table III for every pipeline that has the matched channels (``mde_*`` and ``lay_*`` columns)."""
    from rotenv.metrics.propagation import CHANNELS, propagation_table

    if not all(f"mde_{c}" in df and f"lay_{c}" in df for c in CHANNELS):
        return pd.DataFrame(columns=list(PROPAGATION_COLUMNS))
    out = []
    for meta, g in pipeline_groups(rotated_views(df)):
        v = g[g["valid"]]
        if not v[[f"mde_{c}" for c in CHANNELS]].notna().any().any():
            continue
        t = propagation_table(v)
        t.insert(0, "pipeline", pipeline_label(meta, False))
        out.append(t)
    return pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=list(PROPAGATION_COLUMNS))
