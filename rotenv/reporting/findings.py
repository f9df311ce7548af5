"""The study's five findings, checked on pooled sweep records: the study's numbers, rotenv's, and whether
the direction reproduces.

The study (arXiv 2606.22987; SAM 3D Objects, MoGe point maps, FoundationPose, on Aria Digital Twin) reports:

1. MDE object distortion grows with the rotation angle (Table I, Fig. 5 top: SC-nIoD rises away from 0);
2. canonical meshes stay stable (Sec. V-C: post-alignment canonical rotation error < 2 deg, far below the
   layout's ICP-C);
3. the two-stage pipeline beats the one-stage one (Table II: ICP-C 2.404 vs 4.148 deg with GT depth, 2.902 vs
   4.731 with MoGe);
4. GAR helps one-stage and hurts two-stage (4.148 -> 2.195, 4.731 -> 2.414; 2.404 -> 5.277, 2.902 -> 7.457);
5. MDE point maps worsen the layout (one-stage ICP-C 4.148 -> 4.731, translation drift 0.0294 -> 0.0831,
   scale drift 0.0232 -> 0.0639; two-stage 2.404 -> 2.902, 0.0198 -> 0.0411, 0.0232 -> 0.0639).

:func:`findings_table` evaluates each on one reconstructor's pipelines (default ``learned``: ground-truth
depth ``gt`` vs a monocular depth source, default ``learned``; one-stage vs the ``icp`` pose stage; with and
without GAR). It shows the same pooled medians as Table II (:func:`rotenv.reporting.tables.layout_table`) and,
for each comparison, the change over scenes with its paired bootstrap 95 % interval
(:mod:`rotenv.reporting.intervals`: per scene, the median over its valid rotated views; the interval resamples
scenes). A direction *reproduces* ("yes") only where that interval excludes zero on the study's side; "no" where
it excludes zero on the other side, "inconclusive" where it holds zero or where there are fewer than
:data:`~rotenv.reporting.intervals.MIN_SCENES` scenes (an interval over few scenes covers less than its level). A comparison
whose pipelines are missing says so ("no data") instead of guessing.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rotenv.reporting.grouping import pipeline_groups, pipeline_label, rotated_views
from rotenv.reporting.intervals import MIN_SCENES, Interval, paired_difference, scene_interval, scene_values
from rotenv.reporting.tables import layout_table

#: the study's Table II (ADT layout): pipeline -> (ICP-C deg, normalised translation drift, scale drift)
STUDY_TABLE2 = {
    "GTdep-SAM3D": (4.148, 0.0294, 0.0232), "GTdep-SAM3D-GAR": (2.195, 0.0354, 0.0232),
    "MOGEdep-SAM3D": (4.731, 0.0831, 0.0639), "MOGEdep-SAM3D-GAR": (2.414, 0.0754, 0.0639),
    "GTdep-SAM3D-FP": (2.404, 0.0198, 0.0232), "GTdep-SAM3D-FP-GAR": (5.277, 0.0375, 0.0232),
    "MOGEdep-SAM3D-FP": (2.902, 0.0411, 0.0639), "MOGEdep-SAM3D-FP-GAR": (7.457, 0.0642, 0.0639),
}
#: the study's Table I, MoGe: raw SC-nIoD medians per axis (pitch, roll, yaw)
STUDY_MOGE_SC_NIOD = {"pitch": 0.0099, "roll": 0.0160, "yaw": 0.0104}
FINDINGS_COLUMNS = ("finding", "comparison", "study", "rotenv", "change_95ci", "reproduces")
_METRICS = (("rot_icp_c_deg", "ICP-C"), ("trans_drift", "trans"), ("scale_drift", "scale"))


def _label(depth: str, recon: str, stage: bool, gar: bool) -> str:
    row = {"depth": depth, "reconstructor": recon, "pose_stage": "icp" if stage else None}
    return pipeline_label(row, gar)


def _study(depth_is_mde: bool, stage: bool, gar: bool) -> tuple[float, float, float]:
    return STUDY_TABLE2[("MOGEdep" if depth_is_mde else "GTdep") + "-SAM3D" + ("-FP" if stage else "")
                        + ("-GAR" if gar else "")]


def _fmt(x: float, nd: int = 3) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def _direction(d: Interval, sign: int):
    """The verdict of a change ``d`` whose study direction is ``sign`` (+1: it grows, -1: it falls)."""
    if d.n_scenes == 0:
        return None
    if d.n_scenes < MIN_SCENES:
        return f"inconclusive ({d.n_scenes} scene{'s' if d.n_scenes > 1 else ''}; a verdict needs >= {MIN_SCENES})"
    if not d.excludes_zero():
        return "inconclusive"
    return (d.low > 0) == (sign > 0)


def _interval_text(d: Interval | None, nd: int = 3) -> str:
    if d is None or d.n_scenes == 0:
        return "n/a"
    return f"{d.format(nd)} (n={d.n_scenes})"


def findings_table(df: pd.DataFrame, reconstructor: str = "learned", mde_depth: str = "learned",
                   gt_depth: str = "gt") -> pd.DataFrame:
    """One row per comparison of the five findings (columns :data:`FINDINGS_COLUMNS`), from pooled records
    of the reconstructor's pipelines with no reconstructor options (``reconstructor_kwargs == {}``)."""
    from scipy.stats import spearmanr

    sub = df[(df["reconstructor"] == reconstructor)]
    if "reconstructor_kwargs" in sub:
        sub = sub[sub["reconstructor_kwargs"].astype(str).isin(["{}", "", "nan", "None"])]
    t2 = layout_table(sub) if len(sub) else pd.DataFrame(columns=["pipeline"])
    med = {r["pipeline"]: r for _, r in t2.iterrows()}
    rows: list[dict] = []

    # valid rotated rows of each pipeline, by its name without GAR (the GAR variant is the gar_ columns)
    groups = {pipeline_label(meta, False): g[g["valid"]] for meta, g in pipeline_groups(rotated_views(sub))} \
        if len(sub) else {}

    def get(depth: str, stage: bool, gar: bool, col: str) -> float:
        r = med.get(_label(depth, reconstructor, stage, gar))
        return float(r[col]) if r is not None and pd.notna(r[col]) else np.nan

    def per_scene(depth: str, stage: bool, gar: bool, col: str) -> pd.Series | None:
        g = groups.get(_label(depth, reconstructor, stage, False))
        col = ("gar_" if gar else "") + col
        return None if g is None or not len(g) or col not in g else scene_values(g, col)

    def change(a: pd.Series | None, b: pd.Series | None) -> Interval | None:
        return None if a is None or b is None else paired_difference(a, b)

    def add(finding: str, comparison: str, study: str, ours: str, ok, ci: str = "n/a") -> None:
        verdict = "no data" if ok is None else ("yes" if ok is True else ("no" if ok is False else ok))
        rows.append({"finding": finding, "comparison": comparison, "study": study, "rotenv": ours,
                     "change_95ci": ci, "reproduces": verdict})

    # 1. MDE object distortion grows with the angle
    f1 = "1. MDE object distortion grows with the angle"
    mde = sub[(sub["depth"] == mde_depth) & (sub["angle_deg"] != 0) & sub["valid"]] if "sc_niod" in sub else sub.iloc[:0]
    mde = mde[mde["sc_niod"].notna()] if len(mde) else mde
    study = "SC-nIoD rises away from 0 (Fig. 5); MoGe medians p/r/y " + "/".join(
        f"{STUDY_MOGE_SC_NIOD[a]:.4f}" for a in ("pitch", "roll", "yaw"))
    if len(mde) and mde["angle_deg"].abs().nunique() < 2:
        add(f1, f"{mde_depth} depth: Spearman rho(abs(angle), SC-nIoD)", study,
            f"one angle magnitude ({mde['angle_deg'].abs().iloc[0]:g} deg; a trend needs >= 2)", None)
    elif len(mde) >= 3 and mde["sc_niod"].nunique() > 1:
        rho, p = spearmanr(mde["angle_deg"].abs(), mde["sc_niod"])
        meds = "/".join(_fmt(mde.loc[mde["axis"] == a, "sc_niod"].median(), 4) for a in ("pitch", "roll", "yaw"))
        # per scene: its own rank correlation; the interval is of their mean over scenes
        keys = [c for c in ("scene", "episode", "seed") if c in mde]
        rhos = [spearmanr(g["angle_deg"].abs(), g["sc_niod"])[0] for _, g in mde.groupby(keys)
                if g["angle_deg"].abs().nunique() > 1 and g["sc_niod"].nunique() > 1]
        d = scene_interval(rhos)
        add(f1, f"{mde_depth} depth: Spearman rho(abs(angle), SC-nIoD)", study,
            f"rho {rho:+.3f} (p {p:.1e}, n {len(mde)}); medians p/r/y {meds}", _direction(d, +1),
            "per-scene rho " + _interval_text(d))
    else:
        add(f1, f"{mde_depth} depth: Spearman rho(abs(angle), SC-nIoD)", study, "no SC-nIoD records", None)

    # 2. canonical meshes stay stable (rot_can far below ICP-C)
    f2 = "2. canonical meshes stay stable"
    for depth in (gt_depth, mde_depth):
        v = sub[(sub["depth"] == depth) & (sub["angle_deg"] != 0) & sub["valid"]]
        v = v[v["pose_stage"].isna() | v["pose_stage"].astype(str).isin(["", "None", "none", "nan"])] \
            if "pose_stage" in v else v
        if "rot_can_deg" in v and v["rot_can_deg"].notna().any():
            can, icp = float(v["rot_can_deg"].median()), float(v["icp_c_deg"].median())
            d = paired_difference(scene_values(v, "rot_can_deg"), scene_values(v, "icp_c_deg"))
            add(f2, f"{depth} depth, one-stage: median Rot_can vs ICP-C (deg)", "Rot_can < 2 vs ICP-C 2.2-7.5",
                f"{_fmt(can)} vs {_fmt(icp)}", _direction(d, +1), "ICP-C - Rot_can " + _interval_text(d))
        else:
            add(f2, f"{depth} depth, one-stage: median Rot_can vs ICP-C (deg)", "Rot_can < 2 vs ICP-C 2.2-7.5",
                "no rot_can records", None)

    # 3. two-stage beats one-stage
    f3 = "3. two-stage beats one-stage"
    for depth, is_mde in ((gt_depth, False), (mde_depth, True)):
        one, two = get(depth, False, False, "rot_icp_c_deg"), get(depth, True, False, "rot_icp_c_deg")
        s1, s2 = _study(is_mde, False, False)[0], _study(is_mde, True, False)[0]
        d = change(per_scene(depth, False, False, "icp_c_deg"), per_scene(depth, True, False, "icp_c_deg"))
        add(f3, f"{depth} depth: ICP-C one-stage -> two-stage (deg)", f"{s1:.3f} -> {s2:.3f}",
            f"{_fmt(one)} -> {_fmt(two)}", None if np.isnan(one) or np.isnan(two) else _direction(d, -1),
            _interval_text(d))

    # 4. GAR helps one-stage, hurts two-stage
    f4 = "4. GAR helps one-stage, hurts two-stage"
    for stage in (False, True):
        for depth, is_mde in ((gt_depth, False), (mde_depth, True)):
            a, b = get(depth, stage, False, "rot_icp_c_deg"), get(depth, stage, True, "rot_icp_c_deg")
            sa, sb = _study(is_mde, stage, False)[0], _study(is_mde, stage, True)[0]
            want = "helps" if not stage else "hurts"
            d = change(per_scene(depth, stage, False, "icp_c_deg"), per_scene(depth, stage, True, "icp_c_deg"))
            ok = None if np.isnan(a) or np.isnan(b) else _direction(d, +1 if stage else -1)
            add(f4, f"{depth} depth, {'two' if stage else 'one'}-stage: ICP-C without -> with GAR (deg), GAR {want}",
                f"{sa:.3f} -> {sb:.3f}", f"{_fmt(a)} -> {_fmt(b)}", ok, _interval_text(d))

    # 5. MDE point maps worsen the layout
    f5 = "5. MDE point maps worsen layout"
    for stage in (False, True):
        gt = [get(gt_depth, stage, False, c) for c, _ in _METRICS]
        md = [get(mde_depth, stage, False, c) for c, _ in _METRICS]
        sg, sm = _study(False, stage, False), _study(True, stage, False)
        study = "; ".join(f"{n} {a:g} -> {b:g}" for (_, n), a, b in zip(_METRICS, sg, sm))
        ours = "; ".join(f"{n} {_fmt(a, 4)} -> {_fmt(b, 4)}" for (_, n), a, b in zip(_METRICS, gt, md))
        col = {"rot_icp_c_deg": "icp_c_deg"}
        ds = [change(per_scene(gt_depth, stage, False, col.get(c, c)), per_scene(mde_depth, stage, False, col.get(c, c)))
              for c, _ in _METRICS]
        ds = [(n, d) for (_, n), a, b, d in zip(_METRICS, gt, md, ds) if np.isfinite(a) and np.isfinite(b) and d]
        verdicts = [_direction(d, +1) for _, d in ds]
        worse, better = sum(v is True for v in verdicts), sum(v is False for v in verdicts)
        if not ds:
            ok = None
        elif worse == len(ds):
            ok = True
        elif better == len(ds):
            ok = False
        elif worse == better == 0:
            few = [v for v in verdicts if isinstance(v, str)]
            ok = few[0] if len(few) == len(verdicts) and all(v == few[0] for v in few) else "inconclusive"
        else:
            ok = f"partly ({worse}/{len(ds)})"
        add(f5, f"{'two' if stage else 'one'}-stage: {gt_depth} -> {mde_depth} depth", study, ours, ok,
            "; ".join(f"{n} {_interval_text(d, 4)}" for n, d in ds) or "n/a")
    return pd.DataFrame(rows, columns=list(FINDINGS_COLUMNS))


def training_comparison(df: pd.DataFrame, reconstructor: str = "learned",
                        variants: tuple[tuple[str, str], ...] = (("upright", "{}"),
                                                                 ("augmented", '{"weights": "augmented"}'))
                        ) -> pd.DataFrame:
    """Upright- vs augmented-trained weights, per depth source and stage: median ICP-C of rotated views without
    and with GAR, and the median upright-axis error against the truth at angle 0 (the cost of training on
    rotated views) and over rotated views."""
    rows = []
    sub = df[df["reconstructor"] == reconstructor]
    if not len(sub):
        return pd.DataFrame(columns=["weights", "depth", "stage", "icp_c_deg", "gar_icp_c_deg",
                                     "tilt_err_deg_at_0", "tilt_err_deg_rotated", "valid_pairs"])
    kw = sub["reconstructor_kwargs"].astype(str).replace({"": "{}", "nan": "{}", "None": "{}"}) \
        if "reconstructor_kwargs" in sub else pd.Series("{}", index=sub.index)
    stage = sub["pose_stage"].astype(str).where(sub["pose_stage"].notna(), "") if "pose_stage" in sub \
        else pd.Series("", index=sub.index)
    stage = stage.replace({"None": "", "none": "", "nan": ""})
    for name, kws in variants:
        for depth in sorted(sub["depth"].unique()):
            for st in sorted(stage.unique()):
                g = sub[(kw == kws) & (sub["depth"] == depth) & (stage == st) & sub["valid"]]
                if not len(g):
                    continue
                rot, ref = g[g["angle_deg"] != 0], g[g["angle_deg"] == 0]
                rows.append({"weights": name, "depth": depth, "stage": "two-stage" if st else "one-stage",
                             "icp_c_deg": rot["icp_c_deg"].median(),
                             "gar_icp_c_deg": rot["gar_icp_c_deg"].median() if "gar_icp_c_deg" in rot else np.nan,
                             "tilt_err_deg_at_0": ref["tilt_err_deg"].median() if "tilt_err_deg" in ref else np.nan,
                             "tilt_err_deg_rotated": rot["tilt_err_deg"].median() if "tilt_err_deg" in rot else np.nan,
                             "valid_pairs": int(len(rot))})
    return pd.DataFrame(rows)


__all__ = ["FINDINGS_COLUMNS", "STUDY_MOGE_SC_NIOD", "STUDY_TABLE2", "findings_table", "training_comparison"]
