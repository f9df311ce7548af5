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

# Tolerance of the Gauss-map arc test. Extra candidate axes are harmless (each is re-scored exactly and
# is an upper bound), so ties are let through rather than risk dropping a facet to rounding.
_ARC_EPS = 1e-12
# Directions of the k-DOP used to prune edges far from the other hull: the 6 axes and 8 cube diagonals.
_PRUNE_DIRS = np.vstack(
    [np.eye(3), -np.eye(3), np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T / np.sqrt(3)]
)
# Directions scored per block (bounds the (V, K) temporary arrays).
_BLOCK = 2048


@dataclass(frozen=True)
class ConvexHull3:
    """Convex hull data of one mesh, in the mesh's frame (metres).

    vertices (V, 3); normals (F, 3) unit outward face normals with offsets (F,) (``n.x <= offset`` inside);
    edge_v (E, 2) vertex indices of the hull's edges (between non-coplanar faces) and edge_f (E, 2) the
    two faces meeting there; vert_edges (V, D) the edges at each vertex (-1 padded); lo / hi (3,) bounding
    box; diameter_m (largest vertex distance, metres).
    """

    vertices: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    edge_v: np.ndarray
    edge_f: np.ndarray
    vert_edges: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    diameter_m: float

    def transformed(self, R: np.ndarray, t: np.ndarray, s: float = 1.0) -> "ConvexHull3":
        """The hull of the points ``s * R @ x + t`` (R (3, 3) a rotation, t (3,) metres, s > 0), no qhull.

        For a layout ``(R, t, s)`` this turns the hull of a canonical mesh into its camera-space hull, so a
        canonical mesh's hull can be built once and reused for every view.
        """
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).reshape(3)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise ValueError(f"R must be a (3, 3) rotation matrix, got {R.tolist()}")
        if not (np.isfinite(s) and s > 0) or not np.all(np.isfinite(t)):
            raise ValueError(f"need a finite t and a positive scale, got t={t.tolist()}, s={s}")
        verts = s * self.vertices @ R.T + t
        normals = self.normals @ R.T
        return ConvexHull3(
            vertices=verts,
            normals=normals,
            offsets=s * self.offsets + normals @ t,
            edge_v=self.edge_v,
            edge_f=self.edge_f,
            vert_edges=self.vert_edges,
            lo=verts.min(axis=0),
            hi=verts.max(axis=0),
            diameter_m=s * self.diameter_m,
        )


def convex_hull3(mesh: trimesh.Trimesh | np.ndarray | ConvexHull3) -> ConvexHull3:
    """:class:`ConvexHull3` of a mesh (its vertices) or of an (N, 3) point array, metres (a hull: itself).

    scipy's qhull is used directly: trimesh's ``convex_hull`` wraps the same call with mesh processing that
    is ~4x slower. Flat input (all points coplanar) is joggled (qhull ``QJ``) into a thin solid.
    """
    if isinstance(mesh, ConvexHull3):
        return mesh
    pts = np.asarray(getattr(mesh, "vertices", mesh), dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise ValueError(f"a convex hull needs at least 4 points (N, 3), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("mesh vertices contain non-finite coordinates")
    try:
        hull = ConvexHull(pts)
    except QhullError:
        hull = ConvexHull(pts, qhull_options="QJ")
    used = np.sort(hull.vertices)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    verts = pts[used]
    simp = remap[hull.simplices]
    normals = np.ascontiguousarray(hull.equations[:, :3])
    offsets = -hull.equations[:, 3]

    # The edge opposite vertex k of facet f is shared with facet neighbors[f, k]; keep each edge once.
    nb = hull.neighbors
    f_idx, k_idx = np.nonzero(nb > np.arange(len(simp))[:, None])
    g_idx = nb[f_idx, k_idx]
    edge_v = np.stack([simp[f_idx, (k_idx + 1) % 3], simp[f_idx, (k_idx + 2) % 3]], axis=1)
    # Facets split by qhull's triangulation share one plane: such an "edge" is no edge of the solid.
    real = np.einsum("ij,ij->i", normals[f_idx], normals[g_idx]) < 1.0 - 1e-12
    edge_v = edge_v[real]
    edge_f = np.stack([f_idx[real], g_idx[real]], axis=1)
    # Incidence table vertex -> edges, padded with -1 (vertex degree D is small on a hull).
    ends = edge_v.ravel()
    order = np.argsort(ends, kind="stable")
    ends_sorted = ends[order]
    counts = np.bincount(ends_sorted, minlength=len(verts))
    col = np.arange(len(ends)) - (np.cumsum(counts) - counts)[ends_sorted]
    vert_edges = np.full((len(verts), max(int(counts.max(initial=0)), 1)), -1, dtype=np.int64)
    vert_edges[ends_sorted, col] = order // 2
    diameter = float(np.sqrt(pdist(verts, "sqeuclidean").max()))
    return ConvexHull3(
        vertices=verts,
        normals=normals,
        offsets=offsets,
        edge_v=edge_v,
        edge_f=edge_f,
        vert_edges=vert_edges,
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


def _edges_near(A: ConvexHull3, B: ConvexHull3, margin: float, axis: np.ndarray) -> np.ndarray:
    """Indices of A's edges that may come within ``margin`` (metres) of B (a necessary test, a k-DOP).

    A point p within ``margin`` of B satisfies ``m.p >= min_B m.x - margin`` for every unit m; an edge is
    kept if its endpoints reach that far for each of the 6 axes, the 8 cube diagonals and ``+-axis``.
    """
    dirs = np.vstack([_PRUNE_DIRS, axis, -axis])
    floor = (B.vertices @ dirs.T).min(axis=0) - margin  # (D,)
    proj = A.vertices @ dirs.T  # (V_A, D)
    reach = np.maximum(proj[A.edge_v[:, 0]], proj[A.edge_v[:, 1]])  # (E_A, D)
    return np.nonzero(np.all(reach >= floor, axis=1))[0]


def _edge_pierces(A: ConvexHull3, ia: np.ndarray, plane_val: np.ndarray) -> bool:
    """Whether one of A's edges ia passes through the interior of B.

    plane_val (V_A, F_B) holds ``n_k.v - offset_k`` of A's vertices for B's face planes; each segment is
    clipped against all of B's half-spaces (Cyrus-Beck).
    """
    if len(ia) == 0:
        return False
    s0 = plane_val[A.edge_v[ia, 0]]
    s1 = plane_val[A.edge_v[ia, 1]]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = s0 / (s0 - s1)
    enter = np.where((s0 > 0) & (s1 <= 0), t, 0.0).max(axis=1)
    leave = np.where((s0 <= 0) & (s1 > 0), t, 1.0).min(axis=1)
    outside = np.any((s0 > 0) & (s1 > 0), axis=1)
    return bool(np.any(~outside & (enter < leave)))


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (K, 3) arrays (np.cross has a large fixed overhead at these sizes)."""
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (K, 3) arrays."""
    return u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]


def _arcs_cross(A: ConvexHull3, ia: np.ndarray, B: ConvexHull3, ib: np.ndarray) -> np.ndarray:
    """Whether the Gauss-map arc of A's edge ia[k] crosses that of -B's edge ib[k] (bool (K,)).

    A's arc runs between its faces' normals a, b; -B's between c = -n1_B and d = -n2_B. Gregorius's
    IsMinkowskiFace: (c.bxa)(d.bxa) < 0, (a.dxc)(b.dxc) < 0 and (c.bxa)(b.dxc) > 0.
    """
    a, b = A.normals[A.edge_f[ia, 0]], A.normals[A.edge_f[ia, 1]]
    c, d = -B.normals[B.edge_f[ib, 0]], -B.normals[B.edge_f[ib, 1]]
    bxa = _cross(b, a)
    dxc = _cross(d, c)
    cba = _dot(c, bxa)
    dba = _dot(d, bxa)
    adc = _dot(a, dxc)
    bdc = _dot(b, dxc)
    return (cba * dba < _ARC_EPS) & (adc * bdc < _ARC_EPS) & (cba * bdc > -_ARC_EPS)


def _crossing_edge_pairs(
    A: ConvexHull3, ia: np.ndarray, B: ConvexHull3, sB: np.ndarray, nB_dot: np.ndarray, minB: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Edge pairs (A's edges among ia, B's edges) whose Gauss-map arcs cross: the edge-edge facets.

    On the Gauss map of -B each vertex v owns the convex cell of directions n where v minimises n.x over B;
    the cells are bounded by the arcs of v's edges. A's edge arc from face normal a to b starts in the cell
    of sB[a] (support vertices of B from the face pass). The arc is walked cell by cell: it leaves a convex
    cell at most once, through one of the cell's edges, into the cell of that edge's other vertex, until
    it reaches a cell containing b. Arcs whose walk is ambiguous (an arc through a cell corner, rounding)
    are tested against all of B's edges instead.
    """
    f2 = A.edge_f[ia, 1]
    tol = 1e-12 * (1.0 + np.abs(minB[f2]))

    def arrived(cur: np.ndarray, k: np.ndarray) -> np.ndarray:
        return nB_dot[cur, f2[k]] <= minB[f2[k]] + tol[k]

    cur = sB[A.edge_f[ia, 0]]
    prev = np.full(len(ia), -1, dtype=np.int64)
    act = np.nonzero(~arrived(cur, np.arange(len(ia))))[0]
    out_a, out_b, brute = [], [], []
    for _ in range(len(B.edge_v) + 1):
        if len(act) == 0:
            break
        cand = B.vert_edges[cur[act]]  # (K, D)
        ok = (cand >= 0) & (cand != prev[act, None])
        rows, cols = np.nonzero(ok)
        hit = np.zeros(cand.shape, dtype=bool)
        hit[rows, cols] = _arcs_cross(A, ia[act[rows]], B, cand[rows, cols])
        nhit = hit.sum(axis=1)
        one = nhit == 1
        brute.append(act[~one])
        step = act[one]
        e = cand[one][hit[one]]
        out_a.append(ia[step])
        out_b.append(e)
        ev = B.edge_v[e]
        cur[step] = np.where(ev[:, 0] == cur[step], ev[:, 1], ev[:, 0])
        prev[step] = e
        act = step[~arrived(cur[step], step)]
    else:  # pragma: no cover - a walk cannot be longer than B's edge count
        brute.append(act)
    rest = ia[np.concatenate(brute)] if brute else ia[:0]
    if len(rest):
        ra = np.repeat(rest, len(B.edge_v))
        rb = np.tile(np.arange(len(B.edge_v)), len(rest))
        hit = _arcs_cross(A, ra, B, rb)
        out_a.append(ra[hit])
        out_b.append(rb[hit])
    if not out_a:
        return ia[:0], ia[:0]
    return np.concatenate(out_a), np.concatenate(out_b)


def hull_penetration_depth_m(A: ConvexHull3, B: ConvexHull3) -> float:
    """Exact penetration depth (metres, >= 0) of two convex hulls in one frame; 0 if disjoint or touching."""
    if np.any(A.lo > B.hi) or np.any(B.lo > A.hi):
        return 0.0
    # Face axes: for A's face k, max_A n.a is its offset; for B's face k the axis is -n_k.
    nB_dot = B.vertices @ A.normals.T  # (V_B, F_A)
    nA_dot = A.vertices @ B.normals.T  # (V_A, F_B)
    minB = nB_dot.min(axis=0)
    g_faces_a = A.offsets - minB
    g_faces_b = B.offsets - nA_dot.min(axis=0)
    ka, kb = int(g_faces_a.argmin()), int(g_faces_b.argmin())
    if g_faces_a[ka] <= g_faces_b[kb]:
        upper, axis = float(g_faces_a[ka]), A.normals[ka]
    else:
        upper, axis = float(g_faces_b[kb]), -B.normals[kb]
    if upper <= 0.0:
        return 0.0
    # No face axis separates them, but an edge-edge axis still may. They overlap iff a vertex of one lies
    # inside the other or an edge of one pierces the other (a vertex of the intersection is one of these).
    val_a_in_b = nA_dot - B.offsets  # (V_A, F_B)
    val_b_in_a = nB_dot - A.offsets  # (V_B, F_A)
    overlap = (
        bool(np.any(val_a_in_b.max(axis=1) < 0.0))
        or bool(np.any(val_b_in_a.max(axis=1) < 0.0))
        or _edge_pierces(A, _edges_near(A, B, 0.0, axis), val_a_in_b)
        or _edge_pierces(B, _edges_near(B, A, 0.0, -axis), val_b_in_a)
    )
    if not overlap:
        return 0.0
    # Overlapping, so the edge pair that realises the depth d lies within d <= upper of each other.
    ia = _edges_near(A, B, upper, axis)
    if len(ia) == 0:
        return upper
    ii, jj = _crossing_edge_pairs(A, ia, B, nB_dot.argmin(axis=0), nB_dot, minB)
    if len(ii) == 0:
        return upper
    pa = A.vertices[A.edge_v[ii, 0]]
    pb = B.vertices[B.edge_v[jj, 0]]
    n = _cross(A.vertices[A.edge_v[ii, 1]] - pa, B.vertices[B.edge_v[jj, 1]] - pb)
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 1e-15 * max(A.diameter_m, B.diameter_m) ** 2
    n = n[keep] / norm[keep, None]
    # Orient n into A's arc. On a crossing pair the supports are the edges' own vertices, so
    # g(n) = n.(pa - pb); that shortcut only picks the axes that could beat the face bound, which are then
    # re-scored with full supports (exact for any n, so a mis-picked axis cannot lower the result).
    fa = A.edge_f[ii[keep]]
    n *= np.where(_dot(n, A.normals[fa[:, 0]] + A.normals[fa[:, 1]]) >= 0.0, 1.0, -1.0)[:, None]
    n = n[_dot(n, pa[keep] - pb[keep]) < upper]
    if len(n) == 0:
        return upper
    return float(max(0.0, min(upper, _overlap_along(A, B, n).min())))


def penetration_depth_m(mesh_a: trimesh.Trimesh | ConvexHull3, mesh_b: trimesh.Trimesh | ConvexHull3) -> float:
    """Penetration depth (metres) of the convex hulls of two meshes given in one frame (module docstring)."""
    return hull_penetration_depth_m(convex_hull3(mesh_a), convex_hull3(mesh_b))


def pairwise_penetration(meshes: Sequence[trimesh.Trimesh | ConvexHull3 | None]) -> np.ndarray:
    """Normalised penetration ``phi`` (N, N), symmetric, for N meshes in one frame (metres).

    ``phi[i, j] = d_ij / min(L_i, L_j)`` (module docstring); the diagonal is 0. ``None`` entries (invalid
    objects) get NaN rows and columns. Each convex hull is built once; prebuilt :class:`ConvexHull3`
    entries are used as they are.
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
    meshes: Sequence[trimesh.Trimesh | ConvexHull3 | None], threshold: float = DEFAULT_PEN_THRESHOLD
) -> float:
    """PenRate: fraction of valid pairs ``i < j`` with ``phi_ij > threshold``; NaN with < 2 valid meshes.

    ``None`` entries (invalid objects) are left out of the pairs, as the paper's valid-pair set.
    """
    if not (np.isfinite(threshold) and threshold >= 0):
        raise ValueError(f"threshold must be a finite phi >= 0, got {threshold}")
    valid = [i for i, m in enumerate(meshes) if m is not None]
    if len(valid) < 2:
        return float("nan")
    phi = pairwise_penetration([meshes[i] for i in valid])
    iu = np.triu_indices(len(valid), k=1)
    return float(np.mean(phi[iu] > threshold))
