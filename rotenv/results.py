"""Records: one row per (episode, step, object), written incrementally so a killed run loses nothing.

``RecordWriter`` appends rows to ``records.csv`` after every step (flushed) and writes
``records.parquet`` from it on ``close``. What a previous run finished is read back from the sweep's
journal (``rotenv.agents.sweep.Journal``), so a rerun resumes without duplicating rows.
"""
from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from rotenv.evaluation import MDE_SCENE_METRICS, OBJECT_METRICS, SCENE_METRICS

METRIC_COLUMNS = OBJECT_METRICS + SCENE_METRICS + MDE_SCENE_METRICS


def rows_from_info(info: dict, context: dict) -> list[dict]:
    """Flatten one step's ``info`` into one row per object slot that holds an object."""
    rows = []
    names = info["object_names"]
    kinds = info.get("object_kinds", [""] * len(names))
    sym = info.get("object_symmetry", [""] * len(names))
    for i, name in enumerate(names):
        if not name:
            continue
        row = dict(context)
        row.update(object=str(name), kind=str(kinds[i]), symmetry=str(sym[i]), valid=bool(info["valid"][i]),
                   error=str(info["errors"][i]))
        for k in OBJECT_METRICS:
            if k in info:
                row[k] = float(info[k][i])
        for k in SCENE_METRICS + MDE_SCENE_METRICS:
            if k in info:
                row[k] = float(info[k])
        row["step_ms"] = float(info.get("timings_ms", {}).get("step_total", np.nan))
        rows.append(row)
    return rows


class RecordWriter:
    """Append-only CSV of records with a fixed column order (taken from the first row or the file)."""

    def __init__(self, out_dir: Path, stem: str = "records") -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.out_dir / f"{stem}.csv"
        self.parquet_path = self.out_dir / f"{stem}.parquet"
        self._columns: list[str] | None = None
        if self.csv_path.exists() and self.csv_path.stat().st_size > 0:
            with self.csv_path.open(newline="") as f:
                self._columns = next(csv.reader(f))

    def append(self, rows: Iterable[dict]) -> None:
        rows = list(rows)
        if not rows:
            return
        new = self._columns is None
        if new:
            self._columns = list(rows[0].keys())
        with self.csv_path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self._columns, extrasaction="raise")
            if new:
                w.writeheader()
            w.writerows(rows)
            f.flush()

    def close(self) -> pd.DataFrame:
        df = load_records(self.csv_path) if self._columns is not None else pd.DataFrame()
        if len(df):
            df.to_parquet(self.parquet_path, index=False)
        return df


def load_records(path: Path) -> pd.DataFrame:
    """Records from a folder or a ``records.csv`` / ``records.parquet`` file."""
    path = Path(path)
    if path.is_dir():
        pq, cs = path / "records.parquet", path / "records.csv"
        path = pq if pq.exists() and (not cs.exists() or pq.stat().st_mtime >= cs.stat().st_mtime) else cs
    if not path.exists():
        raise FileNotFoundError(f"no records at {path} (expected records.csv or records.parquet from `rotenv sweep`)")
    if path.suffix == ".parquet":
        return pd.read_parquet(path)
    df = pd.read_csv(path, keep_default_na=True, na_values=["nan", "NaN", ""])
    for c in ("valid", "gar"):
        if c in df and df[c].dtype == object:
            df[c] = df[c].astype(str).str.lower().eq("true")
    if "error" in df:  # an all-empty column reads as float NaN
        df["error"] = [x if isinstance(x, str) else "" for x in df["error"]]
    return df


def write_json(path: Path, obj) -> None:
    Path(path).write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
