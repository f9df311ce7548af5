"""Reconstructor protocol and the data it exchanges (DESIGN section 6).

A reconstructor sees one view (RGB, instance masks, point map, intrinsics) and returns, per object, a
canonical mesh (canonical frame: bbox-centred, +Z upright, inside [-0.5, 0.5]^3) and a camera-space
layout ``(R, t, s)`` with ``X = s * R @ C + t`` (OpenCV camera frame, metres).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
import trimesh


class ReconstructionFailed(RuntimeError):
    """A reconstructor could not produce a usable result for one object (the object becomes invalid)."""


@dataclass(frozen=True)
class ObjectTruth:
    """Simulator ground truth for one object, in the *current* camera frame."""

    name: str
    kind: str
    symmetry: str
    canonical_mesh: trimesh.Trimesh
    scale_m: float
    R_cam_obj: np.ndarray  # (3, 3)
    t_cam_obj: np.ndarray  # (3,) metres, canonical origin (bbox centre) in the camera frame


@dataclass(frozen=True)
class ReconInput:
    """One view as a reconstructor sees it. ``instance`` ids are 1..N; ``point_map_cam`` (H, W, 3) metres
    with z = 0 where the depth source gave nothing. ``truth``, ``R_cur_ref`` and ``t_cur_ref`` (the known
    camera motion, reference -> current: ``x_cur = R x_ref + t``) are there for the ground-truth-based
    reconstructors (``oracle``, ``prior_bias``); a real model must not read them."""

    rgb: np.ndarray
    depth_m: np.ndarray
    point_map_cam: np.ndarray
    instance: np.ndarray
    K: np.ndarray
    gravity_cam: np.ndarray
    truth: tuple[ObjectTruth, ...]
    R_cur_ref: np.ndarray
    t_cur_ref: np.ndarray

    def mask(self, i: int) -> np.ndarray:
        """(H, W) bool mask of object index i (instance id i + 1)."""
        return self.instance == i + 1

    def object_points(self, i: int) -> np.ndarray:
        """(M, 3) point-map points inside object i's mask with valid depth (camera frame, metres), in
        row-major pixel order."""
        return self._points_by_object.get(i + 1, np.empty((0, 3)))

    @cached_property
    def _points_by_object(self) -> dict[int, np.ndarray]:
        # one pass over the image for all objects (a mask per object costs a full-image compare each)
        inst = self.instance.ravel()
        pts = self.point_map_cam.reshape(-1, 3)
        idx = np.flatnonzero((inst > 0) & (pts[:, 2] > 0))
        ids = inst[idx]
        # a stable sort of small ids: as uint16 numpy radix-sorts them (same order, a fraction of the time)
        order = np.argsort(ids.astype(np.uint16) if ids.max(initial=0) < 65536 else ids, kind="stable")
        idx, ids = idx[order], ids[order]
        bounds = np.flatnonzero(np.diff(ids)) + 1
        return {int(g[0]): pts[j].astype(np.float64) for g, j in
                zip(np.split(ids, bounds), np.split(idx, bounds)) if len(g)}


@dataclass(frozen=True)
class ObjectRecon:
    canonical_mesh: trimesh.Trimesh
    R: np.ndarray  # (3, 3) camera <- canonical
    t: np.ndarray  # (3,) metres
    s: float       # metres (largest extent)

    def check(self) -> "ObjectRecon":
        """Raise :class:`ReconstructionFailed` on NaN, non-rotation R, non-positive scale or empty mesh."""
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64)
        if R.shape != (3, 3) or t.shape != (3,):
            raise ReconstructionFailed(f"layout shapes R {R.shape}, t {t.shape}; expected (3, 3) and (3,)")
        if not (np.isfinite(R).all() and np.isfinite(t).all() and np.isfinite(self.s)):
            raise ReconstructionFailed("layout contains NaN or inf")
        if not self.s > 0:
            raise ReconstructionFailed(f"scale {self.s} is not positive")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
            raise ReconstructionFailed("layout R is not a rotation matrix")
        mesh = self.canonical_mesh
        if mesh is None or len(mesh.faces) == 0 or not np.isfinite(mesh.vertices).all():
            raise ReconstructionFailed("canonical mesh is empty or not finite")
        return self

    def mesh_in_camera(self, R: np.ndarray | None = None) -> trimesh.Trimesh:
        """The mesh placed in the camera frame (with an optional replacement rotation, e.g. GAR's)."""
        R = self.R if R is None else R
        T = np.eye(4)
        T[:3, :3] = self.s * R
        T[:3, 3] = self.t
        return self.canonical_mesh.copy().apply_transform(T)


class Reconstructor(Protocol):
    name: str

    def reconstruct(self, inp: ReconInput, i: int) -> ObjectRecon:
        """Reconstruct object index i of the view; raise :class:`ReconstructionFailed` if it cannot."""
        ...
