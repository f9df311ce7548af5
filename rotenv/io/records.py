"""Records: one row per (episode, step, object), written incrementally so a killed run loses nothing.

``RecordWriter`` appends rows to ``records.csv`` after every step (flushed) and writes
``records.parquet`` from it on ``close``. ``Journal`` (``records.journal``) records which steps are complete
in the CSV, so a rerun of a sweep or a replay resumes without duplicating or tearing rows; a step journalled
with :meth:`Journal.commit_for_retry` (it failed in transit) is dropped and run again.
"""
from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING
from pathlib import Path

import numpy as np

from rotenv.errors import InvalidConfigError, InvalidOutputError, RotenvInputError
from rotenv.evaluation.pair import MDE_SCENE_METRICS, OBJECT_METRICS, SCENE_METRICS, VIEW_METRICS

if TYPE_CHECKING:  # pandas loads on first use: a sweep worker only appends CSV rows
    import pandas as pd

METRIC_COLUMNS = OBJECT_METRICS + SCENE_METRICS + MDE_SCENE_METRICS
#: the gravity cue's numbers per view that the records keep (``gravity="plane"``: the chosen plane)
GRAVITY_DETAIL_COLUMNS = ("gravity_plane_inliers", "gravity_plane_offset_m")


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
        for k in SCENE_METRICS + MDE_SCENE_METRICS + VIEW_METRICS:
            if k in info:
                row[k] = float(info[k])
        if "gravity_error" in info:  # why the view has no gravity cue ("" when it has one)
            row["gravity_error"] = str(info["gravity_error"])
            row["gravity_note"] = str(info.get("gravity_note", ""))  # what the cue did (a fallback and why)
            for k in GRAVITY_DETAIL_COLUMNS:  # the plane cue's chosen plane (NaN for other cues, or no plane)
                row[k] = float(info.get(k, np.nan))
        if "depth_aligned_to_truth" in info:  # the depth was fitted to the true depth (privileged) per frame
            row["depth_aligned_to_truth"] = str(info["depth_aligned_to_truth"])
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
        import pandas as pd

        df = load_records(self.csv_path) if self._columns is not None else pd.DataFrame()
        if len(df):
            df.to_parquet(self.parquet_path, index=False)
        return df


class RecordsError(RotenvInputError):
    """A records file that cannot be read as rotenv records (damaged, not a table, wrong columns)."""


#: what ``load_records`` reads: a folder holding one of these, or one of them given directly
RECORD_FILES = ("records.parquet", "records.csv")
RECORD_SUFFIXES = (".parquet", ".csv")


def _folder_listing(folder: Path, limit: int = 12) -> str:
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in folder.iterdir())
    if not names:
        return "it is empty"
    return "it holds " + ", ".join(names[:limit]) + (f", ... ({len(names)} entries)" if len(names) > limit else "")


def records_path(path: Path) -> Path:
    """The records file ``load_records`` reads for ``path`` (a folder or a records file): a folder's
    ``records.parquet``, unless its ``records.csv`` is newer (a run interrupted before it wrote the Parquet).
    ``FileNotFoundError`` when there is none, :class:`RecordsError` for a file of another kind."""
    path = Path(path)
    if path.is_dir():
        pq, cs = path / "records.parquet", path / "records.csv"
        if not pq.exists() and not cs.exists():
            raise FileNotFoundError(f"no records in {path}: expected records.csv or records.parquet (written by "
                                    f"`rotenv sweep`), but {_folder_listing(path)}")
        return pq if pq.exists() and (not cs.exists() or pq.stat().st_mtime >= cs.stat().st_mtime) else cs
    if not path.exists():
        raise FileNotFoundError(f"no records at {path}: no such file or folder (expected a sweep folder, or its "
                                f"records.csv / records.parquet)")
    if path.suffix.lower() not in RECORD_SUFFIXES:
        raise RecordsError(f"{path} is not a records file: expected a sweep folder, or a records.csv / "
                           f"records.parquet written by `rotenv sweep` (got a {path.suffix or 'suffix-less'} file)")
    return path


def load_records(path: Path, required: Sequence[str] = ()) -> pd.DataFrame:
    """Records from a folder or a ``records.csv`` / ``records.parquet`` file (see :func:`records_path`).
    A file that is not a readable table, or lacks any of the ``required`` columns, raises
    :class:`RecordsError` naming the file, the columns found and the ones expected."""
    import pandas as pd

    path = records_path(path)
    try:
        if path.suffix.lower() == ".parquet":
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path, keep_default_na=True, na_values=["nan", "NaN", ""])
    except (ValueError, OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        kind = "Parquet" if path.suffix.lower() == ".parquet" else "CSV"
        size = path.stat().st_size
        raise RecordsError(f"{path}: not readable as a {kind} table of records ({size} bytes; "
                           f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); expected the "
                           f"records.csv / records.parquet that `rotenv sweep` writes") from None
    missing = [c for c in required if c not in df.columns]
    if missing:
        shown = ", ".join(map(str, df.columns[:20])) + (" ..." if len(df.columns) > 20 else "")
        raise RecordsError(f"{path}: not rotenv records: missing column(s) {', '.join(missing)}; columns found: "
                           f"{shown or '(none)'}; expected the records that `rotenv sweep` writes")
    if path.suffix.lower() == ".parquet":
        return df
    for c in ("valid", "gar"):
        if c in df and df[c].dtype == object:
            df[c] = df[c].astype(str).str.lower().eq("true")
    if "error" in df:  # an all-empty column reads as float NaN
        df["error"] = [x if isinstance(x, str) else "" for x in df["error"]]
    return df


def check_output_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` as an output folder, checked before any work is done: it may be missing (it is created
    later) or a folder; :class:`~rotenv.errors.InvalidOutputError` when it, or a folder above it, is a file."""
    path = Path(path)
    for p in (path, *path.parents):
        if p.exists() and not p.is_dir():
            where = "is an existing file" if p == path else f"lies under {p}, which is a file"
            raise InvalidOutputError(f"{what} {path} {where}; expected a folder (a new one, or one this command "
                                     f"wrote before)")
    return path


def write_json(path: Path, obj) -> None:
    Path(path).write_text(json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")


class Journal:
    """``records.journal``: one JSON line per finished step (a sweep's view, a replay's frame),
    ``{"key": [...], "csv_bytes": N}``, written after the step's rows are in ``records.csv``; the last line's
    ``csv_bytes`` is the size of the CSV's good part. ``key_columns`` are the CSV columns that make a step's
    key (a sweep's ``(scene, episode, axis, view)``; a replay's ``("frame",)``), ``key_fn`` turns their values
    (text) into the key :meth:`commit` is given."""

    def __init__(self, out: Path, csv_path: Path, key_columns: Sequence[str],
                 key_fn: Callable[..., tuple]) -> None:
        self.path = out / "records.journal"
        self.csv_path = csv_path
        self.key_columns = tuple(key_columns)
        self.key_fn = key_fn

    def recover(self) -> set[tuple]:
        """Cut the CSV (and the journal) back to their last complete entries; the keys already done."""
        csv_size = self.csv_path.stat().st_size if self.csv_path.exists() else 0
        keys, good_bytes, csv_ok = [], 0, 0
        retry: dict[tuple, bool] = {}  # key -> its last entry asked for a rerun
        if self.path.exists():
            raw = self.path.read_bytes()
            pos = 0
            while True:
                nl = raw.find(b"\n", pos)
                if nl < 0:
                    break
                try:
                    e = json.loads(raw[pos:nl])
                    key, n = tuple(str(x) for x in e["key"]), int(e["csv_bytes"])
                except (ValueError, KeyError, TypeError):
                    break
                if n > csv_size or n < csv_ok:
                    break
                keys.append(key)
                retry[key] = bool(e.get("retry", False))
                csv_ok, pos = n, nl + 1
            good_bytes = pos
            with self.path.open("r+b") as f:
                f.truncate(good_bytes)
            if csv_size > csv_ok:
                with self.csv_path.open("r+b") as f:
                    f.truncate(csv_ok)
            again = {k for k, r in retry.items() if r}
            if again:  # steps that failed in transit: drop their rows, so that they run again
                return self._drop(again)
            return set(keys)
        if csv_size == 0:
            self.path.touch()
            return set()
        # A records.csv without a journal (copied, or from a run that lost it): keep the complete records
        # but drop the last view's, which a kill may have left part-written (it is simply run again).
        rows: list[list[str]] = []
        with self.csv_path.open(newline="") as f:
            try:
                for r in csv.reader(f):
                    rows.append(r)
            except csv.Error:  # a torn quoted field at the end
                pass
        if not rows or not rows[0]:
            self.csv_path.write_bytes(b"")
            self.path.touch()
            return set()
        header, body = rows[0], rows[1:]
        missing = [c for c in self.key_columns if c not in header]
        if missing:
            raise InvalidConfigError(f"{self.csv_path} has no column(s) {missing} (written by an older rotenv "
                                     f"version?); use another output folder")
        idx = [header.index(c) for c in self.key_columns]
        while body and len(body[-1]) != len(header):
            body.pop()
        if body:
            last = [body[-1][i] for i in idx]
            while body and [body[-1][i] for i in idx] == last:
                body.pop()
        return self._rewrite(header, body, idx)

    def _drop(self, keys: set[tuple]) -> set[tuple]:
        """Remove the rows of steps ``keys`` from the CSV and rewrite the journal with the others; the keys
        still done."""
        with self.csv_path.open(newline="") as f:
            rows = list(csv.reader(f))
        header, body = rows[0], rows[1:]
        idx = [header.index(c) for c in self.key_columns]
        body = [r for r in body if self.key_fn(*(r[i] for i in idx)) not in keys]
        return self._rewrite(header, body, idx)

    def _rewrite(self, header: list[str], body: list[list[str]], idx: list[int]) -> set[tuple]:
        """Write ``body`` (rows under ``header``; key columns at ``idx``) as the CSV, atomically, and a journal
        that lists every key in it as done; the keys."""
        tmp = self.csv_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(header)
            w.writerows(body)
        os.replace(tmp, self.csv_path)
        done = {self.key_fn(*(r[i] for i in idx)) for r in body}
        size = self.csv_path.stat().st_size
        with self.path.open("w") as f:
            for k in sorted(done):
                f.write(json.dumps({"key": list(k), "csv_bytes": size}) + "\n")
        return done

    def commit(self, key: tuple) -> None:
        """Record ``key`` as done; call it after the step's rows are appended to (and flushed into) the CSV."""
        self._append(key, retry=False)

    def commit_for_retry(self, key: tuple) -> None:
        """Record ``key`` as run but to be run again: its rows stay in the CSV for now, the next
        :meth:`recover` drops them and reports the step as not done (a model server was unreachable, say)."""
        self._append(key, retry=True)

    def _append(self, key: tuple, retry: bool) -> None:
        # a step with no rows (a frame without objects) before any was written: the CSV does not exist yet
        entry = {"key": list(key), "csv_bytes": self.csv_path.stat().st_size if self.csv_path.exists() else 0}
        if retry:
            entry["retry"] = True
        with self.path.open("a") as f:
            f.write(json.dumps(entry) + "\n")
            f.flush()
