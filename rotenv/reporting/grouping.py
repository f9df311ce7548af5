"""Sweep records grouped by pipeline, and the study-style names of pipelines and stages.

A *pipeline* is (depth source, reconstructor with its kwargs, pose stage); the helpers here pick the rotated
views, the axes present, the scene-level rows and the columns that hold values, for the tables and figures.
"""
from __future__ import annotations

import json

import pandas as pd

from rotenv.camera import AXES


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
    return name + ("-GAR" if with_gar else "")


def stage_label(row) -> str:
    stage = row.get("pose_stage", None)
    return "two-stage" if isinstance(stage, str) and stage not in ("", "None", "none", "nan") else "one-stage"


def _group_cols(df: pd.DataFrame) -> list[str]:
    return [c for c in ("depth", "reconstructor", "reconstructor_kwargs", "pose_stage") if c in df]


def rotated_views(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["angle_deg"] != 0]


def sweep_axes(df: pd.DataFrame) -> list[str]:
    present = set(df["axis"])
    return [a for a in AXES if a in present]


def pipeline_groups(df: pd.DataFrame):
    cols = _group_cols(df)
    for key, g in df.groupby(cols, dropna=False, sort=True):
        yield dict(zip(cols, key if isinstance(key, tuple) else (key,))), g


def has_values(df: pd.DataFrame, col: str) -> bool:
    return col in df and df[col].notna().any()


def scene_rows(g: pd.DataFrame) -> pd.DataFrame:
    keys = [c for c in ("scene", "seed", "episode", "axis", "angle_deg", "view") if c in g]
    return g.drop_duplicates(keys)
