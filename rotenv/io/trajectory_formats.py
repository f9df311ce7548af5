"""The per-format readers behind :func:`rotenv.io.trajectory.load_trajectory`: each reads one file into a
validated :class:`rotenv.io.trajectory_data.Trajectory` (seconds, radians, ``panda_joint1..7`` order).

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
"""
from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from rotenv.io.trajectory_data import N_JOINTS, Trajectory, TrajectoryError, build_trajectory
from rotenv.sim.robot import ARM_JOINTS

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


def load_csv(path: Path, time_unit: str | None) -> Trajectory:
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
    return build_trajectory(path, "csv", t, q, lambda k: f"line {line_of[k]}", f"column {t_col!r}",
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

def load_npz(path: Path, time_unit: str | None) -> Trajectory:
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
    return build_trajectory(path, "npz", t.astype(np.float64), q, lambda k: f"row {k}", f"field {t_key!r}",
                            [f"field '{q_key}[:, {j}]'" for j in range(N_JOINTS)], TIME_UNITS[unit],
                            f"arrays {t_key!r} [{unit}], {q_key!r}", exact)


# -- LeRobot Parquet -------------------------------------------------------------------------------------

def _parquet_times(path: Path, arrow_type, values: np.ndarray, rows: np.ndarray,
                   time_unit: str | None) -> tuple[np.ndarray, np.ndarray | None, str]:
    """The time column's values as ``(t, t_rel_exact, unit)`` for :func:`build_trajectory`. Numbers are in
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


def load_parquet(path: Path, time_unit: str | None, episode: int | None) -> Trajectory:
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
    return build_trajectory(path, "lerobot parquet", t, q, lambda k: f"row {rows[k]}",
                            f"column {PARQUET_TIME_COLUMN!r}",
                            [f"column '{PARQUET_STATE_COLUMN}[{j}]'" for j in range(N_JOINTS)], TIME_UNITS[unit],
                            extra, t_exact)
