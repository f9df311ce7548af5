"""Physical plausibility: inter-object penetration between reconstructed meshes (docs/metrics.md).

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

Why not FCL's contact depth: python-fcl 0.7's ``collide`` on two ``fcl.Convex`` (default libccd solver)
reports a depth along a direction that is not the minimal one (libccd MPR, not EPA). It is exact for two
boxes offset along a face normal, but for general hulls it was up to 2.3x too deep on random pairs (a cube
pushed into another along its diagonal gets sqrt(3) x, FCL issue #545); the ``GST_INDEP`` solver returns
negative, wrong depths even for boxes. So ``d`` is computed here, exactly, with numpy:

1. Bounding boxes, then a 14-DOP (6 axes, 8 cube diagonals): any direction n with ``g(n) <= 0``, where
   ``g(n) = max_{H_i} n.a - min_{H_j} n.b``, separates the hulls; any n gives ``d <= g(n)``.
2. Separating-axis theorem on the Minkowski difference: its facet normals are the face normals of
   ``H_i``, the negated face normals of ``H_j``, and ``e_a x e_b`` for the edge pairs whose Gauss-map arcs
   cross (Gregorius, GDC 2013), and ``d`` is the minimum of g over them. Face axes first.
3. If no axis so far separates, an exact overlap test: they overlap iff a vertex of one lies inside the
   other or an edge of one passes through the other (every vertex of the intersection is one of these).
4. Edge-edge axes: the crossing arc pairs are found by walking each arc of ``H_i`` through the cells of
   ``-H_j``'s Gauss map (linear in the number of crossings, not in E_i x E_j).
Overlapping hulls are realised by a feature pair within ``d`` of each other, so features that cannot come
within the current bound of the other hull's 14-DOP are skipped. Checked against a brute-force
enumeration of all face and edge-pair axes in the tests.

Cost (2-core CPU, hulls of 200 vertices): qhull ~0.35-0.45 ms per hull, built only for meshes whose 14-DOP
overlaps another's; a pair then takes ~0.01 ms if a 14-DOP axis separates it and ~0.5-1 ms if it
penetrates. ``ConvexHull3.transformed`` moves one canonical hull into each view without qhull.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.distance import pdist

from rotenv.errors import RotenvInputError
from rotenv import so3

#: tau of PenRate: a pair counts as penetrating when its depth exceeds 2 % of the smaller object's size.
DEFAULT_PEN_THRESHOLD = 0.02

# Tolerance of the Gauss-map arc test. Extra candidate axes are harmless (each is re-scored exactly and
# is an upper bound), so ties are let through rather than risk dropping a facet to rounding.
_ARC_EPS = 1e-12
# Directions of the k-DOP (14-DOP) that bounds the hulls for pruning: the 6 axes and 8 cube diagonals.
_PRUNE_DIRS = np.vstack(
    [np.eye(3), -np.eye(3), np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T / np.sqrt(3)]
)
# Directions scored per block (bounds the (V, K) temporary arrays).
_BLOCK = 2048
_EYE3 = np.eye(3)


@dataclass(frozen=True)
class _EdgeTables:
    """Topology of a hull (shared by its rigidly moved copies)."""

    edge_v: np.ndarray  # (E, 2) vertex indices of the edges between non-coplanar faces
    edge_f: np.ndarray  # (E, 2) the two faces meeting at each edge
    vert_edges: np.ndarray  # (V, D) the edges at each vertex, -1 padded


def _edge_tables(faces: np.ndarray, normals: np.ndarray, neighbors: np.ndarray, n_verts: int) -> _EdgeTables:
    # The edge opposite vertex k of facet f is shared with facet neighbors[f, k]; keep each edge once.
    f_idx, k_idx = np.nonzero(neighbors > np.arange(len(faces))[:, None])
    g_idx = neighbors[f_idx, k_idx]
    edge_v = np.stack([faces[f_idx, (k_idx + 1) % 3], faces[f_idx, (k_idx + 2) % 3]], axis=1)
    # Facets split by qhull's triangulation share one plane: such an "edge" is no edge of the solid.
    real = _dot(normals[f_idx], normals[g_idx]) < 1.0 - 1e-12
    edge_v = edge_v[real]
    edge_f = np.stack([f_idx[real], g_idx[real]], axis=1)
    ends = edge_v.ravel()
    order = np.argsort(ends, kind="stable")
    ends_sorted = ends[order]
    counts = np.bincount(ends_sorted, minlength=n_verts)
    col = np.arange(len(ends)) - (np.cumsum(counts) - counts)[ends_sorted]
    vert_edges = np.full((n_verts, max(int(counts.max(initial=0)), 1)), -1, dtype=np.int64)
    vert_edges[ends_sorted, col] = order // 2
    return _EdgeTables(edge_v, edge_f, vert_edges)


class ConvexHull3:
    """Convex hull of one mesh, in the mesh's frame (metres). Treat as read-only.

    vertices (V, 3); faces (F, 3) vertex indices of the triangles; normals (F, 3) unit outward face normals
    with offsets (F,) (``n.x <= offset`` inside); lo / hi (3,) bounding box. Built on first use (only
    penetrating pairs need them): edge_v (E, 2) vertex indices of the hull's edges (between non-coplanar
    faces), edge_f (E, 2) the two faces meeting there, vert_edges (V, D) the edges at each vertex (-1
    padded), diameter_m (largest vertex distance, metres).
    """

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        normals: np.ndarray,
        offsets: np.ndarray,
        neighbors: np.ndarray,
        source: "tuple[ConvexHull3, float] | None" = None,
    ) -> None:
        self.vertices = vertices
        self.faces = faces
        self.normals = normals
        self.offsets = offsets
        self.lo = vertices.min(axis=0)
        self.hi = vertices.max(axis=0)
        self._neighbors = neighbors
        self._tables: _EdgeTables | None = None
        self._diameter_m: float | None = None
        self._source = source  # (hull, scale) this one was transformed from: its tables and diameter, lazily

    def _get_tables(self) -> _EdgeTables:
        if self._tables is None:
            if self._source is not None:  # the same topology as the hull it was transformed from
                self._tables = self._source[0]._get_tables()
            else:
                self._tables = _edge_tables(self.faces, self.normals, self._neighbors, len(self.vertices))
        return self._tables

    @property
    def edge_v(self) -> np.ndarray:
        return self._get_tables().edge_v

    @property
    def edge_f(self) -> np.ndarray:
        return self._get_tables().edge_f

    @property
    def vert_edges(self) -> np.ndarray:
        return self._get_tables().vert_edges

    @property
    def diameter_m(self) -> float:
        if self._diameter_m is None:
            if self._source is not None:  # distances scale with s under a rigid motion
                self._diameter_m = self._source[1] * self._source[0].diameter_m
            else:
                self._diameter_m = float(np.sqrt(pdist(self.vertices, "sqeuclidean").max()))
        return self._diameter_m

    def transformed(self, R: np.ndarray, t: np.ndarray, s: float = 1.0) -> "ConvexHull3":
        """The hull of the points ``s * R @ x + t`` (R (3, 3) a rotation, t (3,) metres, s > 0), no qhull.

        For a layout ``(R, t, s)`` this turns the hull of a canonical mesh into its camera-space hull, so a
        canonical mesh's hull can be built once and reused for every view. The edge tables and the diameter
        are taken from this hull when first needed (only penetrating pairs need them).
        """
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).reshape(3)
        if not so3.is_rotation(R):
            raise RotenvInputError(f"R must be a (3, 3) rotation matrix, got {R.tolist()}")
        if not (np.isfinite(s) and s > 0) or not np.all(np.isfinite(t)):
            raise RotenvInputError(f"need a finite t and a positive scale, got t={t.tolist()}, s={s}")
        normals = self.normals @ R.T
        return ConvexHull3(
            vertices=s * self.vertices @ R.T + t,
            faces=self.faces,
            normals=normals,
            offsets=s * self.offsets + normals @ t,
            neighbors=self._neighbors,
            source=(self, float(s)),
        )


def _points(mesh: trimesh.Trimesh | np.ndarray) -> np.ndarray:
    pts = np.asarray(getattr(mesh, "vertices", mesh), dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise RotenvInputError(f"a convex hull needs at least 4 points (N, 3), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise RotenvInputError("mesh vertices contain non-finite coordinates")
    return pts


def convex_hull3(mesh: trimesh.Trimesh | np.ndarray | ConvexHull3) -> ConvexHull3:
    """:class:`ConvexHull3` of a mesh (its vertices) or of an (N, 3) point array, metres (a hull: itself).

    scipy's qhull is used directly: trimesh's ``convex_hull`` wraps the same call with mesh processing that
    is ~4x slower. Flat input (all points coplanar) is joggled (qhull ``QJ``) into a thin solid.
    """
    if isinstance(mesh, ConvexHull3):
        return mesh
    pts = _points(mesh)
    try:
        hull = ConvexHull(pts)
    except QhullError:
        hull = ConvexHull(pts, qhull_options="QJ")
    used = np.sort(hull.vertices)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return ConvexHull3(
        vertices=pts[used],
        faces=remap[hull.simplices],
        normals=np.ascontiguousarray(hull.equations[:, :3]),
        offsets=-hull.equations[:, 3],
        neighbors=hull.neighbors,
    )


def _overlap_along(A: ConvexHull3, B: ConvexHull3, dirs: np.ndarray) -> np.ndarray:
    """``g(n) = max_A n.a - min_B n.b`` (K,) for unit directions dirs (K, 3), in blocks."""
    out = np.empty(len(dirs))
    for s in range(0, len(dirs), _BLOCK):
        d = dirs[s : s + _BLOCK]
        out[s : s + _BLOCK] = (A.vertices @ d.T).max(axis=0) - (B.vertices @ d.T).min(axis=0)
    return out


def _reach(p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Max and min (K, D) of the projections p (V, D) over each feature's vertices idx (K, P)."""
    hi = p[idx[:, 0]]
    lo = hi
    for c in range(1, idx.shape[1]):
        q = p[idx[:, c]]
        hi = np.maximum(hi, q)
        lo = np.minimum(lo, q)
    return hi, lo


def _within(reach: tuple[np.ndarray, np.ndarray], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Indices of the features whose projection range (from :func:`_reach`) meets [lo, hi] in every column."""
    return np.nonzero(((reach[0] >= lo) & (reach[1] <= hi)).all(axis=1))[0]


def _overlap(
    A: ConvexHull3,
    pa: np.ndarray,
    reach_ea: tuple[np.ndarray, np.ndarray],
    B: ConvexHull3,
    lo: np.ndarray,
    hi: np.ndarray,
) -> bool:
    """Whether a vertex of A lies inside B or an edge of A pierces B.

    pa (V_A, D): A's vertex projections on the k-DOP directions, reach_ea their ranges per edge; lo / hi (D,)
    B's k-DOP (only features inside it can be inside B).
    """
    va = np.nonzero(((pa >= lo) & (pa <= hi)).all(axis=1))[0]
    if len(va) and np.any((A.vertices[va] @ B.normals.T - B.offsets).max(axis=1) < 0.0):
        return True
    return _edge_pierces(A, _within(reach_ea, lo, hi), B)


def _edge_pierces(A: ConvexHull3, ia: np.ndarray, B: ConvexHull3) -> bool:
    """Whether one of A's edges ia lies in B (closed) over a positive length (Cyrus-Beck on B's faces)."""
    if len(ia) == 0:
        return False
    s0 = A.vertices[A.edge_v[ia, 0]] @ B.normals.T - B.offsets  # (K, F_B)
    s1 = A.vertices[A.edge_v[ia, 1]] @ B.normals.T - B.offsets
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


def _crossing_edge_pairs(A: ConvexHull3, ia: np.ndarray, B: ConvexHull3) -> tuple[np.ndarray, np.ndarray]:
    """Edge pairs (A's edges among ia, B's edges) whose Gauss-map arcs cross: the edge-edge facets.

    On the Gauss map of -B each vertex v owns the convex cell of directions n where v minimises n.x over B;
    the cells are bounded by the arcs of v's edges. A's edge arc from face normal a to b starts in the cell
    of B's support vertex for a. The arc is walked cell by cell: it leaves a convex cell at most once,
    through one of the cell's edges, into the cell of that edge's other vertex, until it reaches a cell
    containing b. Arcs whose walk is ambiguous (through a cell corner, rounding) are tested against all of
    B's edges instead.
    """
    faces, col = np.unique(A.edge_f[ia], return_inverse=True)
    col = col.reshape(-1, 2)
    vals = B.vertices @ A.normals[faces].T  # (V_B, F'): n.b for the faces at the ends of the arcs
    min_vals = vals.min(axis=0)
    c2 = col[:, 1]
    tol = 1e-12 * (1.0 + np.abs(min_vals[c2]))

    def arrived(cur: np.ndarray, k: np.ndarray) -> np.ndarray:
        return vals[cur, c2[k]] <= min_vals[c2[k]] + tol[k]

    cur = vals.argmin(axis=0)[col[:, 0]]
    prev = np.full(len(ia), -1, dtype=np.int64)
    act = np.nonzero(~arrived(cur, np.arange(len(ia))))[0]
    out_a, out_b, brute = [], [], []
    for _ in range(len(B.edge_v) + 1):
        if len(act) == 0:
            break
        cand = B.vert_edges[cur[act]]  # (K, D)
        rows, cols = np.nonzero((cand >= 0) & (cand != prev[act, None]))
        hit = np.zeros(cand.shape, dtype=bool)
        hit[rows, cols] = _arcs_cross(A, ia[act[rows]], B, cand[rows, cols])
        one = hit.sum(axis=1) == 1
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
    """Exact penetration depth (metres, >= 0) of two convex hulls in one frame; 0 if disjoint or touching.

    Steps (module docstring for the why): a k-DOP pass (14 fixed directions) gives a first separating
    translation ``u0`` or proves separation; features (faces, vertices, edges) that cannot come within
    ``u0`` of the other hull are dropped; face axes; an exact overlap test; edge-edge axes.
    """
    if np.any(A.lo > B.hi) or np.any(B.lo > A.hi):
        return 0.0
    pa = A.vertices @ _PRUNE_DIRS.T  # (V_A, D)
    pb = B.vertices @ _PRUNE_DIRS.T  # (V_B, D)
    a_lo, a_hi, b_lo, b_hi = pa.min(axis=0), pa.max(axis=0), pb.min(axis=0), pb.max(axis=0)
    g_dop = a_hi - b_lo
    k0 = int(g_dop.argmin())
    upper = float(g_dop[k0])
    if upper <= 0.0:
        return 0.0
    # Once they overlap, the feature pair that realises d lies within d <= upper of each other, so only
    # features within the k-DOP of the other hull grown by `upper` matter (a point p within r of B has
    # b_lo - r <= p.m <= b_hi + r along every unit m).
    fa = _within(_reach(pa, A.faces), b_lo - upper, b_hi + upper)
    fb = _within(_reach(pb, B.faces), a_lo - upper, a_hi + upper)
    # Face axes: for A's face k, max_A n.a is its offset; for B's face k the axis is -n_k.
    if len(fa):
        g = A.offsets[fa] - (B.vertices @ A.normals[fa].T).min(axis=0)
        k = int(g.argmin())
        if g[k] < upper:
            upper = float(g[k])
    if len(fb):
        g = B.offsets[fb] - (A.vertices @ B.normals[fb].T).min(axis=0)
        k = int(g.argmin())
        if g[k] < upper:
            upper = float(g[k])
    if upper <= 0.0:
        return 0.0
    # No axis so far separates them, but an unseen one may. They overlap iff a vertex of one lies inside
    # the other or an edge of one pierces the other (each vertex of the intersection is one of these).
    reach_ea = _reach(pa, A.edge_v)
    overlap = _overlap(A, pa, reach_ea, B, b_lo, b_hi) or _overlap(B, pb, _reach(pb, B.edge_v), A, a_lo, a_hi)
    if not overlap:
        return 0.0
    # Edge-edge axes, from A's edges near B.
    ia = _within(reach_ea, b_lo - upper, b_hi + upper)
    if len(ia) == 0:
        return upper
    ii, jj = _crossing_edge_pairs(A, ia, B)
    if len(ii) == 0:
        return upper
    p0 = A.vertices[A.edge_v[ii, 0]]
    q0 = B.vertices[B.edge_v[jj, 0]]
    n = _cross(A.vertices[A.edge_v[ii, 1]] - p0, B.vertices[B.edge_v[jj, 1]] - q0)
    norm = np.linalg.norm(n, axis=1)
    keep = norm > 1e-15 * max(A.diameter_m, B.diameter_m) ** 2
    n = n[keep] / norm[keep, None]
    # Orient n into A's arc. On a crossing pair the supports are the edges' own vertices, so
    # g(n) = n.(p0 - q0); that shortcut only picks the axes that could beat the bound so far, which are
    # then re-scored with full supports (exact for any n, so a mis-picked axis cannot lower the result).
    ef = A.edge_f[ii[keep]]
    n *= np.where(_dot(n, A.normals[ef[:, 0]] + A.normals[ef[:, 1]]) >= 0.0, 1.0, -1.0)[:, None]
    n = n[_dot(n, p0[keep] - q0[keep]) < upper]
    if len(n) == 0:
        return upper
    return float(max(0.0, min(upper, _overlap_along(A, B, n).min())))


def penetration_depth_m(
    mesh_a: trimesh.Trimesh | np.ndarray | ConvexHull3, mesh_b: trimesh.Trimesh | np.ndarray | ConvexHull3
) -> float:
    """Penetration depth (metres) of the convex hulls of two meshes given in one frame (module docstring)."""
    return hull_penetration_depth_m(convex_hull3(mesh_a), convex_hull3(mesh_b))


def _dop(mesh: trimesh.Trimesh | ConvexHull3) -> tuple[np.ndarray, np.ndarray]:
    """Min and max (14,) of a mesh's vertices along the k-DOP directions (equal to its hull's)."""
    p = (mesh.vertices if isinstance(mesh, ConvexHull3) else _points(mesh)) @ _PRUNE_DIRS.T
    return p.min(axis=0), p.max(axis=0)


def pairwise_penetration(meshes: Sequence[trimesh.Trimesh | ConvexHull3 | None]) -> np.ndarray:
    """Normalised penetration ``phi`` (N, N), symmetric, for N meshes in one frame (metres).

    ``phi[i, j] = d_ij / min(L_i, L_j)`` (module docstring); the diagonal is 0. ``None`` entries (invalid
    objects) get NaN rows and columns. A mesh's hull is built once, and only if the mesh's 14-DOP overlaps
    another's (else every pair of it is 0); prebuilt :class:`ConvexHull3` entries are used as they are.
    """
    n = len(meshes)
    valid = [i for i, m in enumerate(meshes) if m is not None]
    dops = {i: _dop(meshes[i]) for i in valid}
    hulls: dict[int, ConvexHull3] = {}
    phi = np.full((n, n), np.nan)
    for a, i in enumerate(valid):
        phi[i, i] = 0.0
        for j in valid[a + 1 :]:
            (lo_i, hi_i), (lo_j, hi_j) = dops[i], dops[j]
            if np.any(hi_i <= lo_j) or np.any(hi_j <= lo_i):  # a k-DOP axis separates (or they touch)
                phi[i, j] = phi[j, i] = 0.0
                continue
            for k in (i, j):
                if k not in hulls:
                    hulls[k] = convex_hull3(meshes[k])
            depth = hull_penetration_depth_m(hulls[i], hulls[j])
            if depth > 0.0:
                depth /= min(hulls[i].diameter_m, hulls[j].diameter_m)
            phi[i, j] = phi[j, i] = depth
    return phi


def _fcl_object(hull: ConvexHull3):
    """An FCL collision object for a hull (vertices already in the common frame)."""
    import fcl

    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel()
    return fcl.CollisionObject(fcl.Convex(hull.vertices, len(hull.faces), faces), fcl.Transform())


def fcl_contact_depth_m(A: ConvexHull3, B: ConvexHull3) -> float:
    """FCL's (python-fcl, libccd MPR) penetration depth of two hulls, 0 when FCL finds no collision.

    MPR reports the distance from the origin to a supporting plane of the Minkowski difference, so it is an
    upper bound of the exact depth (tested): exact when the contact is face-aligned, too deep otherwise."""
    import fcl

    req = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)
    res = fcl.CollisionResult()
    if not fcl.collide(_fcl_object(A), _fcl_object(B), req, res) or not res.contacts:
        return 0.0
    return float(max(0.0, res.contacts[0].penetration_depth))


def pen_rate(
    meshes: Sequence[trimesh.Trimesh | ConvexHull3 | None], threshold: float = DEFAULT_PEN_THRESHOLD
) -> float:
    """PenRate: fraction of valid pairs ``i < j`` with ``phi_ij > threshold``; NaN with < 2 valid meshes.

    ``None`` entries (invalid objects) are left out of the pairs, as the paper's valid-pair set. Each pair
    whose 14-DOPs overlap goes through FCL's convex collision check first: no collision, or an FCL depth
    (an upper bound) within the threshold, decides the pair without the exact computation; only pairs FCL
    puts above the threshold get the exact depth of :func:`hull_penetration_depth_m`.
    """
    if not (np.isfinite(threshold) and threshold >= 0):
        raise RotenvInputError(f"threshold must be a finite phi >= 0, got {threshold}")
    valid = [m for m in meshes if m is not None]
    if len(valid) < 2:
        return float("nan")
    dops = [_dop(m) for m in valid]
    hulls: dict[int, ConvexHull3] = {}
    hits, pairs = 0, 0
    for i in range(len(valid)):
        for j in range(i + 1, len(valid)):
            pairs += 1
            (lo_i, hi_i), (lo_j, hi_j) = dops[i], dops[j]
            if np.any(hi_i <= lo_j) or np.any(hi_j <= lo_i):
                continue
            for k in (i, j):
                if k not in hulls:
                    hulls[k] = convex_hull3(valid[k])
            L = min(hulls[i].diameter_m, hulls[j].diameter_m)
            if fcl_contact_depth_m(hulls[i], hulls[j]) <= threshold * L:
                continue
            hits += hull_penetration_depth_m(hulls[i], hulls[j]) > threshold * L
    return float(hits / pairs)
