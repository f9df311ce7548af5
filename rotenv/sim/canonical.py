"""The canonical object frame, putting a mesh into it, and the symmetry labels about its Z axis.

Canonical frame (docs/conventions.md): origin at the centre of the axis-aligned bounding box, +Z = the
object's upright direction, mesh scaled so its largest extent is exactly 1 (inside [-0.5, 0.5]^3). The
physical mesh is ``scale_m * canonical``, so ``scale_m`` is the largest extent in metres: the ``s`` of a
layout ``(R, t, s)``.

Symmetry (:data:`SYMMETRIES`) says which rotations about canonical Z map the shape onto itself, so metrics
can tell what a point-based pose stage (ICP) cannot see. A box with distinct side lengths is ``"z2"``
(a half turn maps it onto itself), not ``"none"``.
"""
from __future__ import annotations

import numpy as np
import trimesh

from rotenv.errors import UnknownNameError

SYMMETRIES: dict[str, str] = {
    "none": "no rotation about canonical Z maps the shape onto itself",
    "z2": "a half turn about canonical Z maps the shape onto itself (a box with distinct sides)",
    "axial_z": "every rotation about canonical Z maps the shape onto itself (solids of revolution)",
}
UP_AXES = ("z", "-z", "y", "-y", "x", "-x")


def symmetric_yaw_angles_rad(symmetry: str) -> np.ndarray | None:
    """Rotations about canonical Z (rad) that leave the shape unchanged; None for a continuous family."""
    if symmetry not in SYMMETRIES:
        raise UnknownNameError("symmetry", symmetry, SYMMETRIES)
    return {"none": np.zeros(1), "z2": np.array([0.0, np.pi]), "axial_z": None}[symmetry]


_UP_ROTATIONS = {
    "z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),   # +90 deg about X: +Y -> +Z
    "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),   # -90 deg about Y: +X -> +Z
    "-x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
}


def canonical_transform(mesh: trimesh.Trimesh, up_axis: str = "z") -> tuple[np.ndarray, float]:
    """(4x4 similarity taking mesh coordinates to the canonical frame, largest extent in mesh units)."""
    if up_axis not in _UP_ROTATIONS:
        raise UnknownNameError("up axis", up_axis, UP_AXES)
    R = _UP_ROTATIONS[up_axis]
    v = np.asarray(mesh.vertices, dtype=np.float64) @ R.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    scale = float((hi - lo).max())
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"mesh has no extent (bounds {lo}..{hi}); cannot canonicalise it")
    T = np.eye(4)
    T[:3, :3] = R / scale
    T[:3, 3] = -0.5 * (lo + hi) / scale
    return T, scale


def canonicalize(mesh: trimesh.Trimesh, up_axis: str = "z") -> tuple[trimesh.Trimesh, float]:
    """(canonical copy of mesh, scale) with ``mesh ~ scale * canonical`` after the up-axis rotation.

    up_axis: which mesh axis points up ("z", "y" for glTF-style files, or "x", with an optional "-").
    The scale is in the mesh's own units (metres for procedural kinds). Flips winding if inside-out.
    """
    T, scale = canonical_transform(mesh, up_axis)
    out = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) @ T[:3, :3].T + T[:3, 3],
                          np.array(mesh.faces, dtype=np.int64), process=False)
    # exact centring and unit extent, free of the rounding of the matrix product
    lo, hi = out.vertices.min(axis=0), out.vertices.max(axis=0)
    out.vertices = (out.vertices - 0.5 * (lo + hi)) / (hi - lo).max()
    if out.is_watertight and out.volume < 0:
        out.invert()
    return out, scale
