"""Point-cloud primitives: Chamfer distance, bounding-box diagonal, surface sampling.

Chamfer convention (docs/conventions.md): symmetric, the average of the two directed means of nearest-
neighbour Euclidean (not squared) distances, ``CD(A, B) = (mean_a min_b |a-b| + mean_b min_a |a-b|) / 2``.
"""
from __future__ import annotations

import functools

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from rotenv.errors import RotenvInputError


def as_cloud(points: np.ndarray, name: str) -> np.ndarray:
    """``points`` as a float64 (N, 3) array with N >= 1 and finite values; ValueError naming ``name`` otherwise."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise RotenvInputError(f"{name} must be a non-empty (N, 3) point array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise RotenvInputError(f"{name} contains non-finite coordinates")
    return p


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance (metres) between point sets a (N, 3) and b (M, 3)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        raise RotenvInputError(f"chamfer_distance needs non-empty clouds, got {len(a)} and {len(b)} points")
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return float(0.5 * (d_ab.mean() + d_ba.mean()))


def bbox_diagonal(points: np.ndarray) -> float:
    """Length (metres) of the axis-aligned bounding-box diagonal of points (N, 3)."""
    p = np.asarray(points, dtype=np.float64)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def sample_surface(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> np.ndarray:
    """n points (n, 3) sampled uniformly (area-weighted) on the mesh surface, deterministic for a seed.

    The same algorithm as ``trimesh.sample.sample_surface`` written on the raw arrays: trimesh's cached
    properties hash the whole mesh on access, which cost more than the sampling on the env's hot path."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    if len(f) == 0:
        raise RotenvInputError("sample_surface needs a mesh with faces")
    tri = v[f]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    rng = np.random.default_rng(seed)
    face = rng.choice(len(f), size=n, p=area / area.sum())
    r = rng.random((n, 2))
    flip = r.sum(axis=1) > 1.0
    r[flip] = 1.0 - r[flip]
    return tri[face, 0] + r[:, :1] * e1[face] + r[:, 1:] * e2[face]


@functools.lru_cache(maxsize=256)  # <= 256 index sets, a few MB
def _subsample_indices(length: int, n: int, seed: int) -> np.ndarray:
    """Sorted row indices of :func:`subsample` (read-only; a pure function of its arguments, so cached:
    the step draws the same few (length, n, seed) sets many times, and a new Generator per draw cost more
    than the indexing)."""
    idx = np.sort(np.random.default_rng(seed).choice(length, n, replace=False))
    idx.flags.writeable = False
    return idx


def subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """At most n rows of points, drawn without replacement with a fixed seed (order-stable)."""
    if len(points) <= n:
        return points
    return points[_subsample_indices(len(points), int(n), int(seed))]
