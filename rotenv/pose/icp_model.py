"""The ``icp`` pose stage's model of one mesh: surface samples, visibility from a camera, and the mesh's own
symmetries.

A :class:`MeshModel` holds area-weighted samples of the scaled canonical mesh ``s C`` (metres, canonical
frame) with their unit face normals, and an open3d ``RaycastingScene`` of ``s C`` for exact closest points
and visibility rays. Poses ``(R, t)`` map it into the OpenCV camera frame (``X = R x + t``); the camera centre
in the canonical frame is ``-R^T t``. The functions take the open3d module as ``o3d`` (imported by the stage,
so the rest of rotenv works without open3d).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from rotenv import so3
from rotenv.errors import ReconstructionFailed
from rotenv.pose.hypotheses import group_rotations

_N_SYM = 150        # samples that test the mesh's symmetries
_SYM_TOL = 3e-3     # mean distance (x s) under which a rotation maps the mesh onto itself
_VIS_EPS = 2e-3     # a ray may stop this much (x s) short of a sample that still counts as seen


@dataclass
class MeshModel:
    """The ``icp`` stage's model of one scaled canonical mesh ``s C`` (metres, canonical frame)."""

    mesh: trimesh.Trimesh      # kept so id(mesh) stays unique while cached
    s: float
    points: np.ndarray         # (n, 3) samples of s * C
    normals: np.ndarray        # (n, 3) unit face normals
    scene: object              # open3d RaycastingScene of s * C (exact closest points)
    face_normals: np.ndarray   # (F, 3) unit normals of the scene's triangles
    grid: dict = field(default_factory=dict)  # cell size -> (lo, cell, dims, nearest sample per voxel)
    symmetry: tuple | None = None  # (discrete symmetries (K, 3, 3) incl. identity, axial about z), lazily


def build_model(o3d, mesh: trimesh.Trimesh, s: float, n: int, seed: int) -> MeshModel:
    """The model of ``s * mesh``: ``n`` area-weighted samples (seeded by ``seed``) with their unit face
    normals, and an open3d ``RaycastingScene`` of the scaled triangles (``o3d``: the open3d module). Raises
    :class:`ReconstructionFailed` for an empty, non-finite or zero-area mesh."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    if len(f) == 0 or not np.isfinite(v).all():
        raise ReconstructionFailed("pose stage icp: the canonical mesh is empty or not finite")
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    keep = area > 1e-12 * area.max() if area.max() > 0 else np.zeros(len(area), bool)
    if not keep.any():
        raise ReconstructionFailed("pose stage icp: the canonical mesh has zero area")
    tri, cross, area = tri[keep], cross[keep], area[keep]
    unit = cross / np.linalg.norm(cross, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(tri), size=n, p=area / area.sum())
    r = rng.random((n, 2))
    flip = r.sum(axis=1) > 1.0
    r[flip] = 1.0 - r[flip]
    pts = tri[face, 0] + r[:, :1] * (tri[face, 1] - tri[face, 0]) + r[:, 1:] * (tri[face, 2] - tri[face, 0])
    scene = o3d.t.geometry.RaycastingScene()
    vf = (s * tri.reshape(-1, 3)).astype(np.float32)
    scene.add_triangles(o3d.core.Tensor(vf), o3d.core.Tensor(np.arange(len(vf), dtype=np.uint32).reshape(-1, 3)))
    return MeshModel(mesh, float(s), s * pts, unit[face], scene, unit)


def visibility(o3d, model: MeshModel, R: np.ndarray, t: np.ndarray, n: int | None = None,
               split: bool = False):
    """(H, n) bool: sample j is seen by the camera at pose h, i.e. its normal faces the camera and the ray
    from the camera centre to it meets the mesh no earlier than it (open3d ray casting, cast for the
    facing samples only; self-occlusion by the object itself, not by other objects). ``R`` (H, 3, 3),
    ``t`` (H, 3); the first ``n`` samples (default all). ``split=True`` returns ``(facing, unoccluded)``
    instead, with back-facing samples counted unoccluded: the coarse pass re-tests facing every
    iteration (cheap) and keeps the occlusion test of the round's start. ``o3d``: the open3d module."""
    P, Nrm = model.points[:n], model.normals[:n]
    cam = -np.einsum("hji,hj->hi", R, t)                 # camera centres in the canonical frame
    d = P[None] - cam[:, None]                            # (H, n, 3)
    facing = np.einsum("hnj,nj->hn", d, Nrm) < 0.0
    unocc = np.ones_like(facing)
    hi, ni = np.nonzero(facing)
    if len(hi):
        dd = d[hi, ni]
        L = np.linalg.norm(dd, axis=1)
        rays = np.hstack([cam[hi], dd / L[:, None]]).astype(np.float32)
        hit = model.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        unocc[hi, ni] = hit >= L - _VIS_EPS * model.s
    if split:
        return facing, unocc
    vis = facing & unocc
    few = vis.sum(axis=1) < 3
    vis[few] = facing[few] if facing[few].sum() >= 3 else True  # degenerate views: fall back
    return vis


def image_centroid(o3d, model: MeshModel, R: np.ndarray, t: np.ndarray, n: int | None = None) -> np.ndarray:
    """(H, 3) canonical-frame centroid of the seen samples (and the (H, n) seen mask) weighted by their
    pixel density, as the point map samples the surface: ``cos(incidence) / range^2`` (a surface seen head-on
    and close gets more pixels). Matching it to the segment's centroid gives a hypothesis its starting translation."""
    P, Nrm = model.points[:n], model.normals[:n]
    vis = visibility(o3d, model, R, t, n)
    cam = -np.einsum("hji,hj->hi", R, t)
    d = P[None] - cam[:, None]
    r2 = np.einsum("hnj,hnj->hn", d, d)
    w = vis * np.maximum(-np.einsum("hnj,nj->hn", d, Nrm), 0.0) / (r2 * np.sqrt(r2))
    w_sum = w.sum(axis=1, keepdims=True)
    flat = w_sum[:, 0] <= 0
    w[flat], w_sum[flat] = 1.0, len(P)
    return np.matmul(w, P) / w_sum, vis


def visible(o3d, model: MeshModel, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points and normals of the samples seen at pose (R, t)."""
    vis = visibility(o3d, model, R[None], t[None])[0]
    return model.points[vis] @ R.T + t, model.normals[vis] @ R.T


def mesh_symmetry(o3d, model: MeshModel) -> tuple[np.ndarray, bool]:
    """The mesh's own rotational symmetries about the canonical origin: the rotations of the cube group
    that map it onto itself (mean exact distance of moved samples to the mesh under ``_SYM_TOL s``; a
    box has its half turns, a can its flips) and whether it is a solid of revolution about canonical z
    (tested at two turns that no polygonal section shares). Computed once per model."""
    if model.symmetry is None:
        P = model.points[:_N_SYM]
        def dist(S: np.ndarray) -> np.ndarray:  # (K, 3, 3) -> (K,) mean distance of S P to the mesh
            q = np.matmul(S, P.T).transpose(0, 2, 1).reshape(-1, 3).astype(np.float32)
            d = model.scene.compute_distance(o3d.core.Tensor(q)).numpy()
            return d.reshape(len(S), -1).mean(axis=1)
        G = group_rotations("cube")
        keep = dist(G) < _SYM_TOL * model.s
        keep[0] = True
        turns = Rotation.from_euler("z", [[37.0], [101.0]], degrees=True).as_matrix()
        model.symmetry = (G[keep], bool((dist(turns) < _SYM_TOL * model.s).all()))
    return model.symmetry


def nearest_equivalent(o3d, model: MeshModel, R: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """Of the rotations ``R S`` (S a symmetry of the mesh, a turn about z for a solid of revolution) that
    place the mesh identically, the one closest to ``R1``."""
    Ss, axial = mesh_symmetry(o3d, model)
    best, best_tr = R, -np.inf
    for S in Ss:
        Rs = R @ S
        if axial:  # the turn about z maximising trace(R1^T Rs Rz(a))
            M = R1.T @ Rs
            a = math.atan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1])
            Rs = Rs @ Rotation.from_euler("z", a).as_matrix()
        tr = float(np.trace(R1.T @ Rs))
        if tr > best_tr + 1e-12:
            best, best_tr = Rs, tr
    return so3.project(best)


__all__ = ["MeshModel", "build_model", "image_centroid", "mesh_symmetry", "nearest_equivalent", "visibility",
           "visible"]
