"""The :class:`Trajectory` record of a recorded Franka arm trajectory, its error type, and the checks every
trajectory reader's frames pass.

A :class:`Trajectory` is ``time_s`` (T,) seconds from the first frame and ``q`` (T, 7) arm joint positions in
radians, in :data:`rotenv.sim.robot.ARM_JOINTS` order (``panda_joint1..7``).

Validation (:class:`TrajectoryError`, a ``ValueError`` naming the file and the line, row or field): a
missing column (the columns found and the accepted names are listed), a wrong joint count, a non-numeric,
NaN or infinite value, time not strictly increasing (duplicates included), fewer than 2 frames, a joint
outside the Panda's limits (:data:`rotenv.sim.robot.JOINT_LIMITS_RAD`; up to ``LIMIT_TOLERANCE_RAD``
beyond a limit is clipped onto it, which float32 logs need).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.sim.robot import ARM_JOINTS, JOINT_LIMITS_RAD

N_JOINTS = 7
#: Joint values this far (rad) beyond a limit are clipped onto it; further out is an error.
LIMIT_TOLERANCE_RAD = 1e-4


class TrajectoryError(RotenvInputError):
    """A malformed or unusable trajectory file; the message names the file and the line, row or field."""


@dataclass(frozen=True)
class Trajectory:
    """``time_s`` (T,) seconds since the first frame (strictly increasing, ``time_s[0] == 0``), ``q`` (T, 7)
    rad arm joints in ``panda_joint1..7`` order, ``source`` a description of where they came from
    (file, format, episode). ``start_time_s``: the first frame's time stamp as given in the file (s);
    ``frame_index`` (T,): each frame's index in the file's (episode's) frame sequence, kept by
    :func:`rotenv.io.trajectory.subsample`."""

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


def build_trajectory(path: Path, fmt: str, t_raw: np.ndarray, q: np.ndarray, where, time_field: str, joint_fields,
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
