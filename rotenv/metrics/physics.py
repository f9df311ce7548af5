"""Physical plausibility: inter-object penetration between reconstructed meshes (DESIGN section 5).

Definition (the paper leaves the "normalised penetration fraction" phi_ij open; this module fixes it):

* Every mesh is replaced by its convex hull ``H_i`` (scipy/qhull on its vertices). All meshes of one call
  must be in one frame (a camera frame), in metres. Non-convex objects (bowls, mugs) are thereby filled in:
  an object resting inside a bowl counts as penetrating it.
* ``d_ij`` = the penetration depth of ``H_i`` and ``H_j``: the length of the shortest translation of one
  hull that makes the two interiors disjoint, ``d = min_{|n|=1} [max_{a in H_i} n.a - min_{b in H_j} n.b]``,
  i.e. the distance from the origin to the boundary of the Minkowski difference ``H_i - H_j``; 0 when
  they are disjoint or only touch.
* ``phi_ij = d_ij / min(L_i, L_j)`` with ``L_i`` the diameter of ``H_i`` (largest distance between two of
  its points, metres). For a box it is the space diagonal, i.e. its bounding-box diagonal in its own frame.
  The camera-frame axis-aligned bounding-box diagonal was not used on purpose: it changes when the camera
  rotates, so the same scene would score differently in the reference and the rotated view.
* ``PenRate = mean over valid pairs i < j of [phi_ij > tau]``, ``tau = DEFAULT_PEN_THRESHOLD = 0.02``.

How ``d`` is computed, and why not with FCL's contact depth: python-fcl 0.7's ``collide`` on two
``fcl.Convex`` (default libccd solver) reports a penetration depth along a direction that is not the
minimal one (libccd's MPR, not EPA): exact for two boxes offset along a face normal, but up to ~2x too deep
for general hulls (e.g. sqrt(3) x for a cube pushed into another along its diagonal; FCL issue #545); the
``GST_INDEP`` solver returns negative, wrong depths. So the depth here is exact, by the separating-axis
theorem on the Minkowski difference: its facet normals are the face normals of ``H_i``, the negated face
normals of ``H_j``, and ``e_a x e_b`` for the edge pairs whose Gauss-map arcs cross (Gregorius, GDC 2013).
For any direction n, ``g(n) = max n.a - min n.b`` is a separating translation length (an upper bound of
``d``), and the minimum over those facet normals equals ``d``. Edges further than that upper bound from
the other hull's bounding box are skipped (the edge pair that realises ``d`` lies within ``d`` of each
other). Each hull is built once per call; disjoint bounding boxes are rejected before any of this.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.distance import pdist

#: tau of PenRate: a pair counts as penetrating when its depth exceeds 2 % of the smaller object's size.
DEFAULT_PEN_THRESHOLD = 0.02

# Tolerance of the Gauss-map arc test. Extra candidate axes are harmless (each is evaluated exactly and is
# an upper bound), so ties are let through rather than risk dropping a facet to rounding.
_ARC_EPS = 1e-12
# Directions evaluated per block when scoring edge-edge axes (bounds the (K, V) temporary arrays).
_BLOCK = 2048


@dataclass(frozen=True)
class ConvexHull3:
    """Convex hull data of one mesh, in the mesh's frame (metres).

    vertices (V, 3); normals (F, 3) unit outward face normals with offsets (F,) (``n.x <= offset`` inside);
    edge_v (E, 2) vertex indices of the hull edges (between non-coplanar faces), edge_n1 / edge_n2 (E, 3)
    the normals of the two faces that meet at each edge; lo / hi (3,) bounding box; diameter_m (largest
    vertex distance).
    """

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    edge_v: np.ndarray
    edge_n1: np.ndarray
    edge_n2: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    diameter_m: float


def convex_hull3(mesh: trimesh.Trimesh | np.ndarray) -> ConvexHull3:
    """:class:`ConvexHull3` of a mesh (its vertices) or of an (N, 3) point array, metres.

    scipy's qhull is used directly: trimesh's ``convex_hull`` wraps the same call with mesh processing that
    is ~4x slower. Flat input (all points coplanar) is joggled (qhull ``QJ``) into a thin solid.
    """
    pts = np.asarray(getattr(mesh, "vertices", mesh), dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise ValueError(f"a convex hull needs at least 4 points (N, 3), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("mesh vertices contain non-finite coordinates")
    try:
        hull = ConvexHull(pts)
    except QhullError:
        hull = ConvexHull(pts, qhull_options="QJ")
    used = np.unique(hull.simplices)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    verts = pts[used]
    simp = remap[hull.simplices]
    normals = hull.equations[:, :3]
    offsets = -hull.equations[:, 3]

    # Edge opposite vertex k of facet f is shared with facet neighbors[f, k]; keep each edge once.
    nb = hull.neighbors
    f_idx, k_idx = np.nonzero(nb > np.arange(len(simp))[:, None])
    g_idx = nb[f_idx, k_idx]
    edge_v = np.stack([simp[f_idx, (k_idx + 1) % 3], simp[f_idx, (k_idx + 2) % 3]], axis=1)
    n1, n2 = normals[f_idx], normals[g_idx]
    # Facets split by triangulation share one plane: such an "edge" is not an edge of the solid.
    real = np.einsum("ij,ij->i", n1, n2) < 1.0 - 1e-12
    diameter = float(np.sqrt(pdist(verts, "sqeuclidean").max())) if len(verts) > 1 else 0.0
    return ConvexHull3(
        vertices=verts,
        normals=normals,
        offsets=offsets,
        edge_v=edge_v[real],
        edge_n1=n1[real],
        edge_n2=n2[real],
        lo=verts.min(axis=0),
        hi=verts.max(axis=0),
        diameter_m=diameter,
    )


def _overlap_along(A: ConvexHull3, B: ConvexHull3, dirs: np.ndarray) -> np.ndarray:
    """``g(n) = max_A n.a - min_B n.b`` (K,) for unit directions dirs (K, 3), in blocks."""
    out = np.empty(len(dirs))
    for s in range(0, len(dirs), _BLOCK):
        d = dirs[s : s + _BLOCK]
        out[s : s + _BLOCK] = (A.vertices @ d.T).max(axis=0) - (B.vertices @ d.T).min(axis=0)
    return out


def _edges_near(H: ConvexHull3, lo: np.ndarray, hi: np.ndarray, margin: float) -> np.ndarray:
    """Indices of H's edges whose segment bounding box comes within ``margin`` of the box [lo, hi]."""
    p0 = H.vertices[H.edge_v[:, 0]]
    p1 = H.vertices[H.edge_v[:, 1]]
    e_lo = np.minimum(p0, p1) - margin
    e_hi = np.maximum(p0, p1) + margin
    return np.nonzero(np.all((e_lo <= hi) & (e_hi >= lo), axis=1))[0]


def hull_penetration_depth_m(A: ConvexHull3, B: ConvexHull3) -> float:
    """Exact penetration depth (metres, >= 0) of two convex hulls in one frame; 0 if disjoint or touching."""
    if np.any(A.lo > B.hi) or np.any(B.lo > A.hi):
        return 0.0
    # Face axes. For A's face k, max_A n.a is its offset; for B's face k the axis is -n_k.
    g_faces_a = A.offsets - (B.vertices @ A.normals.T).min(axis=0)
    g_faces_b = (A.vertices @ -B.normals.T).max(axis=0) + B.offsets
    upper = float(min(g_faces_a.min(), g_faces_b.min()))
    if upper <= 0.0:
        return 0.0

    ia = _edges_near(A, B.lo, B.hi, upper)
    ib = _edges_near(B, A.lo, A.hi, upper)
    if len(ia) == 0 or len(ib) == 0:
        return upper
    # Gauss-map test: A's edge arc runs from a to b; the arc of B's edge in the Minkowski difference
    # A + (-B) runs from c = -n1_B to d = -n2_B. They cross iff (Gregorius's IsMinkowskiFace)
    # (c.bxa)(d.bxa) < 0, (a.dxc)(b.dxc) < 0 and (c.bxa)(b.dxc) > 0.
    a, b = A.edge_n1[ia], A.edge_n2[ia]
    c, d = -B.edge_n1[ib], -B.edge_n2[ib]
    bxa = np.cross(b, a)
    dxc = np.cross(d, c)
    cba = bxa @ c.T
    dba = bxa @ d.T
    adc = a @ dxc.T
    bdc = b @ dxc.T
    ii, jj = np.nonzero((cba * dba < _ARC_EPS) & (adc * bdc < _ARC_EPS) & (cba * bdc > -_ARC_EPS))
    if len(ii) == 0:
        return upper
    ua = A.vertices[A.edge_v[ia[ii], 1]] - A.vertices[A.edge_v[ia[ii], 0]]
    ub = B.vertices[B.edge_v[ib[jj], 1]] - B.vertices[B.edge_v[ib[jj], 0]]
    n = np.cross(ua, ub)
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 1e-12 * np.linalg.norm(ua, axis=1) * np.linalg.norm(ub, axis=1)
    if not np.any(keep):
        return upper
    n = n[keep] / norm[keep, None]
    # Both signs: each is a valid separating direction, so the extra one cannot lower the minimum wrongly.
    g_edges = _overlap_along(A, B, np.vstack([n, -n]))
    return float(max(0.0, min(upper, g_edges.min())))


def penetration_depth_m(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh) -> float:
    """Penetration depth (metres) of the convex hulls of two meshes given in one frame (module docstring)."""
    return hull_penetration_depth_m(convex_hull3(mesh_a), convex_hull3(mesh_b))


def pairwise_penetration(meshes: Sequence[trimesh.Trimesh | None]) -> np.ndarray:
    """Normalised penetration ``phi`` (N, N), symmetric, for N meshes in one frame (metres).

    ``phi[i, j] = d_ij / min(L_i, L_j)`` (module docstring); the diagonal is 0. ``None`` entries (invalid
    objects) get NaN rows and columns. Each convex hull is built once.
    """
    n = len(meshes)
    hulls = [None if m is None else convex_hull3(m) for m in meshes]
    phi = np.full((n, n), np.nan)
    for i in range(n):
        if hulls[i] is None:
            continue
        phi[i, i] = 0.0
        for j in range(i + 1, n):
            if hulls[j] is None:
                continue
            size = min(hulls[i].diameter_m, hulls[j].diameter_m)
            depth = hull_penetration_depth_m(hulls[i], hulls[j])
            phi[i, j] = phi[j, i] = depth / size if size > 0 else (np.inf if depth > 0 else 0.0)
    return phi


def pen_rate(
    meshes: Sequence[trimesh.Trimesh | None], threshold: float = DEFAULT_PEN_THRESHOLD
) -> float:
    """PenRate: fraction of valid pairs ``i < j`` with ``phi_ij > threshold``; NaN with < 2 valid meshes."""
    valid = [i for i, m in enumerate(meshes) if m is not None]
    if len(valid) < 2:
        return float("nan")
    phi = pairwise_penetration([meshes[i] for i in valid])
    iu = np.triu_indices(len(valid), k=1)
    return float(np.mean(phi[iu] > threshold))
