"""Markdown for the reports: tables (best values, the lowest, in bold), why a table has no rows, the records'
coverage line and the findings section.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rotenv.reporting.grouping import has_values, rotated_views, sweep_axes
from rotenv.reporting.intervals import MIN_SCENES


def md_table(df: pd.DataFrame, floatfmt: str = ".4f", bold_min: tuple[str, ...] = (), why: str = "") -> str:
    """A Markdown table; a table with no rows is one line saying so, and ``why``."""
    if df is None or not len(df):
        return f"_(no data: {why})_" if why else "_(no data)_"
    cols = list(df.columns)
    # bold marks the best of several different values: not a table of one row, not a column of equal values
    best = {c: df[c].min() for c in bold_min if c in df and df[c].notna().any() and len(df) > 1
            and df[c].dropna().nunique() > 1}
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            x = r[c]
            if isinstance(x, (float, np.floating)):
                s = "n/a" if not np.isfinite(x) else format(x, floatfmt)
                if c in best and np.isfinite(x) and np.isclose(x, best[c], rtol=0, atol=1e-12):
                    s = f"**{s}**"
            else:
                s = str(x)
            cells.append(s)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def gravity_md(df: pd.DataFrame) -> list[str]:
    """The gravity cue's section of a summary: its error against the true gravity where the records have it
    (``gravity_err_deg``, one value per view), and the views where it gave no estimate (``gravity_error``)."""
    if "gravity_err_deg" not in df or "gravity" not in df:
        return []
    keys = [c for c in ("run", "scene", "seed", "episode", "axis", "view") if c in df]
    views = df.drop_duplicates(keys)
    err = pd.to_numeric(views["gravity_err_deg"], errors="coerce")
    none = views["gravity_error"].astype(object).where(views["gravity_error"].notna(), "").astype(str) if "gravity_error" in views else pd.Series([""] * len(views))
    cues = ", ".join(f"`{c}`" for c in sorted(set(views["gravity"].astype(str))))
    fin = err[np.isfinite(err)]
    if not len(fin) and not (none != "").any():
        return []
    lines = ["## Gravity cue", ""]
    if len(fin):
        lines.append(f"Gravity cue {cues}: error against the true gravity, median {fin.median():.3f} deg, max "
                     f"{fin.max():.3f} deg over {len(fin)} of {len(views)} views.")
    else:
        lines.append(f"Gravity cue {cues}: the true gravity is unknown, so its error is not measured.")
    k = int((none != "").sum())
    if k:
        top = none[none != ""].value_counts().index[0]
        lines.append(f"No estimate in {k} view(s) (GAR skipped there), e.g. {top}.")
    return lines + [""]


def why_no_rows(df: pd.DataFrame, table: str) -> str:
    """Why ``table`` ("layout", "mde", "pde") has no rows for the records ``df``, in words for the report."""
    if not len(df):
        return "no records"
    if table == "mde" and not has_values(df, "sc_niod"):
        return ("the records have no MDE-side metrics (SC-nIoD, AbsRel, normal error): they are recorded when the "
                "depth source is not ground truth (e.g. `--depth sensor`) or with the env option mde_metrics=True")
    if table == "pde" and not has_values(df, "tilt_err_deg"):
        return "the records have no upright-axis error (tilt_err_deg)"
    if not len(rotated_views(df)):
        return "the records hold the reference view (angle 0) only, so there is no rotated view to compare with it"
    if table == "pde":
        return ("no (scene, seed, episode, object) series has the reference view and another valid view on the same axis "
                "(objects that leave the view are not valid)")
    return "no valid (object, rotated view) pair"


def propagation_md(t: pd.DataFrame) -> str:
    """Table III: r and rho with their p-value stars (the p-values themselves are in its CSV)."""
    if not len(t):
        return "_(no pipeline with a non-ground-truth depth source and matched channels)_"
    show = t.copy()
    show["pearson_r"] = [f"{r:.3f}{s}" if np.isfinite(r) else "n/a" for r, s in zip(t["pearson_r"], t["stars"])]
    show["spearman_rho"] = [f"{r:.3f}{s}" if np.isfinite(r) else "n/a"
                            for r, s in zip(t["spearman_rho"], t["spearman_stars"])]
    return md_table(show[["pipeline", "axis", "channel", "pearson_r", "spearman_rho", "n"]])


def coverage_line(df: pd.DataFrame, rot: pd.DataFrame) -> str:
    """What the records ``df`` (``rot``: their rotated views) cover: episodes, angles per axis, the share of
    rotated pairs that pass the visibility filter (that reason only), the valid pairs and the invalid ones by
    reason (:mod:`rotenv.reporting.validity`), and the axes that have the reference view only."""
    spans, empty = [], []
    for ax in sweep_axes(df):
        a = df.loc[df["axis"] == ax, "angle_deg"]
        spans.append(f"{ax} {a.min():g}..{a.max():g}")
        if not (a != 0).any():
            empty.append(ax)
    from rotenv.reporting.validity import reason_of, validity_text

    if len(rot):
        errors = rot["error"] if "error" in rot else [""] * len(rot)
        visible = 1.0 - float(np.mean([reason_of(e, v) == "visibility" for e, v in zip(errors, rot["valid"])]))
        passing = (f"{100 * visible:.1f} % of (object, rotated view) pairs pass the visibility filter; "
                   + validity_text(rot, "(object, rotated view) pairs"))
    else:
        passing = "no rotated view"
    keys = [c for c in ("run", "scene", "seed", "episode") if c in df]
    text = f"{len(df[keys].drop_duplicates())} episode(s), angles (deg) {', '.join(spans)}; {passing}."
    if empty:
        text += (f" **{', '.join(empty)}: the reference view only** (the angle step is larger than the axis's "
                 "bound), so its columns are empty.")
    return text


def findings_md(df: pd.DataFrame, found: pd.DataFrame, trained: pd.DataFrame) -> list[str]:
    """The findings section (study vs rotenv, learned pipelines) and the upright- vs augmented-training table."""
    if not (df["reconstructor"] == "learned").any():
        return ["## Findings", "", "The findings table compares the study's five findings with rotenv's `learned` "
                "pipelines; these records have none (run `rotenv study`).", ""]
    table = ["| finding | comparison | study | rotenv | change over scenes [95 % CI] | reproduces |",
             "|---|---|---|---|---|---|"] + [
        f"| {r.finding} | {r.comparison} | {r.study} | {r.rotenv} | {r.change_95ci} | **{r.reproduces}** |"
        for r in found.itertuples()]
    out = ["## Findings: the study's five, with rotenv's learned models", "",
           "Study numbers: arXiv 2606.22987 (SAM 3D Objects, MoGe, FoundationPose on Aria Digital Twin). rotenv: its "
           "`learned` reconstructor trained on upright views, on ground-truth depth (`gt`) and on its own monocular "
           "depth network (`learned`), one-stage and with the `icp` pose stage; medians as in Table II. The change is "
           "the mean over scenes of each scene's change in its median, with a paired bootstrap 95 % interval over "
           "scenes; 'reproduces' is about the direction only: **yes** where the interval excludes zero on the "
           "study's side, **no** where it excludes zero on the other, **inconclusive** where it holds zero or "
           f"where there are fewer than {MIN_SCENES} scenes.", "",
           *table, ""]
    if len(trained):
        out += ["## Beyond the study: trained on upright vs rotated views", "",
                "The `learned` reconstructor with its upright weights and with `weights=augmented` (trained on the "
                "action box's rotations): ICP-C over rotated views (without / with GAR) and the upright-axis error "
                "against the truth at angle 0 (what training on rotations costs there) and over rotated views.", "",
                md_table(trained, floatfmt=".3f"), ""]
    return out
