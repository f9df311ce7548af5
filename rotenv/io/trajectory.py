"""Recorded Franka arm trajectories for replay (``control="joints"``): :func:`load_trajectory` reads one from a
file, :func:`subsample` thins it.

The result is a :class:`rotenv.io.trajectory_data.Trajectory`: ``time_s`` (T,) seconds from the first frame
and ``q`` (T, 7) arm joint positions in radians, in :data:`rotenv.sim.robot.ARM_JOINTS` order
(``panda_joint1..7``). The format comes from the file's suffix (:data:`FORMATS`): CSV, NPZ or LeRobot-style
Parquet, with the schemas of :mod:`rotenv.io.trajectory_formats`. Malformed content raises
:class:`rotenv.io.trajectory_data.TrajectoryError`, a ``ValueError`` naming the file and the line, row or field.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rotenv.io.trajectory_data import Trajectory, TrajectoryError
from rotenv.io.trajectory_formats import TIME_UNITS, load_csv, load_npz, load_parquet

FORMATS = {".csv": "csv", ".txt": "csv", ".npz": "npz", ".parquet": "parquet", ".pq": "parquet"}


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
    """Read a trajectory file (format from its suffix; schemas in :mod:`rotenv.io.trajectory_formats`).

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
        return load_csv(path, time_unit)
    if fmt == "npz":
        return load_npz(path, time_unit)
    return load_parquet(path, time_unit, episode)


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
