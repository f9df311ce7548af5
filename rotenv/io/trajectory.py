"""Recorded Franka arm trajectories: load, validate and subsample them for replay (``control="joints"``).

A :class:`Trajectory` is ``time_s`` (T,) seconds from the first frame and ``q`` (T, 7) arm joint positions in
radians, in :data:`rotenv.sim.robot.ARM_JOINTS` order (``panda_joint1..7``). :func:`load_trajectory` reads

CSV (``.csv``, ``.txt``) — one header row, one row per frame; ``#`` comment lines and blank lines are skipped
(line numbers in errors are 1-based lines of the file, comments included). Columns are found by name
(surrounding spaces ignored); every other column (finger joints, velocities, efforts, ...) is ignored.

* time, first match wins: ``time_s``, ``time``, ``timestamp`` (seconds); ``%time`` (nanoseconds, what
  ``rostopic echo -p /joint_states`` writes for franka_ros); ``field.header.stamp`` (nanoseconds);
  ``duration`` (milliseconds, libfranka's ``logToCSV`` before 0.14). When the file has libfranka's
  ``state.q[i]`` joint columns, its ``time`` column is milliseconds (libfranka >= 0.14 ``logToCSV``).
  ``time_unit=`` overrides all of this.
* joints, the first complete set wins: ``panda_joint1..7``; ``q0..q6``; ``position_0..6``;
  ``field.position0..6`` (franka_ros ``rostopic echo -p``; when ``field.name0..`` columns name the joints,
  the positions are matched to ``panda_joint1..7`` by those names); ``q[0]..q[6]`` and ``state.q[0]..[6]``
  (libfranka ``logToCSV``); ``field.q0..6`` (franka_ros ``FrankaState``, ``rostopic echo -p
  /franka_state_controller/franka_states``). Joint indices in these sets count from 0, as libfranka and
  franka_ros write them; a 1-based set such as ``q1..q7`` is refused with a message that says so
  (``panda_joint1..7`` is the 1-based set).

NPZ (``.npz``) — arrays ``time_s`` (seconds) or ``t`` (seconds), and ``q`` or ``joint_positions``, shape
(T, 7), or (T, 9) with the two finger joints last (franka_ros ``joint_states`` order; they are dropped).

Parquet (``.parquet``, ``.pq``), LeRobot-style — columns ``timestamp`` (seconds within the episode; a
date-time or duration column, e.g. Arrow ``timestamp[us]``, is read as such, its time since the first frame) and
``observation.state`` (a list per row whose first 7 entries are the arm joints; the rest, e.g. the gripper,
is ignored); an optional ``episode_index`` column selects one episode with ``episode=`` (default: the first
in the file).

Validation (:class:`TrajectoryError`, a ``ValueError`` naming the file and the line, row or field): a
missing column (the columns found and the accepted names are listed), a wrong joint count, a non-numeric,
NaN or infinite value, time not strictly increasing (duplicates included), fewer than 2 frames, a joint
outside the Panda's limits (:data:`rotenv.sim.robot.JOINT_LIMITS_RAD`; up to ``LIMIT_TOLERANCE_RAD``
beyond a limit is clipped onto it, which float32 logs need).
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.sim.robot import ARM_JOINTS, JOINT_LIMITS_RAD

N_JOINTS = 7
#: Joint values this far (rad) beyond a limit are clipped onto it; further out is an error.
LIMIT_TOLERANCE_RAD = 1e-4
FORMATS = {".csv": "csv", ".txt": "csv", ".npz": "npz", ".parquet": "parquet", ".pq": "parquet"}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

#: CSV time columns, in order of preference: (name, unit).
CSV_TIME_COLUMNS: tuple[tuple[str, str], ...] = (
    ("time_s", "s"), ("time", "s"), ("timestamp", "s"), ("%time", "ns"), ("field.header.stamp", "ns"),
    ("duration", "ms"))
#: CSV joint column schemes indexed from 0 (how libfranka and franka_ros number the joints): name -> a
#: template of the column name for joint index i
CSV_ZERO_BASED_TEMPLATES: dict[str, str] = {
    "q": "q{}",
    "position_": "position_{}",
    "field.position": "field.position{}",
    "libfranka q[i]": "q[{}]",
    "libfranka state.q[i]": "state.q[{}]",
    "field.q": "field.q{}",  # franka_ros FrankaState (rostopic echo -p .../franka_states)
}
#: CSV joint column schemes, in order of preference: name -> the 7 column names.
CSV_JOINT_SCHEMES: dict[str, tuple[str, ...]] = {
    "panda_joint": ARM_JOINTS,
    **{k: tuple(t.format(i) for i in range(N_JOINTS)) for k, t in CSV_ZERO_BASED_TEMPLATES.items()},
}
_INT_RE = re.compile(r"^[+-]?\d+$")
NPZ_TIME_KEYS = ("time_s", "t")
NPZ_JOINT_KEYS = ("q", "joint_positions")
PARQUET_TIME_COLUMN = "timestamp"
PARQUET_STATE_COLUMN = "observation.state"
PARQUET_EPISODE_COLUMN = "episode_index"


class TrajectoryError(RotenvInputError):
    """A malformed or unusable trajectory file; the message names the file and the line, row or field."""


@dataclass(frozen=True)
class Trajectory:
    """``time_s`` (T,) seconds since the first frame (strictly increasing, ``time_s[0] == 0``), ``q`` (T, 7)
    rad arm joints in ``panda_joint1..7`` order, ``source`` a description of where they came from
    (file, format, episode). ``start_time_s``: the first frame's time stamp as given in the file (s);
    ``frame_index`` (T,): each frame's index in the file's (episode's) frame sequence, kept by
    :func:`subsample`."""

    time_s: np.ndarray
    q: np.ndarray
    source: str
    start_time_s: float = 0.0
    frame_index: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.array(self.time_s, dtype=np.float64).reshape(-1)
        q = np.array(self.q, dtype=np.float64)
        if q.shape != (len(t), N_JOINTS):
            raise TrajectoryError(f"{self.source}: q has shape {q.shape}; expected ({len(t)}, {N_JOINTS}) "
                                  f"for {len(t)} time stamps")
        fi = np.arange(len(t)) if self.frame_index is None else np.array(self.frame_index, dtype=np.int64).reshape(-1)
        if fi.shape != t.shape:
            raise TrajectoryError(f"{self.source}: frame_index has {len(fi)} entries for {len(t)} frames")
        for a in (t, q, fi):
            a.setflags(write=False)
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "frame_index", fi)

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])


# -- validation shared by the formats -------------------------------------------------------------------

def _validate(path: Path, t: np.ndarray, q: np.ndarray, where, time_field: str, joint_fields) -> np.ndarray:
    """Check finiteness, time order, frame count and joint limits. ``where(k)`` names frame k's line or
    row; ``joint_fields[j]`` names joint j's column/field. Returns q clipped onto the limits."""
    for k in range(len(t)):
        if not np.isfinite(t[k]):
            raise TrajectoryError(f"{path}: {where(k)}: {time_field} is {t[k]}; expected a finite time")
        bad = np.flatnonzero(~np.isfinite(q[k]))
        if len(bad):
            j = bad[0]
            raise TrajectoryError(f"{path}: {where(k)}: {joint_fields[j]} is {q[k, j]}; expected a finite "
                                  f"joint position in radians")
    if len(t) < 2:
        raise TrajectoryError(f"{path}: {len(t)} frame(s); a trajectory needs at least 2")
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if len(bad):
        k = bad[0] + 1
        what = "repeats" if dt[k - 1] == 0 else "goes back from"
        raise TrajectoryError(f"{path}: {where(k)}: {time_field} = {float(t[k])!r} {what} the previous frame's "
                              f"{float(t[k - 1])!r} ({where(k - 1)}); time must be strictly increasing")
    lo, hi = JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1]
    out = (q < lo - LIMIT_TOLERANCE_RAD) | (q > hi + LIMIT_TOLERANCE_RAD)
    if out.any():
        k, j = np.argwhere(out)[0]
        field = joint_fields[j] if ARM_JOINTS[j] in joint_fields[j] else f"{joint_fields[j]} ({ARM_JOINTS[j]})"
        raise TrajectoryError(
            f"{path}: {where(k)} (frame {k}): {field} = {q[k, j]:.6f} rad is outside "
            f"the Panda's limits [{lo[j]}, {hi[j]}] rad (franka_description); is it in degrees, or a "
            f"different joint order?")
    return np.clip(q, lo, hi)


def _finish(path: Path, fmt: str, t_raw: np.ndarray, q: np.ndarray, where, time_field: str, joint_fields,
            unit_scale: float, extra: str = "", t_rel_exact: np.ndarray | None = None) -> Trajectory:
    """Validate and build. ``t_rel_exact``: time since the first frame in the file's unit, computed exactly
    (integer epoch stamps in ns lose up to 128 ns as float64)."""
    t = np.asarray(t_raw, dtype=np.float64)
    if t_rel_exact is None:
        q = _validate(path, t, np.asarray(q, dtype=np.float64), where, time_field, joint_fields)
        t_rel = t - t[0]
    else:  # order checks on the exact differences (messages then give times since the first frame)
        t_rel = np.asarray(t_rel_exact, dtype=np.float64)
        q = _validate(path, t_rel, np.asarray(q, dtype=np.float64), where,
                      f"{time_field} (since the first frame)", joint_fields)
    src = f"{path} ({fmt}{', ' + extra if extra else ''})"
    return Trajectory(time_s=t_rel * unit_scale, q=q, source=src, start_time_s=float(t[0] * unit_scale))


# -- CSV -----------------------------------------------------------------------------------------------

def _accepted_csv_names() -> str:
    times = ", ".join(f"{n} [{u}]" for n, u in CSV_TIME_COLUMNS)
    joints = "; ".join(f"{s[0]}..{s[-1]}" for s in CSV_JOINT_SCHEMES.values())
    return f"time columns: {times}; joint columns (all 7 of one set): {joints}"


def _pick_joint_columns(path: Path, header: list[str], header_line: int, first_row: list[str] | None,
                        first_line: int | None) -> tuple[list[int], list[str]]:
    """Column indices and names of the 7 arm joints: the first complete scheme of CSV_JOINT_SCHEMES."""
    cols = {name: i for i, name in enumerate(header)}
    partial: list[tuple[int, tuple[str, ...]]] = []
    for scheme, names in CSV_JOINT_SCHEMES.items():
        present = [n for n in names if n in cols]
        if len(present) < N_JOINTS:
            if present:
                partial.append((len(present), names))
            continue
        if scheme == "field.position" and first_row is not None and "field.name0" in cols:
            # rostopic echo -p: positions follow the message's joint names; match them by name
            msg_names = []
            while f"field.name{len(msg_names)}" in cols:
                c = cols[f"field.name{len(msg_names)}"]
                msg_names.append(first_row[c].strip() if c < len(first_row) else "")
            if all(j in msg_names for j in ARM_JOINTS):
                chosen = [f"field.position{msg_names.index(j)}" for j in ARM_JOINTS]
                missing = [c for c in chosen if c not in cols]
                if missing:
                    raise TrajectoryError(f"{path}: line {first_line}: the field.name columns name the arm joints, "
                                          f"but the header (line {header_line}) lacks {', '.join(missing)}")
                return [cols[c] for c in chosen], chosen
        return [cols[n] for n in names], list(names)
    for scheme, template in CSV_ZERO_BASED_TEMPLATES.items():
        one_based = [template.format(i) for i in range(1, N_JOINTS + 1)]
        if all(c in cols for c in one_based):  # e.g. q1..q7: numbered from 1, which no Franka export does
            zero_based = CSV_JOINT_SCHEMES[scheme]
            raise TrajectoryError(
                f"{path}: line {header_line}: joint columns {one_based[0]}..{one_based[-1]} are numbered from 1, "
                f"but {zero_based[0]}..{zero_based[-1]} (numbered from 0, as libfranka and franka_ros write them) "
                f"are expected, and {zero_based[0]} is missing; renumber them from 0 ({one_based[0]} -> "
                f"{zero_based[0]}, ..., {one_based[-1]} -> {zero_based[-1]}) or rename them panda_joint1..panda_joint7 "
                f"(franka_description's names, numbered from 1). Columns found: {', '.join(header)}")
    if partial:  # some joint columns but not 7: the wrong joint count
        n, names = max(partial, key=lambda p: p[0])
        missing = [c for c in names if c not in cols]
        raise TrajectoryError(
            f"{path}: line {header_line}: the header has {n} of the {N_JOINTS} arm joint columns "
            f"{names[0]}..{names[-1]} (missing {', '.join(missing)}); expected all 7 Panda arm joints. "
            f"Columns found: {', '.join(header)}")
    raise TrajectoryError(
        f"{path}: line {header_line}: no arm joint columns. Columns found: {', '.join(header)}. "
        f"Accepted {_accepted_csv_names()}")


def _load_csv(path: Path, time_unit: str | None) -> Trajectory:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise TrajectoryError(f"{path}: not a UTF-8 text file ({e}); expected a CSV with a header row") from e
    lines = text.splitlines()
    records: list[tuple[int, list[str]]] = []  # (1-based line number, fields)
    reader = csv.reader(lines)
    for fields in reader:
        line_no = reader.line_num
        if not fields or all(not f.strip() for f in fields):
            continue
        if fields[0].lstrip().startswith("#"):
            continue
        records.append((line_no, [f.strip() for f in fields]))
    if not records:
        raise TrajectoryError(f"{path}: empty file; expected a header row and one row per frame")
    header_line, header = records[0]
    rows = records[1:]
    if header and all(_is_number(h) for h in header if h):
        raise TrajectoryError(f"{path}: line {header_line}: the first row is numbers, not a header; expected "
                              f"column names ({_accepted_csv_names()})")
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise TrajectoryError(f"{path}: line {header_line}: duplicate column name(s) {', '.join(dup)}")

    cols = {name: i for i, name in enumerate(header)}
    joint_idx, joint_names = _pick_joint_columns(path, header, header_line, rows[0][1] if rows else None,
                                                 rows[0][0] if rows else None)
    libfranka = any(n.startswith("state.q[") for n in joint_names)
    t_col = None
    for name, unit in CSV_TIME_COLUMNS:
        if name in cols:
            t_col, t_unit = name, ("ms" if (libfranka and name == "time") else unit)
            break
    if t_col is None:
        raise TrajectoryError(
            f"{path}: line {header_line}: no time column. Columns found: {', '.join(header)}. "
            f"Accepted {_accepted_csv_names()}")
    if time_unit is not None:
        t_unit = time_unit
    t_i = cols[t_col]

    need = max([t_i, *joint_idx]) + 1
    t = np.empty(len(rows))
    t_text: list[str] = []
    q = np.empty((len(rows), N_JOINTS))
    line_of = [ln for ln, _ in rows]
    for k, (ln, f) in enumerate(rows):
        if len(f) < need:
            raise TrajectoryError(f"{path}: line {ln}: {len(f)} fields, but the header (line {header_line}) has "
                                  f"{len(header)} columns and {header[need - 1]!r} is column {need}")
        t[k] = _number(path, ln, t_col, f[t_i])
        t_text.append(f[t_i])
        for j, (ci, name) in enumerate(zip(joint_idx, joint_names)):
            q[k, j] = _number(path, ln, name, f[ci])
    t_exact = None
    if t_text and all(_INT_RE.match(x) for x in t_text):  # integer stamps (ns epoch): exact differences
        t0 = int(t_text[0])
        t_exact = np.array([int(x) - t0 for x in t_text], dtype=np.float64)
    extra = f"time column {t_col!r} in {t_unit}, joints {joint_names[0]}..{joint_names[-1]}"
    return _finish(path, "csv", t, q, lambda k: f"line {line_of[k]}", f"column {t_col!r}",
                   [f"column {n!r}" for n in joint_names], TIME_UNITS[t_unit], extra, t_exact)


def _is_number(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _number(path: Path, line: int, column: str, text: str) -> float:
    if text == "":
        raise TrajectoryError(f"{path}: line {line}: column {column!r} is empty; expected a number")
    try:
        v = float(text)
    except ValueError:
        raise TrajectoryError(f"{path}: line {line}: column {column!r} is {text!r}, not a number") from None
    if not math.isfinite(v):
        raise TrajectoryError(f"{path}: line {line}: column {column!r} is {text!r}; expected a finite number")
    return v


# -- NPZ -----------------------------------------------------------------------------------------------

def _load_npz(path: Path, time_unit: str | None) -> Trajectory:
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as e:  # noqa: BLE001  (zipfile/pickle errors of a damaged file)
        raise TrajectoryError(f"{path}: not a readable .npz archive ({type(e).__name__}: {e})") from e
    with z:
        keys = list(z.files)
        t_key = next((k for k in NPZ_TIME_KEYS if k in keys), None)
        q_key = next((k for k in NPZ_JOINT_KEYS if k in keys), None)
        missing = []
        if t_key is None:
            missing.append(f"a time array ({' or '.join(NPZ_TIME_KEYS)}, seconds)")
        if q_key is None:
            missing.append(f"a joint array ({' or '.join(NPZ_JOINT_KEYS)}, shape (T, 7))")
        if missing:
            raise TrajectoryError(f"{path}: missing {' and '.join(missing)}; arrays found: "
                                  f"{', '.join(keys) if keys else '(none)'}")
        t = np.asarray(z[t_key])
        q = np.asarray(z[q_key])
    if t.ndim != 1:
        raise TrajectoryError(f"{path}: field {t_key!r} has shape {t.shape}; expected (T,) time stamps")
    if q.ndim != 2 or q.shape[1] not in (N_JOINTS, N_JOINTS + 2):
        raise TrajectoryError(f"{path}: field {q_key!r} has shape {q.shape}; expected (T, 7) arm joint positions "
                              f"(or (T, 9) with the two finger joints last)")
    if len(q) != len(t):
        raise TrajectoryError(f"{path}: field {q_key!r} has {len(q)} rows but {t_key!r} has {len(t)} time stamps")
    for name, a in ((t_key, t), (q_key, q)):
        if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
            raise TrajectoryError(f"{path}: field {name!r} has dtype {a.dtype}; expected real numbers")
    q = q[:, :N_JOINTS]
    unit = time_unit or "s"
    exact = (t.astype(np.int64) - np.int64(t[0])) if np.issubdtype(t.dtype, np.integer) and len(t) else None
    return _finish(path, "npz", t.astype(np.float64), q, lambda k: f"row {k}", f"field {t_key!r}",
                   [f"field '{q_key}[:, {j}]'" for j in range(N_JOINTS)], TIME_UNITS[unit],
                   f"arrays {t_key!r} [{unit}], {q_key!r}", exact)


# -- LeRobot Parquet -------------------------------------------------------------------------------------

def _parquet_times(path: Path, arrow_type, values: np.ndarray, rows: np.ndarray,
                   time_unit: str | None) -> tuple[np.ndarray, np.ndarray | None, str]:
    """The time column's values as ``(t, t_rel_exact, unit)`` for :func:`_finish`. Numbers are in
    ``time_unit`` (default seconds). A date-time (Arrow ``timestamp``, numpy ``datetime64``) or a duration
    (``duration`` / ``timedelta64``) column is converted to integer nanoseconds (``unit "ns"``) with exact
    differences from the first frame, so ``time_s`` is seconds since the first frame whatever its resolution;
    ``time_unit`` does not apply to it. ``rows[k]`` is value k's row in the file (for the messages)."""
    col = f"column {PARQUET_TIME_COLUMN!r}"
    if values.dtype.kind in "mM":  # datetime64 / timedelta64
        if time_unit is not None:
            raise TrajectoryError(f"{path}: {col} is {arrow_type} (a date-time or duration, its unit is its own); "
                                  f"time_unit={time_unit!r} applies to numeric time columns only")
        nat = np.flatnonzero(np.isnat(values))
        if len(nat):
            raise TrajectoryError(f"{path}: row {rows[nat[0]]}: {col} is null (NaT); expected a time stamp")
        ns = values.astype("datetime64[ns]" if values.dtype.kind == "M" else "timedelta64[ns]").astype(np.int64)
        exact = (ns - ns[0]).astype(np.float64) if len(ns) else None
        return ns.astype(np.float64), exact, "ns"
    bad = TrajectoryError(f"{path}: {col} has type {arrow_type}; expected seconds since any origin (a number), "
                          f"a timestamp or a duration")
    if values.dtype.kind == "b":
        raise bad
    try:
        return np.asarray(values, dtype=np.float64), None, time_unit or "s"
    except (TypeError, ValueError):
        raise bad from None


def _load_parquet(path: Path, time_unit: str | None, episode: int | None) -> Trajectory:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as e:  # noqa: BLE001  (pyarrow raises ArrowInvalid / OSError for damaged files)
        raise TrajectoryError(f"{path}: not a readable Parquet file ({type(e).__name__}: {e})") from e
    names = table.column_names
    missing = [c for c in (PARQUET_TIME_COLUMN, PARQUET_STATE_COLUMN) if c not in names]
    if missing:
        raise TrajectoryError(
            f"{path}: missing column(s) {', '.join(repr(c) for c in missing)}; columns found: {', '.join(names)}. "
            f"Expected LeRobot-style columns {PARQUET_TIME_COLUMN!r} (seconds), {PARQUET_STATE_COLUMN!r} (a list "
            f"per frame whose first 7 entries are the arm joints) and optionally {PARQUET_EPISODE_COLUMN!r}")
    t_all = table.column(PARQUET_TIME_COLUMN).to_numpy(zero_copy_only=False)
    states = table.column(PARQUET_STATE_COLUMN).to_pylist()
    rows = np.arange(len(t_all))
    extra = ""
    if PARQUET_EPISODE_COLUMN in names:
        ep_all = np.asarray(table.column(PARQUET_EPISODE_COLUMN).to_numpy(zero_copy_only=False))
        available = list(dict.fromkeys(ep_all.tolist()))  # order of first appearance
        if not available:
            raise TrajectoryError(f"{path}: no rows; a trajectory needs at least 2 frames")
        if episode is None:
            episode = available[0]
        if episode not in available:
            shown = ", ".join(str(e) for e in available[:50]) + (" ..." if len(available) > 50 else "")
            raise TrajectoryError(f"{path}: episode {episode!r} is not in column {PARQUET_EPISODE_COLUMN!r}; "
                                  f"episodes in the file: {shown}")
        rows = np.flatnonzero(ep_all == episode)
        extra = f"episode {episode} of {len(available)}"
    elif episode is not None:
        raise TrajectoryError(f"{path}: episode={episode!r} asked for, but the file has no "
                              f"{PARQUET_EPISODE_COLUMN!r} column (columns: {', '.join(names)})")
    t, t_exact, unit = _parquet_times(path, table.schema.field(PARQUET_TIME_COLUMN).type, t_all[rows], rows,
                                      time_unit)
    q = np.empty((len(rows), N_JOINTS))
    for k, r in enumerate(rows):
        s = states[r]
        if s is None:
            raise TrajectoryError(f"{path}: row {r}: {PARQUET_STATE_COLUMN!r} is null; expected a list of >= 7 "
                                  f"joint positions")
        try:
            s = np.asarray(s, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as e:
            raise TrajectoryError(f"{path}: row {r}: {PARQUET_STATE_COLUMN!r} = {s!r} is not a list of numbers") from e
        if len(s) < N_JOINTS:
            raise TrajectoryError(f"{path}: row {r}: {PARQUET_STATE_COLUMN!r} has {len(s)} entries; expected at "
                                  f"least 7 (the arm joints panda_joint1..7 first)")
        q[k] = s[:N_JOINTS]
    return _finish(path, "lerobot parquet", t, q, lambda k: f"row {rows[k]}", f"column {PARQUET_TIME_COLUMN!r}",
                   [f"column '{PARQUET_STATE_COLUMN}[{j}]'" for j in range(N_JOINTS)], TIME_UNITS[unit], extra,
                   t_exact)


# -- public API ----------------------------------------------------------------------------------------

def _trajectory_files_in(folder: Path, limit: int = 5) -> str:
    """The trajectory files in ``folder`` and its subfolders one level down (the first ``limit`` found), for a
    message; never a walk of a whole tree (``rotenv replay ~`` must answer at once)."""
    import itertools

    def candidates():
        for p in folder.iterdir():
            if p.is_dir():
                yield from p.iterdir()
            else:
                yield p

    try:
        found = sorted(str(p) for p in itertools.islice(
            (p for p in candidates() if p.suffix.lower() in FORMATS and p.is_file()), limit + 1))
    except OSError:  # unreadable folders: say nothing about their content
        found = []
    if not found:
        return "it holds no such file"
    more = " ..." if len(found) > limit else ""
    return "files there: " + ", ".join(found[:limit]) + more


def load_trajectory(path: str | Path, *, episode: int | None = None, time_unit: str | None = None) -> Trajectory:
    """Read a trajectory file (format from its suffix; see the module docstring for the schemas).

    ``episode``: LeRobot Parquet only, the ``episode_index`` to replay (default: the first in the file).
    ``time_unit``: ``"s"``, ``"ms"``, ``"us"`` or ``"ns"`` to override the time column's unit.
    Raises :class:`TrajectoryError` (a ``ValueError``) for malformed content, ``FileNotFoundError`` for a
    missing file.
    """
    path = Path(path)
    if time_unit is not None and time_unit not in TIME_UNITS:
        raise TrajectoryError(f"time_unit {time_unit!r} unknown; expected one of {', '.join(TIME_UNITS)}")
    if path.is_dir():
        raise TrajectoryError(f"{path} is a folder; expected a trajectory file ({', '.join(sorted(FORMATS))}: CSV, "
                              f"NPZ or LeRobot-style Parquet); {_trajectory_files_in(path)}")
    if not path.exists():
        raise FileNotFoundError(f"no trajectory file at {path}")
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise TrajectoryError(f"{path}: unknown trajectory format {path.suffix!r}; expected one of "
                              f"{', '.join(sorted(FORMATS))} (CSV, NPZ or LeRobot-style Parquet)")
    if fmt != "parquet" and episode is not None:
        raise TrajectoryError(f"{path}: episode={episode!r} applies to LeRobot Parquet files only")
    if fmt == "csv":
        return _load_csv(path, time_unit)
    if fmt == "npz":
        return _load_npz(path, time_unit)
    return _load_parquet(path, time_unit, episode)


def subsample(traj: Trajectory, every_n: int | None = None, max_frames: int | None = None) -> Trajectory:
    """Keep every ``every_n``-th frame (from the first), or at most ``max_frames`` frames evenly spread over
    the whole trajectory (first and last included). The first frame is always kept; ``frame_index`` and
    ``time_s`` keep their original values."""
    if (every_n is None) == (max_frames is None):
        raise TrajectoryError(f"subsample needs exactly one of every_n or max_frames, got every_n={every_n!r}, "
                              f"max_frames={max_frames!r}")
    n = len(traj)
    if every_n is not None:
        if not (isinstance(every_n, (int, np.integer)) and every_n >= 1):
            raise TrajectoryError(f"every_n must be an integer >= 1, got {every_n!r}")
        idx = np.arange(0, n, int(every_n))
    else:
        if not (isinstance(max_frames, (int, np.integer)) and max_frames >= 1):
            raise TrajectoryError(f"max_frames must be an integer >= 1, got {max_frames!r}")
        if max_frames >= n:
            idx = np.arange(n)
        elif max_frames == 1:
            idx = np.array([0])
        else:
            idx = np.unique(np.round(np.linspace(0, n - 1, int(max_frames))).astype(int))
    return Trajectory(time_s=traj.time_s[idx], q=traj.q[idx], source=traj.source, start_time_s=traj.start_time_s,
                      frame_index=traj.frame_index[idx])
