"""A benchmark score card's figures from a benchmark sweep's records (``card.json``; schema
:data:`CARD_SCHEMA`, documented in ``docs/benchmark.md``).

Every figure is a mean over scenes of one value per scene, with a percentile bootstrap 95 % interval over
scenes (:mod:`rotenv.reporting.intervals`). A scene's value of a per-object metric is the mean over the views
in question of the view's median over its valid objects; the **headline** is that of ICP-C over the rotated
views (every view but the reference one: the single-axis sweeps and the corners), without and with GAR.
The per-scene values behind the headline and the accuracy figures are stored in the card, so two cards on
one protocol can be compared scene by scene (:mod:`rotenv.agents.benchmark_compare`).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from rotenv.metrics import pose_error as pe
from rotenv.reporting.intervals import SCENE_KEY, Interval, scene_interval
from rotenv.reporting.validity import REASONS, reason_of

#: the card format's version; a reader refuses others
CARD_SCHEMA = "rotenv-card/1"
#: per-object metrics summarised with and without GAR (``gar_`` + name) and those without a GAR version
PAIRED_METRICS = ("icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "tilt_err_deg")
PLAIN_METRICS = ("rot_can_deg",)
#: GAR's gain is undefined where the ICP-C before GAR is below this (deg): nothing to gain (the oracle's 1e-14)
GAIN_FLOOR_DEG = 0.01
#: per-scene series stored in the card (what ``compare`` pairs); ``view_angle_deg``: the mean rotation angle of
#: the rotated views the scene's headline averages over (those with a valid object)
PER_SCENE_KEYS = ("icp_c_deg", "gar_icp_c_deg", "view_angle_deg", "ar_mssd_rotated", "gar_ar_mssd_rotated",
                  "ar_mspd_rotated", "gar_ar_mspd_rotated")


def _finite(x):
    return None if x is None or not np.isfinite(x) else float(x)


def _iv(values: pd.Series) -> dict:
    return scene_interval(values.to_numpy(dtype=np.float64)).to_dict()


def _scene_index(df: pd.DataFrame) -> pd.MultiIndex:
    keys = df[list(SCENE_KEY)].drop_duplicates().sort_values(list(SCENE_KEY))
    return pd.MultiIndex.from_frame(keys)


def view_medians(df: pd.DataFrame, column: str) -> pd.Series:
    """Per (scene, view) the median of ``column`` over the view's valid objects (NaN where none is valid)."""
    v = df[df["valid"].astype(bool)]
    return v.groupby([*SCENE_KEY, "axis", "view"], sort=True)[column].median()


def scene_means(df: pd.DataFrame, column: str, scenes: pd.MultiIndex) -> pd.Series:
    """Per scene (``scenes``, every scene of the run; NaN where it has no valid view) the mean over ``df``'s
    views of their median over valid objects."""
    m = view_medians(df, column)
    out = m.groupby(level=list(range(len(SCENE_KEY)))).mean() if len(m) else pd.Series(dtype=np.float64)
    return out.reindex(scenes)


def gain_interval(before: pd.Series, after: pd.Series) -> dict:
    """GAR's gain in % of the mean before, ``100 (mean(before) - mean(after)) / mean(before)``, over the scenes
    with both, and its interval: the bootstrap of the linearised ratio (per scene
    ``100 (b - a - G b) / mean(b) + 100 G``, whose mean is the gain; first order in the scenes' spread).
    NaN where the mean before is at most :data:`GAIN_FLOOR_DEG`."""
    ok = before.notna() & after.notna()
    b, a = before[ok].to_numpy(np.float64), after[ok].to_numpy(np.float64)
    if not len(b) or not np.mean(b) > GAIN_FLOOR_DEG:
        return Interval(np.nan, np.nan, np.nan, int(len(b))).to_dict()
    g = (np.mean(b) - np.mean(a)) / np.mean(b)
    u = 100.0 * (b - a - g * b) / np.mean(b) + 100.0 * g
    return scene_interval(u).to_dict()


def _recalls(df: pd.DataFrame, err: str, kind: str, width_px: float) -> pd.Series:
    """Per scene the BOP 2019 average recall of ``err`` (MSSD: below 0.05..0.5 of the diameter; MSPD: below
    5..50 px x width / 640) over the scene's targets in ``df``: every object view not dropped by the
    visibility filter (one without an estimate counts as not correct, as BOP's missing estimates do)."""
    t = df[[reason_of(e, bool(v)) != "visibility" for e, v in zip(df["error"], df["valid"])]]

    def ar(g: pd.DataFrame) -> float:
        if kind == "mssd":
            return pe.average_recall(pe.mssd_recalls(g[err].to_numpy(), g["diameter_mm"].to_numpy()))
        return pe.average_recall(pe.mspd_recalls(g[err].to_numpy(), width_px))

    if not len(t):
        return pd.Series(dtype=np.float64)
    return t.groupby(list(SCENE_KEY), sort=True)[[err, "diameter_mm"]].apply(ar)


def accuracy(df: pd.DataFrame, scenes: pd.MultiIndex, width_px: float) -> tuple[dict, dict]:
    """BOP 2019-style MSSD / MSPD average recalls and their mean (``ar`` = (AR_MSSD + AR_MSPD) / 2: BOP's AR
    without VSD), at the reference view (angle 0) and over the rotated views, before and after GAR; and the
    per-scene series (for the card's ``per_scene``)."""
    out, series = {}, {}
    for where, part in (("reference", df[df["angle_deg"] == 0]), ("rotated", df[df["angle_deg"] != 0])):
        block = {}
        for p in ("", "gar_"):
            ms = _recalls(part, f"{p}mssd_mm", "mssd", width_px).reindex(scenes)
            mp = _recalls(part, f"{p}mspd_px", "mspd", width_px).reindex(scenes)
            block[f"{p}ar_mssd"], block[f"{p}ar_mspd"] = _iv(ms), _iv(mp)
            block[f"{p}ar"] = _iv((ms + mp) / 2)
            series[f"{p}ar_mssd_{where}"], series[f"{p}ar_mspd_{where}"] = ms, mp
        out[where] = block
    return out, series


def _curve(df: pd.DataFrame, scenes: pd.MultiIndex, sel: pd.Series, by: str) -> list[dict]:
    rows = []
    for key, part in df[sel].groupby(by, sort=True):
        row = {by: key if isinstance(key, str) else float(key)}
        for c in ("icp_c_deg", "gar_icp_c_deg"):
            row[c] = _iv(scene_means(part, c, scenes))
        rows.append(row)
    return rows


def failures(df: pd.DataFrame) -> dict:
    """Object views by reason (:data:`rotenv.reporting.validity.REASONS`): counts and fractions of all."""
    reasons = pd.Series([reason_of(e, bool(v)) for e, v in zip(df["error"], df["valid"])])
    n = len(reasons)
    counts = {r: int((reasons == r).sum()) for r in REASONS}
    return {"object_views": n, "valid": int((reasons == "").sum()),
            "valid_fraction": _finite(float((reasons == "").mean())) if n else None,
            "by_reason": {r: {"count": k, "fraction": k / n if n else None} for r, k in counts.items() if k}}


def timing(df: pd.DataFrame) -> dict:
    """Wall-clock per view (``step_ms``, the env's step: render, pipeline, metrics), median and mean, and their
    sum over the views (``step_s_total``: what the views cost one process, resets and the search aside)."""
    per_view = df.groupby([*SCENE_KEY, "axis", "view"])["step_ms"].first()
    return {"step_ms_median": _finite(float(per_view.median())), "step_ms_mean": _finite(float(per_view.mean())),
            "step_s_total": _finite(float(per_view.sum()) / 1e3), "views": int(len(per_view))}


def card_figures(df: pd.DataFrame, width_px: float) -> dict:
    """Every figure of a card from a benchmark's records ``df`` (a sweep's rows with the pose-error columns of
    :mod:`rotenv.agents.benchmark_pose`), JSON-ready. Keys: ``headline``, ``per_axis``, ``corners``,
    ``metrics``, ``per_symmetry``, ``accuracy``, ``failures``, ``time``, ``per_scene``."""
    scenes = _scene_index(df)
    rot = df[df["angle_deg"] != 0]
    before, after = scene_means(rot, "icp_c_deg", scenes), scene_means(rot, "gar_icp_c_deg", scenes)
    headline = {"icp_c_deg": _iv(before), "gar_icp_c_deg": _iv(after), "gar_gain_pct": gain_interval(before, after)}
    single = df["axis"] != "grid"
    per_axis = {a: _curve(df, scenes, df["axis"] == a, "angle_deg") for a in df.loc[single, "axis"].unique()}
    corners = _curve(df, scenes, df["axis"] == "grid", "view")
    metrics = {}
    for m in PAIRED_METRICS:
        metrics[m], metrics[f"gar_{m}"] = _iv(scene_means(rot, m, scenes)), _iv(scene_means(rot, f"gar_{m}", scenes))
    for m in PLAIN_METRICS:
        metrics[m] = _iv(scene_means(rot, m, scenes))
    for m in ("pen_rate_delta", "gar_pen_rate_delta"):  # one value per view: its mean over the scene's views
        v = rot.groupby([*SCENE_KEY, "axis", "view"])[m].first().groupby(level=[0, 1, 2]).mean()
        metrics[m] = _iv(v.reindex(scenes))
    per_sym = {}
    for sym, part in rot.groupby("symmetry", sort=True):
        block = {"object_views": int(len(part)), "valid": int(part["valid"].astype(bool).sum())}
        for m in ("icp_c_deg", "gar_icp_c_deg", "trans_drift", "scale_drift", "rot_can_deg"):
            block[m] = _iv(scene_means(part, m, scenes))
        per_sym[str(sym)] = block
    acc, acc_series = accuracy(df, scenes, width_px)
    counted = rot[rot["valid"].astype(bool)].groupby([*SCENE_KEY, "axis", "view"])["angle_deg"].first().abs()
    view_angle = counted.groupby(level=[0, 1, 2]).mean().reindex(scenes)
    series = {"icp_c_deg": before, "gar_icp_c_deg": after, "view_angle_deg": view_angle, **acc_series}
    per_scene = {"scene_key": list(SCENE_KEY), "scenes": [[str(s), int(e), int(d)] for s, e, d in scenes],
                 "values": {k: [_finite(x) for x in series[k].to_numpy(np.float64)] for k in PER_SCENE_KEYS}}
    return {"headline": headline, "per_axis": per_axis, "corners": corners, "metrics": metrics,
            "per_symmetry": per_sym, "accuracy": acc, "failures": failures(df), "time": timing(df),
            "per_scene": per_scene}


def per_scene_series(card: dict, key: str) -> pd.Series:
    """A card's per-scene values of ``key`` (:data:`PER_SCENE_KEYS`) as a series indexed by the scene key."""
    ps = card["per_scene"]
    idx = pd.MultiIndex.from_tuples([tuple(s) for s in ps["scenes"]], names=ps["scene_key"])
    return pd.Series([np.nan if x is None else x for x in ps["values"][key]], index=idx, dtype=np.float64)


__all__ = ["CARD_SCHEMA", "PER_SCENE_KEYS", "accuracy", "card_figures", "failures", "gain_interval",
           "per_scene_series", "scene_means", "timing", "view_medians"]
