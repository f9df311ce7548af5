"""Sweep records grouped by pipeline, and the study-style names of pipelines and stages.

A *pipeline* is (depth source, reconstructor with its kwargs, pose stage) -- its study-style name -- and every
other recorded setting that changes its numbers (:data:`SETTING_COLUMNS`: frames or simulation, the rotation
protocol and its options, the image size, the gravity cue, the served component, ...). Records that differ
in any of them are never pooled: they are separate pipelines, and where two of one name differ the name says
how (``GTdep-geometric (gravity=plane)``). The helpers here pick the rotated views, the axes present, the
scene-level rows and the columns that hold values, for the tables and figures.
"""
from __future__ import annotations

import json

import numpy as np
import pandas as pd

from rotenv.camera import AXES


#: recorded settings, beyond the name's columns, that change a pipeline's numbers (a sweep records them all)
SETTING_COLUMNS = ("source", "rotation_mode", "rotation_kwargs", "render_profile", "width", "height",
                   "min_visible_pixels", "depth_kwargs", "pose_stage_kwargs", "gar", "gar_kwargs", "gravity",
                   "gravity_kwargs", "masks", "served")
#: what a setting column holds in records written before rotenv recorded it
NOT_RECORDED = "(not recorded)"
_NAME_COLUMNS = ("depth", "reconstructor", "reconstructor_kwargs", "pose_stage")


def _kw_label(kw) -> str:
    kw = str(kw)
    if kw in ("{}", "", "nan", "None"):
        return ""
    try:
        d = json.loads(kw)
        return "[" + ",".join(f"{k}={v}" for k, v in d.items()) + "]"
    except (json.JSONDecodeError, AttributeError):
        return kw


def pipeline_label(row: pd.Series | dict, with_gar: bool) -> str:
    """Study-style name, e.g. ``GTdep-geometric``, ``SENSORdep-prior_bias[alpha=0.5]-ICP-GAR``."""
    depth = {"gt": "GTdep", "sensor": "SENSORdep"}.get(str(row["depth"]), f"{str(row['depth']).upper()}dep")
    name = f"{depth}-{row['reconstructor']}{_kw_label(row.get('reconstructor_kwargs', ''))}"
    stage = row.get("pose_stage", None)
    if isinstance(stage, str) and stage not in ("", "None", "none", "nan"):
        name += f"-{stage.upper()}"
    settings = row.get("pipeline_settings", "")
    return name + ("-GAR" if with_gar else "") + (f" ({settings})" if isinstance(settings, str) and settings else "")


def _text(x) -> str:
    if x is None or (isinstance(x, float) and np.isnan(x)):
        return ""
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x))
    if isinstance(x, (float, np.floating)) and float(x).is_integer():
        return str(int(x))
    return str(x)


def with_pipeline_settings(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with a ``pipeline_settings`` column: for each row, the :data:`SETTING_COLUMNS` in which records of
    its pipeline name differ, as ``gravity=plane, source=frames`` ("" where they agree). Rows that differ there
    are grouped apart by :func:`pipeline_groups` and named apart by :func:`pipeline_label`."""
    if "pipeline_settings" in df:
        return df
    df = df.copy()
    cols = [c for c in SETTING_COLUMNS if c in df]
    names = [c for c in _NAME_COLUMNS if c in df]
    text = {c: df[c].map(_text) for c in cols}
    suffix = pd.Series([""] * len(df), index=df.index, dtype=object)
    if cols and names and len(df):
        key = pd.Series(["|".join(t) for t in zip(*(df[c].map(_text) for c in names))], index=df.index)
        for _, idx in df.groupby(key, sort=False).groups.items():
            varying = [c for c in cols if text[c].loc[idx].nunique() > 1]
            if varying:
                suffix.loc[idx] = [", ".join(f"{c}={text[c].loc[i] or '-'}" for c in varying) for i in idx]
    df["pipeline_settings"] = suffix
    return df


def stage_label(row) -> str:
    stage = row.get("pose_stage", None)
    return "two-stage" if isinstance(stage, str) and stage not in ("", "None", "none", "nan") else "one-stage"


def _group_cols(df: pd.DataFrame) -> list[str]:
    return [c for c in _NAME_COLUMNS + ("pipeline_settings",) if c in df]


def rotated_views(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["angle_deg"] != 0]


def sweep_axes(df: pd.DataFrame) -> list[str]:
    present = set(df["axis"])
    return [a for a in AXES if a in present]


def pipeline_groups(df: pd.DataFrame):
    """``(meta, rows)`` per pipeline: its name's columns and ``pipeline_settings`` (:func:`with_pipeline_settings`,
    computed here when ``df`` has none), and its records."""
    df = with_pipeline_settings(df)
    cols = _group_cols(df)
    for key, g in df.groupby(cols, dropna=False, sort=True):
        yield dict(zip(cols, key if isinstance(key, tuple) else (key,))), g


def has_values(df: pd.DataFrame, col: str) -> bool:
    return col in df and df[col].notna().any()


def scene_rows(g: pd.DataFrame) -> pd.DataFrame:
    keys = [c for c in ("run", "scene", "seed", "episode", "axis", "angle_deg", "view") if c in g]
    return g.drop_duplicates(keys)
