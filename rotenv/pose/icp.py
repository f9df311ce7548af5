"""Pose stage ``icp``: the second stage of the two-stage pipeline.

The paper's two-stage pipeline keeps SAM3D's canonical mesh and scale and replaces its layout branch with
FoundationPose. :class:`IcpPoseStage` plays FoundationPose's role with geometry instead of a learned
scorer: it keeps the stage-1 canonical mesh ``C`` and scale ``s`` and re-estimates the camera-space pose
``(R, t)`` (``X = s R C + t``, OpenCV camera frame, metres) by registering the scaled mesh to the object's
masked point-map segment. Deterministic for a config (seeded sampling, no randomness in the search, open3d's ICP
run single-threaded so its reductions sum in one order).
Distances in the config are fractions of ``s``.

1. **Model** (cached per mesh object and scale): ``n_model_points`` area-weighted samples of ``s C`` with
   their face normals (the first ``n_coarse_model_points`` of them serve the coarse pass, through a
   nearest-sample voxel grid), and an open3d ``RaycastingScene`` of ``s C`` for exact closest points and
   visibility rays.
2. **Seen surface.** The point map sees one side of the object. A sample counts as seen at a pose when its
   normal faces the camera and the ray from the camera centre reaches it before any other part of the
   mesh (self-occlusion; occlusion by *other* objects is not modelled). Correspondences only go to seen
   samples.
3. **Hypotheses.** The stage-1 pose as given, and ``R_h = R_1 G_k``: the stage-1 rotation ``R_1`` composed
   with canonical-frame rotations ``G_k`` that start with the identity: the 60 rotations of the
   icosahedral group (default; every rotation lies within 44 deg of one of them), the 24 of the cube group
   (within 62 deg), ``n_hypotheses`` seeded uniform draws, or ``R_1`` alone. Each starts with the translation
   that puts the seen samples' centroid, weighted by their expected pixel density (``cos(incidence) /
   range^2``, as the point map samples the surface), on the segment's centroid.
4. **Coarse pass**, all hypotheses at once (vectorised numpy): ICP of ``n_coarse_points`` segment points
   onto the seen samples within ``max_corr[0]``, each iteration a damped Gauss-Newton step on
   point-to-plane + 0.1 x point-to-point residuals *plus* "overhang" residuals: seen samples farther from
   every segment point than the point map's spacing (scaled by 1 / cos incidence) are pulled to their
   nearest segment point, which stops a model from sliding along a flat face or off the segment. Screening
   (successive halving): ``screen_iterations[i]`` iterations on the hypotheses left, then the best
   ``screen_keep`` fraction (at least ``2 top_k``) goes on; a last round of ``iterations[0]``. Then the best
   ``spin_candidates`` results are also tried turned about their canonical z by multiples of 360 /
   ``spins`` deg (one more round): a nearly rotationally symmetric shape (a mug, its handle) fits its body
   at any turn, and ICP cannot rotate it onto a small feature. The best ``top_k`` distinct results
   (``dedupe_deg`` apart or ``0.1 s``) become candidates; the coarse ranking is
   ``fitness + coverage - mean |point-to-plane residual| / tau`` at ``tau = coarse_score_radius``.
5. **Fine passes** on each candidate, radius ``max_corr[j]`` and ``iterations[j]`` for ``j >= 1`` with
   ``methods[j - 1]``: ``"bidirectional"`` (numpy; exact closest points on the mesh for the segment,
   point-to-plane, plus the overhang pairs both ways, see :meth:`IcpPoseStage._bidirectional`) or an
   open3d ``registration_icp`` estimator onto the seen samples (``"point_to_plane"`` with the mesh's exact
   normals, ``"point_to_point"``, ``"symmetric"``, ``"generalized"``; segment normals estimated where
   needed). Default: bidirectional at 0.08 s, then open3d point-to-plane at 0.03 s. Visibility is
   recomputed at the start of each pass, and a pass that lowers the candidate's score is undone (open3d's
   point-to-plane slides along flat faces: on such views it is the bidirectional pass that counts).
6. **Score and choice** (:meth:`IcpPoseStage.score`), at ``tau = score_radius`` with exact point-to-mesh
   distances: ``fitness`` = fraction of the (``n_fine_points``) segment points within ``tau`` of the mesh at
   a camera-facing triangle, ``rmse`` = RMS distance of those inliers, ``coverage`` = fraction of the seen
   samples within ``tau`` of some segment point, each weighted by the pixels it should get
   (``cos / range^2``: a face seen edge-on gets few). ``scoring="fitness_coverage"`` (default) ranks by
   ``fitness + coverage - rmse / tau``; ``"fitness_rmse"`` by ``fitness - rmse / tau`` (open3d's
   criterion). Candidates within ``tie_tol`` of the best are taken as indistinguishable and the one closest
   in rotation to ``R_1`` wins. Finally (``symmetric_choice``) the mesh's own symmetries, detected once per
   mesh (cube-group rotations and turns about canonical z that map it onto itself: a box's half turns, a
   can's flips and spin), are applied: of the rotations placing the mesh identically, the one closest to
   ``R_1`` is returned, so stage 1's choice stands where the geometry cannot decide and a symmetric object
   does not jump between equivalent poses from view to view.

A segment with fewer than ``min_points`` valid points raises :class:`ReconstructionFailed`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rotenv import so3
from rotenv.errors import InvalidConfigError, import_open3d
from rotenv.config import options_config
from rotenv.observation import Observation
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed

HYPOTHESIS_KINDS = ("icosahedral", "cube", "uniform", "stage1")
_GROUP_SIZE = {"icosahedral": 60, "cube": 24, "stage1": 1}
SCORING_RULES = ("fitness_coverage", "fitness_rmse")
ICP_METHODS = ("point_to_plane", "point_to_point", "symmetric", "generalized", "bidirectional")
_GICP_EPS = 1e-3
_W_POINT = 0.1      # weight of the point-to-point residuals in the coarse pass
_DAMPING = 1e-6     # Levenberg damping of the coarse pass, x (number of correspondences)
_CONVERGED = 1e-4   # a bidirectional step below this (rad, and x s) ends the pass
_MAX_GRID = 64      # voxels per axis at most (the cell grows beyond)
_N_BACKWARD = 200   # coarse model samples (the first ones) that look for overhang in the coarse pass
_OVERHANG = 1.0     # overhang distance, x the segment's median point spacing (then / cos incidence)
_MIN_OVERHANG = 0.005  # floor of the overhang distance, x s
_MIN_COS = 0.25     # samples seen more obliquely than this do not look for overhang
_MAX_DENSE = 4000   # segment points kept for the coverage / overhang look-ups
_N_SYM = 150        # samples that test the mesh's symmetries
_SYM_TOL = 3e-3     # mean distance (x s) under which a rotation maps the mesh onto itself
_VIS_EPS = 2e-3     # a ray may stop this much (x s) short of a sample that still counts as seen


@dataclass(frozen=True)
class IcpPoseConfig:
    """Settings of :class:`IcpPoseStage`. Distances are fractions of the object's scale ``s`` (its largest
    extent in metres)."""

    hypotheses: str = "icosahedral"          # one of HYPOTHESIS_KINDS
    n_hypotheses: int | None = None          # "uniform": how many (>= 1, the first is R_1); else None / the set's size
    top_k: int = 3                           # distinct candidates kept after the coarse pass
    screen_iterations: tuple[int, ...] = (4,)    # coarse iterations of each screening round (may be empty)
    screen_keep: float = 0.25                # fraction of the hypotheses kept after each screening round
    spins: int = 12                          # turns about canonical z tried on the best coarse results (<= 1: none)
    spin_candidates: int = 1                 # how many coarse results get them
    n_model_points: int = 800                # samples of the scaled canonical mesh
    n_coarse_model_points: int = 400         # the first this many of them serve the coarse pass
    n_coarse_points: int = 100               # segment points of the coarse pass
    n_fine_points: int = 400                 # segment points of the fine passes and the score
    max_corr: tuple[float, ...] = (0.25, 0.08, 0.03)  # correspondence radius per pass (coarse first), x s
    iterations: tuple[int, ...] = (8, 10, 10)         # ICP iterations per pass (coarse: its last round)
    methods: tuple[str, ...] = ("bidirectional", "point_to_plane")  # the fine passes' ICP_METHODS
    coarse_cell: float = 0.03                # voxel of the coarse pass's nearest-sample grid, x s
    coarse_score_radius: float = 0.06        # inlier radius of the coarse ranking, x s
    scoring: str = "fitness_coverage"        # one of SCORING_RULES
    score_radius: float = 0.03               # inlier radius of the final score, x s
    tie_tol: float = 0.01                    # scores within this of the best count as tied
    symmetric_choice: bool = True            # among poses the mesh's own symmetries make equal, take R_1's nearest
    dedupe_deg: float = 10.0                 # coarse results closer than this (and 0.1 s) are one candidate
    min_points: int = 30                     # fewer valid segment points: ReconstructionFailed
    seed: int = 0

    def __post_init__(self) -> None:
        def bad(name: str, value, expected: str) -> None:
            raise InvalidConfigError(f"IcpPoseConfig.{name} = {value!r}: expected {expected}")

        def is_int(v) -> bool:
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        def is_num(v) -> bool:
            return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)

        if self.hypotheses not in HYPOTHESIS_KINDS:
            bad("hypotheses", self.hypotheses, f"one of {', '.join(HYPOTHESIS_KINDS)}")
        if self.hypotheses == "uniform":
            if not (is_int(self.n_hypotheses) and self.n_hypotheses >= 1):
                bad("n_hypotheses", self.n_hypotheses, "an int >= 1 for hypotheses='uniform'")
        elif self.n_hypotheses is not None and self.n_hypotheses != _GROUP_SIZE[self.hypotheses]:
            bad("n_hypotheses", self.n_hypotheses,
                f"None or {_GROUP_SIZE[self.hypotheses]} for hypotheses={self.hypotheses!r} (a fixed set)")
        for name, lo in (("top_k", 1), ("spins", 0), ("spin_candidates", 0), ("n_model_points", 20),
                         ("n_coarse_model_points", 20), ("n_coarse_points", 10), ("n_fine_points", 10),
                         ("min_points", 6)):
            v = getattr(self, name)
            if not (is_int(v) and v >= lo):
                bad(name, v, f"an int >= {lo}")
        if is_int(self.n_coarse_model_points) and is_int(self.n_model_points) and \
                self.n_coarse_model_points > self.n_model_points:
            bad("n_coarse_model_points", self.n_coarse_model_points, f"at most n_model_points ({self.n_model_points})")
        try:
            sc = tuple(self.screen_iterations)
        except TypeError:
            sc = None
        if sc is None or not all(is_int(x) and x >= 1 for x in sc):
            bad("screen_iterations", self.screen_iterations, "a sequence (possibly empty) of ints >= 1")
        object.__setattr__(self, "screen_iterations", tuple(int(x) for x in sc))
        if not (is_num(self.screen_keep) and 0 < self.screen_keep <= 1):
            bad("screen_keep", self.screen_keep, "a fraction in (0, 1]")
        if not isinstance(self.symmetric_choice, (bool, np.bool_)):
            bad("symmetric_choice", self.symmetric_choice, "a bool")
        if not is_int(self.seed):
            bad("seed", self.seed, "an int")
        try:
            mc, it = tuple(self.max_corr), tuple(self.iterations)
        except TypeError:
            bad("max_corr/iterations", (self.max_corr, self.iterations), "sequences")
        if len(mc) < 1 or not all(is_num(x) and x > 0 for x in mc):
            bad("max_corr", self.max_corr, "a non-empty sequence of positive fractions of the scale (coarse first)")
        if any(b > a for a, b in zip(mc, mc[1:])):
            bad("max_corr", self.max_corr, "non-increasing radii (coarse to fine)")
        if len(it) != len(mc) or not all(is_int(x) and x >= 1 for x in it):
            bad("iterations", self.iterations, f"{len(mc)} ints >= 1 (one per max_corr entry)")
        object.__setattr__(self, "max_corr", tuple(float(x) for x in mc))
        object.__setattr__(self, "iterations", tuple(int(x) for x in it))
        ms = (self.methods,) if isinstance(self.methods, str) else tuple(self.methods)
        if len(ms) != len(mc) - 1 or not all(m in ICP_METHODS for m in ms):
            bad("methods", self.methods, f"{len(mc) - 1} of {', '.join(ICP_METHODS)} (one per fine pass, "
                                         "i.e. per max_corr entry after the first)")
        object.__setattr__(self, "methods", ms)
        if self.scoring not in SCORING_RULES:
            bad("scoring", self.scoring, f"one of {', '.join(SCORING_RULES)}")
        for name in ("coarse_cell", "coarse_score_radius", "score_radius", "dedupe_deg"):
            v = getattr(self, name)
            if not (is_num(v) and v > 0):
                bad(name, v, "a positive finite number")
        if not (is_num(self.tie_tol) and self.tie_tol >= 0):
            bad("tie_tol", self.tie_tol, "a finite number >= 0")


def hypothesis_rotations(config: IcpPoseConfig) -> np.ndarray:
    """The canonical-frame rotations ``G_k`` (K, 3, 3) of the hypotheses ``R_1 G_k``; ``G_0`` is the identity."""
    kind = config.hypotheses
    if kind == "stage1":
        return np.eye(3)[None]
    if kind == "uniform":
        rest = Rotation.random(config.n_hypotheses - 1, random_state=config.seed).as_matrix().reshape(-1, 3, 3)
        return np.concatenate([np.eye(3)[None], rest])
    G = Rotation.create_group("I" if kind == "icosahedral" else "O").as_matrix()
    ident = int(np.argmin(np.abs(G - np.eye(3)).reshape(len(G), -1).sum(axis=1)))
    return np.concatenate([np.eye(3)[None], np.delete(G, ident, axis=0)])


def _nearest_grid(points: np.ndarray, margin: float, cell: float) -> tuple:
    """Voxel grid over the box of ``points`` (n, 3) plus ``margin`` (metres): per voxel the index of a point
    in the nearest occupied voxel (Euclidean distance transform), so a nearest-point look-up is one array
    read, accurate to about a cell. Returns ``(lo, cell, dims, nearest)``."""
    lo = points.min(axis=0) - margin
    span = points.max(axis=0) + margin - lo
    cell = max(cell, float(span.max()) / _MAX_GRID)
    dims = np.maximum(np.ceil(span / cell).astype(int), 1)
    vox = np.minimum(((points - lo) / cell).astype(int), dims - 1)
    rep = np.full(int(np.prod(dims)), -1, dtype=np.int64)
    rep[np.ravel_multi_index(vox.T, dims)] = np.arange(len(points))  # deterministic: the last point wins
    ind = ndimage.distance_transform_edt((rep < 0).reshape(dims), return_distances=False, return_indices=True)
    return lo, cell, dims, rep[np.ravel_multi_index(ind.reshape(3, -1), dims)]


def _lookup(grid: tuple, x: list[np.ndarray]) -> np.ndarray:
    """Indices of the nearest grid points for coordinates ``x = [x0, x1, x2]`` (arrays of one shape)."""
    lo, cell, dims, nearest = grid
    v = [np.clip((x[k] - lo[k]) * (1.0 / cell), 0, dims[k] - 1).astype(np.int64) for k in range(3)]
    return nearest[(v[0] * dims[1] + v[1]) * dims[2] + v[2]]


def _point_normal_eq(QT: np.ndarray, rT: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton normal equations (H, 6, 6), (H, 6) of weighted point-to-point residuals
    ``r + omega x q + v``, component-major: ``QT``, ``rT`` (H, 3, k), ``w`` (H, k)."""
    QwT = QT * w[:, None, :]
    QQ = np.matmul(QwT, QT.transpose(0, 2, 1))        # sum w q q^T
    QR = np.matmul(QwT, rT.transpose(0, 2, 1))        # sum w q r^T
    H = len(QT)
    A = np.zeros((H, 6, 6))
    A[:, :3, :3] = np.trace(QQ, axis1=1, axis2=2)[:, None, None] * np.eye(3) - QQ
    S = so3.skew(QwT.sum(axis=2))
    A[:, :3, 3:], A[:, 3:, :3], A[:, 3:, 3:] = S, -S, w.sum(axis=1)[:, None, None] * np.eye(3)
    b = np.empty((H, 6))
    b[:, 0], b[:, 1], b[:, 2] = QR[:, 1, 2] - QR[:, 2, 1], QR[:, 2, 0] - QR[:, 0, 2], QR[:, 0, 1] - QR[:, 1, 0]
    b[:, 3:] = (rT * w[:, None, :]).sum(axis=2)
    return A, b


def _plane_covariances(normals: np.ndarray) -> np.ndarray:
    """(n, 3, 3) GICP covariances of surface points: unit spread in the tangent plane, eps along the normal."""
    return np.eye(3) - (1.0 - _GICP_EPS) * normals[:, :, None] * normals[:, None, :]


@dataclass
class _Model:
    mesh: trimesh.Trimesh      # kept so id(mesh) stays unique while cached
    s: float
    points: np.ndarray         # (n, 3) samples of s * C
    normals: np.ndarray        # (n, 3) unit face normals
    scene: object              # open3d RaycastingScene of s * C (exact closest points)
    face_normals: np.ndarray   # (F, 3) unit normals of the scene's triangles
    grid: dict = field(default_factory=dict)  # cell size -> (lo, cell, dims, nearest sample per voxel)
    symmetry: tuple | None = None  # (discrete symmetries (K, 3, 3) incl. identity, axial about z), lazily


@dataclass
class _Candidate:
    R: np.ndarray
    t: np.ndarray
    score: float = -np.inf
    fitness: float = 0.0
    coverage: float = 0.0
    rmse: float = np.inf
    prior_deg: float = 0.0
    coarse_score: float = -np.inf


class IcpPoseStage:
    """Pose stage ``icp``: keeps the stage-1 mesh and scale and re-estimates ``(R, t)`` by multi-hypothesis,
    visible-surface-aware ICP against the masked point-map segment (see the module docstring).

    ``IcpPoseStage(config)`` or ``IcpPoseStage(**settings)`` (the fields of :class:`IcpPoseConfig`)."""

    name = "icp"
    summary = "register the stage-1 mesh to the masked point map (multi-hypothesis ICP)"
    options = IcpPoseConfig

    def __init__(self, config: IcpPoseConfig | None = None, /, **options) -> None:
        self.config = config = options_config(IcpPoseConfig, config, options, "pose stage 'icp' options")
        self._G = hypothesis_rotations(config)
        self._models: dict[tuple[int, float], _Model] = {}
        self._o3d = o3d = import_open3d("pose stage 'icp'")  # here: the rest of rotenv works without open3d
        reg = o3d.pipelines.registration
        self._estimation = {"point_to_plane": reg.TransformationEstimationPointToPlane(),
                            "point_to_point": reg.TransformationEstimationPointToPoint(),
                            "symmetric": reg.TransformationEstimationSymmetric(),
                            "generalized": reg.TransformationEstimationForGeneralizedICP(_GICP_EPS)}
        self.last_candidates: list[_Candidate] = []  # the final candidates of the last refine (diagnostics)

    # ------------------------------------------------------------------ model
    def _model(self, mesh: trimesh.Trimesh, s: float) -> _Model:
        key = (id(mesh), float(s))
        hit = self._models.get(key)
        if hit is not None and hit.mesh is mesh:
            return hit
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
        rng = np.random.default_rng(self.config.seed)
        n = self.config.n_model_points
        face = rng.choice(len(tri), size=n, p=area / area.sum())
        r = rng.random((n, 2))
        flip = r.sum(axis=1) > 1.0
        r[flip] = 1.0 - r[flip]
        pts = tri[face, 0] + r[:, :1] * (tri[face, 1] - tri[face, 0]) + r[:, 1:] * (tri[face, 2] - tri[face, 0])
        o3d = self._o3d
        scene = o3d.t.geometry.RaycastingScene()
        vf = (s * tri.reshape(-1, 3)).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(vf), o3d.core.Tensor(np.arange(len(vf), dtype=np.uint32).reshape(-1, 3)))
        model = _Model(mesh, float(s), s * pts, unit[face], scene, unit)
        if len(self._models) >= 64:
            self._models.clear()
        self._models[key] = model
        return model

    def _grid(self, model: _Model, margin: float) -> tuple:
        """The coarse model samples' :func:`_nearest_grid` (cached per model)."""
        key = (self.config.coarse_cell, margin)
        if key not in model.grid:
            model.grid[key] = _nearest_grid(model.points[:self.config.n_coarse_model_points], margin,
                                            self.config.coarse_cell * model.s)
        return model.grid[key]

    def _visibility(self, model: _Model, R: np.ndarray, t: np.ndarray, n: int | None = None,
                    split: bool = False):
        """(H, n) bool: sample j is seen by the camera at pose h, i.e. its normal faces the camera and the ray
        from the camera centre to it meets the mesh no earlier than it (open3d ray casting, cast for the
        facing samples only; self-occlusion by the object itself, not by other objects). ``R`` (H, 3, 3),
        ``t`` (H, 3); the first ``n`` samples (default all). ``split=True`` returns ``(facing, unoccluded)``
        instead, with back-facing samples counted unoccluded: the coarse pass re-tests facing every
        iteration (cheap) and keeps the occlusion test of the round's start."""
        o3d = self._o3d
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

    def _image_centroid(self, model: _Model, R: np.ndarray, t: np.ndarray, n: int | None = None) -> np.ndarray:
        """(H, 3) canonical-frame centroid of the seen samples (and the (H, n) seen mask) weighted by their
        pixel density, as the point
        map samples the surface: ``cos(incidence) / range^2`` (a surface seen head-on and close gets more
        pixels). Matching it to the segment's centroid gives a hypothesis its starting translation."""
        P, Nrm = model.points[:n], model.normals[:n]
        vis = self._visibility(model, R, t, n)
        cam = -np.einsum("hji,hj->hi", R, t)
        d = P[None] - cam[:, None]
        r2 = np.einsum("hnj,hnj->hn", d, d)
        w = vis * np.maximum(-np.einsum("hnj,nj->hn", d, Nrm), 0.0) / (r2 * np.sqrt(r2))
        w_sum = w.sum(axis=1, keepdims=True)
        flat = w_sum[:, 0] <= 0
        w[flat], w_sum[flat] = 1.0, len(P)
        return np.matmul(w, P) / w_sum, vis

    def _visible(self, model: _Model, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points and normals of the samples seen at pose (R, t)."""
        vis = self._visibility(model, R[None], t[None])[0]
        return model.points[vis] @ R.T + t, model.normals[vis] @ R.T

    # ------------------------------------------------------------------ passes
    def _coarse(self, model: _Model, X: np.ndarray, dense: np.ndarray, ogrid: tuple, overhang: float,
                R: np.ndarray, t: np.ndarray, unocc: np.ndarray, radius: float,
                iters: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Batched ICP of the segment for all hypotheses ``R`` (H, 3, 3), ``t`` (H, 3) at once; returns the
        refined poses and the coarse score (H,).

        A sample counts as seen when it faces the camera (tested every iteration) and ``unocc`` (H, m)
        (:meth:`_visibility` with ``split``, from the round's start) allows it. Residuals, each iteration a
        damped Gauss-Newton step: every point of ``X`` (n, 3) to its nearest seen sample (point-to-plane +
        0.1 x point-to-point), and every seen sample of a fixed subset that lies farther than ``overhang``
        (scaled by 1 / cos incidence) from all points of ``dense`` to its nearest one (point-to-point, as in
        :meth:`_bidirectional`). Nearest neighbours come from voxel grids (:func:`_nearest_grid`; ``ogrid``
        is the one of ``dense``), accurate to about a cell."""
        cfg = self.config
        mgrid = self._grid(model, radius)
        P, N = model.points[:cfg.n_coarse_model_points], model.normals[:cfg.n_coarse_model_points]
        m = len(P)
        nb = min(m, _N_BACKWARD)                             # the first nb samples check for overhang
        Ps, Ns = P[:nb], N[:nb]
        PT, NT, DT = P.T.copy(), N.T.copy(), dense.T.copy()  # component-major: (3, m), (3, m), (3, M)
        Pn, PsNs, Ps2 = np.einsum("ij,ij->i", P, N), np.einsum("ij,ij->i", Ps, Ns), np.einsum("ij,ij->i", Ps, Ps)
        r2max = radius * radius
        H, n = len(R), len(X)
        rows = np.arange(H)[:, None] * m
        unocc_sub = unocc[:, :nb]
        unocc = unocc.ravel()
        for it in range(iters + 1):
            RT = R.transpose(0, 2, 1)
            cam = -np.matmul(RT, t[..., None])[..., 0]            # camera centres, canonical frame
            # forward: segment points in the canonical frame, R^T (x - t), to their nearest seen samples
            QT = (RT.reshape(-1, 3) @ X.T).reshape(H, 3, n) + cam[..., None]
            j = _lookup(mgrid, [QT[:, 0], QT[:, 1], QT[:, 2]])
            pT, nT = PT[:, j].transpose(1, 0, 2), NT[:, j].transpose(1, 0, 2)
            rT = QT - pT
            r0, r1, r2 = rT[:, 0], rT[:, 1], rT[:, 2]
            n0, n1, n2 = nT[:, 0], nT[:, 1], nT[:, 2]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            facing = Pn[j] < n0 * cam[:, 0:1] + n1 * cam[:, 1:2] + n2 * cam[:, 2:3]   # n . (p - cam) < 0
            w = ((d2 < r2max) & facing & unocc[rows + j]).astype(np.float64)
            rpl = r0 * n0 + r1 * n1 + r2 * n2
            # backward: subset samples seen at a fair angle, in the camera frame, to their nearest segment
            # points; the overhang test is scaled by the point map's expected spacing (~ 1 / cos incidence)
            cos = -(PsNs[None] - cam @ Ns.T) / np.sqrt(np.maximum(
                Ps2[None] - 2.0 * cam @ Ps.T + (cam * cam).sum(axis=1)[:, None], 1e-18))
            CT = (R.reshape(-1, 3) @ Ps.T).reshape(H, 3, nb) + t[..., None]
            i = _lookup(ogrid, [CT[:, 0], CT[:, 1], CT[:, 2]])
            xT = DT[:, i].transpose(1, 0, 2)
            eT = xT - CT
            g2 = eT[:, 0] ** 2 + eT[:, 1] ** 2 + eT[:, 2] ** 2
            if it == iters:
                break
            thr2 = (overhang / np.maximum(cos, _MIN_COS)) ** 2
            wb = (unocc_sub & (cos > _MIN_COS) & (g2 > thr2) & (g2 < r2max)).astype(np.float64)
            # point-to-plane rows (q x n, n) . (omega, v) + rpl for q' = q + omega x q + v
            q0, q1, q2 = QT[:, 0], QT[:, 1], QT[:, 2]
            JT = np.stack([q1 * n2 - q2 * n1, q2 * n0 - q0 * n2, q0 * n1 - q1 * n0, n0, n1, n2], axis=1)
            JwT = JT * w[:, None, :]
            A = np.matmul(JwT, JT.transpose(0, 2, 1))
            b = np.matmul(JwT, rpl[..., None])[..., 0]
            A2, b2 = _point_normal_eq(QT, rT, _W_POINT * w)
            qbT = np.matmul(RT, xT - t[..., None])               # segment points, canonical frame
            A3, b3 = _point_normal_eq(qbT, qbT - Ps.T[None], wb)
            A = A + A2 + A3 + (_DAMPING * np.maximum(w.sum(axis=1), 1.0))[:, None, None] * np.eye(6)
            x = -np.linalg.solve(A, (b + b2 + b3)[..., None])[..., 0]
            R = np.matmul(R, so3.exp(x[:, :3]).transpose(0, 2, 1))   # q' = A q + v  =>  R' = R A^T
            t = t - np.matmul(R, x[:, 3:, None])[..., 0]               #                 t' = t - R' v
        tau = cfg.coarse_score_radius * model.s
        inl = w * (d2 < tau * tau)
        mean_res = (inl * np.abs(rpl)).sum(axis=1) / np.maximum(inl.sum(axis=1), 1.0)
        wc = unocc_sub * np.maximum(cos, 0.0)  # as in score(): weighted by the pixels a sample should get
        cover = (wc * (g2 < tau * tau)).sum(axis=1) / np.maximum(wc.sum(axis=1), 1e-12)
        return R, t, inl.mean(axis=1) + cover - mean_res / tau

    def _fine(self, method: str, src_pcd, obs: np.ndarray, dense: np.ndarray, dense_tree: cKDTree,
              overhang: float, model: _Model, R: np.ndarray, t: np.ndarray, radius: float,
              iters: int) -> tuple[np.ndarray, np.ndarray]:
        if method == "bidirectional":
            return self._bidirectional(obs, dense, dense_tree, overhang, model, R, t, radius, iters)
        o3d = self._o3d
        reg = o3d.pipelines.registration
        tp, tn = self._visible(model, R, t)
        tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tp))
        tgt.normals = o3d.utility.Vector3dVector(tn)
        crit = reg.ICPConvergenceCriteria(1e-7, 1e-7, iters)
        if method == "generalized":
            tgt.covariances = o3d.utility.Matrix3dVector(_plane_covariances(tn))
            res = reg.registration_generalized_icp(src_pcd, tgt, radius, np.eye(4), self._estimation[method], crit)
        else:
            res = reg.registration_icp(src_pcd, tgt, radius, np.eye(4), self._estimation[method], crit)
        T = np.asarray(res.transformation)  # T @ segment ~ model, so the model moves by T^-1
        A, b = T[:3, :3], T[:3, 3]
        return so3.project(A.T @ R), A.T @ (t - b)

    def _bidirectional(self, obs: np.ndarray, dense: np.ndarray, dense_tree: cKDTree, overhang: float,
                       model: _Model, R: np.ndarray, t: np.ndarray, radius: float,
                       iters: int) -> tuple[np.ndarray, np.ndarray]:
        """ICP with correspondences both ways, a damped Gauss-Newton step per iteration. Forward: each point
        of ``obs`` to its exact closest point on the mesh (open3d ``compute_closest_points``; no sampling
        bias) at a camera-facing triangle, point-to-plane. Backward: each seen sample that overhangs the
        segment, i.e. lies farther than ``overhang / cos incidence`` from every point of ``dense``, to its
        nearest segment point (kd-tree), point-to-point by the excess over that distance; likewise each
        segment point farther than ``overhang`` from the mesh. The overhang pairs pull back a model that
        slid along a flat face or past the segment's edge, which costs point-to-plane nothing."""
        vis = self._visibility(model, R[None], t[None])[0]
        M, Nm = model.points[vis], model.normals[vis]
        dv = M + R.T @ t  # sample minus camera centre, canonical frame
        cos = -np.einsum("ij,ij->i", dv, Nm) / np.linalg.norm(dv, axis=1)
        thr = np.where(cos > _MIN_COS, overhang / np.maximum(cos, _MIN_COS), np.inf)  # as in _coarse
        o3d = self._o3d
        for _ in range(iters):
            Q = (obs - t) @ R                                   # segment, canonical frame
            # forward: exact closest points on the mesh (no sampling bias), at camera-facing triangles
            ans = model.scene.compute_closest_points(o3d.core.Tensor(Q.astype(np.float32)))
            pf = ans["points"].numpy().astype(np.float64)
            nf = model.face_normals[ans["primitive_ids"].numpy().astype(np.int64)]
            cam = -R.T @ t
            f = (np.einsum("ij,ij->i", Q - pf, Q - pf) < radius * radius) & (np.einsum("ij,ij->i", nf, pf - cam) < 0)
            qf, pf, nf = Q[f], pf[f], nf[f]
            d, k = dense_tree.query(M @ R.T + t, distance_upper_bound=radius)
            g = np.isfinite(d) & (d > thr)
            qb, pb = (dense[k[g]] - t) @ R, M[g]
            pb = qb + (pb - qb) * (1.0 - thr[g] / d[g])[:, None]  # pull by the excess over the threshold
            if len(qf) < 6:
                break
            J = np.hstack([np.cross(qf, nf), nf])
            A = J.T @ J
            b = J.T @ np.einsum("ij,ij->i", qf - pf, nf)
            # segment points off the model by more than the overhang distance pull too (by the excess)
            df = np.linalg.norm(qf - pf, axis=1)
            o = df > overhang
            qo = qf[o]
            po = qo + (pf[o] - qo) * (1.0 - overhang / df[o])[:, None]
            for q, p in ((qb, pb), (qo, po)):  # point-to-point terms
                if len(q):
                    Ap, bp = _point_normal_eq(q.T[None], (q - p).T[None], np.ones((1, len(q))))
                    A, b = A + Ap[0], b + bp[0]
            A += _DAMPING * max(len(qf) + len(qb), 1) * np.eye(6)
            x = -np.linalg.solve(A, b)
            R = R @ so3.exp(x[None, :3])[0].T
            t = t - R @ x[3:]
            if np.abs(x[:3]).max() < _CONVERGED and np.abs(x[3:]).max() < _CONVERGED * model.s:
                break
        return so3.project(R), t

    def score(self, model: _Model, cand: _Candidate, obs: np.ndarray, dense_tree: cKDTree) -> _Candidate:
        """Fill in ``cand``'s fitness, coverage, rmse and score (module docstring, step 6): fitness and rmse
        from the segment points ``obs``, coverage against ``dense_tree`` (a tree of all of them)."""
        cfg = self.config
        tau = cfg.score_radius * model.s
        o3d = self._o3d
        q = (obs - cand.t) @ cand.R  # the segment in the (scaled) canonical frame
        ans = model.scene.compute_closest_points(o3d.core.Tensor(q.astype(np.float32)))
        p = ans["points"].numpy().astype(np.float64)
        fid = ans["primitive_ids"].numpy().astype(np.int64)
        d = np.linalg.norm(q - p, axis=1)
        cam = -cand.R.T @ cand.t
        facing = np.einsum("ij,ij->i", model.face_normals[fid], p - cam) < 0.0
        inl = (d < tau) & facing
        cand.fitness = float(inl.mean())
        cand.rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else tau
        # coverage: seen samples near a segment point, each weighted by the pixels it should get (cos / r^2)
        seen = self._visibility(model, cand.R[None], cand.t[None])[0]
        M = model.points[seen]
        dv = M - cam
        r2 = np.einsum("ij,ij->i", dv, dv)
        w = np.maximum(-np.einsum("ij,ij->i", dv, model.normals[seen]), 0.0) / (r2 * np.sqrt(r2))
        d_mod, _ = dense_tree.query(M @ cand.R.T + cand.t, distance_upper_bound=tau)
        cand.coverage = float((w * np.isfinite(d_mod)).sum() / max(w.sum(), 1e-300))
        cand.score = cand.fitness - cand.rmse / tau
        if cfg.scoring == "fitness_coverage":
            cand.score += cand.coverage
        return cand

    def _symmetry(self, model: _Model) -> tuple[np.ndarray, bool]:
        """The mesh's own rotational symmetries about the canonical origin: the rotations of the cube group
        that map it onto itself (mean exact distance of moved samples to the mesh under ``_SYM_TOL s``; a
        box has its half turns, a can its flips) and whether it is a solid of revolution about canonical z
        (tested at two turns that no polygonal section shares). Computed once per model."""
        if model.symmetry is None:
            o3d = self._o3d
            P = model.points[:_N_SYM]
            def dist(S: np.ndarray) -> np.ndarray:  # (K, 3, 3) -> (K,) mean distance of S P to the mesh
                q = np.matmul(S, P.T).transpose(0, 2, 1).reshape(-1, 3).astype(np.float32)
                d = model.scene.compute_distance(o3d.core.Tensor(q)).numpy()
                return d.reshape(len(S), -1).mean(axis=1)
            G = hypothesis_rotations(IcpPoseConfig(hypotheses="cube"))
            keep = dist(G) < _SYM_TOL * model.s
            keep[0] = True
            turns = Rotation.from_euler("z", [[37.0], [101.0]], degrees=True).as_matrix()
            model.symmetry = (G[keep], bool((dist(turns) < _SYM_TOL * model.s).all()))
        return model.symmetry

    def _nearest_equivalent(self, model: _Model, R: np.ndarray, R1: np.ndarray) -> np.ndarray:
        """Of the rotations ``R S`` (S a symmetry of the mesh, a turn about z for a solid of revolution) that
        place the mesh identically, the one closest to ``R1``."""
        Ss, axial = self._symmetry(model)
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

    def _distinct(self, R: np.ndarray, t: np.ndarray, score: np.ndarray, k: int, s: float) -> list[int]:
        """Indices of the ``k`` best-scoring poses, skipping any within ``dedupe_deg`` and ``0.1 s`` of one
        already taken."""
        out: list[int] = []
        for h in np.argsort(-score, kind="stable"):
            if all(so3.relative_angle_deg(R[h], R[i]) > self.config.dedupe_deg or np.linalg.norm(t[h] - t[i]) > 0.1 * s
                   for i in out):
                out.append(int(h))
                if len(out) == k:
                    break
        return out

    # ------------------------------------------------------------------ API
    def refine(self, observation: Observation, i: int, stage1: ObjectRecon) -> ObjectRecon:
        """The pose-stage interface: register ``stage1``'s mesh to object ``i``'s masked point-map segment in
        ``observation`` (:meth:`register`). Only the point map is used (visibility comes from ray casting the
        mesh, not from the image)."""
        return self.register(stage1, observation.object_points(i))

    def register(self, recon: ObjectRecon, observed_points: np.ndarray) -> ObjectRecon:
        """Re-estimate ``(R, t)`` of ``recon`` from the object's segment ``observed_points`` (M, 3) (camera
        frame, metres); mesh and scale are kept. Raises :class:`ReconstructionFailed` for a segment with
        fewer than ``min_points`` valid points.

        open3d's ICP runs single-threaded meanwhile (its threaded reductions change the last bits from run
        to run; on these sizes one thread is no slower); the previous thread count is restored."""
        util = self._o3d.utility
        threads = util.get_max_threads()
        util.set_max_threads(1)
        try:
            return self._refine(recon, observed_points)
        finally:
            util.set_max_threads(threads)

    def _refine(self, recon: ObjectRecon, observed_points: np.ndarray) -> ObjectRecon:
        cfg = self.config
        obs_all = np.asarray(observed_points, dtype=np.float64).reshape(-1, 3)
        obs_all = obs_all[np.isfinite(obs_all).all(axis=1) & (obs_all[:, 2] > 0)]
        if len(obs_all) < cfg.min_points:
            raise ReconstructionFailed(f"pose stage icp: the segment has {len(obs_all)} valid points; "
                                       f"at least {cfg.min_points} needed")
        s = float(recon.s)
        if not (math.isfinite(s) and s > 0):
            raise ReconstructionFailed(f"pose stage icp: stage-1 scale {recon.s} is not positive")
        R1 = np.asarray(recon.R, dtype=np.float64)
        if R1.shape != (3, 3) or not np.isfinite(R1).all():
            raise ReconstructionFailed("pose stage icp: stage-1 rotation is not a finite (3, 3) matrix")
        R1 = so3.project(R1)
        model = self._model(recon.canonical_mesh, s)
        rng = np.random.default_rng(cfg.seed)
        fine = obs_all if len(obs_all) <= cfg.n_fine_points else \
            obs_all[np.sort(rng.choice(len(obs_all), cfg.n_fine_points, replace=False))]
        coarse = fine if len(fine) <= cfg.n_coarse_points else \
            fine[np.sort(rng.choice(len(fine), cfg.n_coarse_points, replace=False))]

        # hypotheses; translation from the seen samples' (pixel-density weighted) centroid
        R = np.matmul(R1[None], self._G)
        c_obs = obs_all.mean(axis=0)
        t = c_obs - R @ model.points.mean(axis=0)
        nc = cfg.n_coarse_model_points
        centroid, _ = self._image_centroid(model, R, t, nc)
        t = c_obs - np.einsum("hij,hj->hi", R, centroid)
        t1 = np.asarray(recon.t, dtype=np.float64).reshape(-1)
        if t1.shape == (3,) and np.isfinite(t1).all():  # and the stage-1 pose exactly as given
            R, t = np.concatenate([R1[None], R]), np.concatenate([t1[None], t])

        # coarse pass: screening rounds (successive halving), a last round, spins
        dense = obs_all if len(obs_all) <= _MAX_DENSE else \
            obs_all[np.sort(rng.choice(len(obs_all), _MAX_DENSE, replace=False))]
        dense_tree = cKDTree(dense)  # every segment point (capped): coverage and overhang need the density
        # a seen sample farther than this from every segment point overhangs the segment: twice the
        # segment's typical point spacing (floored, against duplicated points)
        overhang = max(_OVERHANG * float(np.median(dense_tree.query(fine, k=2)[0][:, 1])), _MIN_OVERHANG * s)
        radius = cfg.max_corr[0] * s
        ogrid = _nearest_grid(dense, radius, cfg.coarse_cell * s)
        rounds = cfg.screen_iterations + (cfg.iterations[0],)
        for rnd, iters in enumerate(rounds):
            _, unocc = self._visibility(model, R, t, nc, split=True)
            R, t, coarse_score = self._coarse(model, coarse, dense, ogrid, max(overhang, cfg.coarse_cell * s), R, t,
                                              unocc, radius, iters)
            if rnd < len(rounds) - 1:
                n_keep = max(2 * cfg.top_k, int(math.ceil(cfg.screen_keep * len(R))))
                keep = np.sort(np.argsort(-coarse_score, kind="stable")[:n_keep])
                R, t = R[keep], t[keep]
        if cfg.spins > 1 and cfg.spin_candidates > 0:
            # spin the best few about their canonical z: a shape that is nearly a solid of revolution (a
            # mug and its handle) fits its body at any spin, and ICP cannot turn it onto a small feature
            best = self._distinct(R, t, coarse_score, cfg.spin_candidates, s)
            ang = 2.0 * np.pi * np.arange(1, cfg.spins) / cfg.spins
            Rz = Rotation.from_euler("z", ang[:, None]).as_matrix()
            Rs = np.concatenate([np.matmul(R[h][None], Rz) for h in best])
            ts = np.repeat(t[best], len(ang), axis=0)
            centroid, _ = self._image_centroid(model, Rs, ts, nc)
            ts = c_obs - np.einsum("hij,hj->hi", Rs, centroid)
            _, unocc = self._visibility(model, Rs, ts, nc, split=True)
            Rs, ts, sc = self._coarse(model, coarse, dense, ogrid, max(overhang, cfg.coarse_cell * s), Rs, ts,
                                      unocc, radius, cfg.iterations[0])
            R, t, coarse_score = np.concatenate([R, Rs]), np.concatenate([t, ts]), np.concatenate([coarse_score, sc])
        kept = [_Candidate(so3.project(R[h]), t[h].copy(), coarse_score=float(coarse_score[h]))
                for h in self._distinct(R, t, coarse_score, cfg.top_k, s)]

        # fine passes on the survivors
        o3d = self._o3d
        fine_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(fine))
        if any(m in ("symmetric", "generalized") for m in cfg.methods):  # these need the segment's normals
            fine_pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(12))
            fine_pcd.orient_normals_towards_camera_location(np.zeros(3))
            fine_pcd.covariances = o3d.utility.Matrix3dVector(_plane_covariances(np.asarray(fine_pcd.normals)))
        for n, c in enumerate(kept):
            self.score(model, c, fine, dense_tree)
            for j in range(1, len(cfg.max_corr)):
                Rj, tj = self._fine(cfg.methods[j - 1], fine_pcd, fine, dense, dense_tree, overhang, model, c.R, c.t,
                                    cfg.max_corr[j] * s, cfg.iterations[j])
                new = self.score(model, _Candidate(Rj, tj, coarse_score=c.coarse_score), fine, dense_tree)
                if new.score >= c.score:  # a pass that makes the fit worse (a degenerate flat view) is undone
                    c = new
            c.prior_deg = so3.relative_angle_deg(c.R, R1)
            kept[n] = c
        self.last_candidates = kept
        best_score = max(c.score for c in kept)
        best = min((c for c in kept if c.score >= best_score - cfg.tie_tol), key=lambda c: c.prior_deg)
        R_out = self._nearest_equivalent(model, best.R, R1) if cfg.symmetric_choice else best.R
        return ObjectRecon(recon.canonical_mesh, R_out, best.t, s)


__all__ = ["HYPOTHESIS_KINDS", "ICP_METHODS", "IcpPoseConfig", "IcpPoseStage", "SCORING_RULES",
           "hypothesis_rotations"]
