"""Pose stage ``icp``: the second stage of the two-stage pipeline (DESIGN section 6).

The paper's two-stage pipeline keeps SAM3D's canonical mesh and scale and replaces its layout branch with
FoundationPose. :class:`IcpPoseStage` plays FoundationPose's role with geometry instead of a learned
scorer: it keeps the stage-1 canonical mesh ``C`` and scale ``s`` and re-estimates the camera-space pose
``(R, t)`` (``X = s R C + t``, OpenCV camera frame) by registering the scaled mesh to the object's masked
point-map segment. Everything is deterministic for a config (seeded sampling, no threads in the logic).

1. **Model.** ``n_model_points`` area-weighted samples of ``s C`` with their face normals, a nearest-sample
   voxel grid of them (cell ``coarse_cell * s``) and an exact closest-point structure (open3d
   ``RaycastingScene``) of ``s C``; cached per mesh object and scale.
2. **Hypotheses.** ``R_h = R_1 G_k`` for the stage-1 rotation ``R_1`` and a set ``{G_k}`` of canonical-frame
   rotations that starts with the identity (so ``R_1`` itself is always tried): the 60 rotations of the
   icosahedral group (default; every rotation lies within 44 deg of one of them), the 24 of the cube group
   (within 62 deg), ``n_hypotheses`` seeded uniform draws, or ``R_1`` alone. Each starts with the translation
   that puts the centroid of its *visible* model samples on the centroid of the segment.
3. **Visible surface.** The point map sees one side of the object: at every pose the model is cut to the
   samples whose normal faces the camera (``n_cam . x_cam < 0``, back-face culling; self-occlusion and
   occlusion by other objects are not modelled). Correspondences only ever go to visible samples.
4. **Coarse pass** (``max_corr[0]``, ``iterations[0]``), all hypotheses at once, vectorised: ICP of
   ``n_coarse_points`` segment points onto the visible samples (nearest sample from the voxel grid,
   correspondences within ``max_corr[0] * s``), each step a damped Gauss-Newton solve of point-to-plane
   plus ``0.1 x`` point-to-point residuals (the point-to-point term keeps flat views from sliding).
   Hypotheses are then ranked by the coarse score, near-duplicates (within ``dedupe_deg`` and ``0.1 s``)
   merged, and the best ``top_k`` go on.
5. **Fine passes** (``max_corr[1:]``, ``iterations[1:]``): open3d ``registration_icp`` (``method``;
   default point-to-plane with the mesh's exact normals) of up to ``n_fine_points`` segment points onto
   the visible samples, the visible set recomputed before each pass. A pass that lowers the candidate's
   score is undone.
6. **Score and choice** (:meth:`IcpPoseStage.score`), at ``tau = score_radius * s`` with exact point-to-
   mesh distances: ``fitness`` = fraction of segment points within ``tau`` of the mesh at a camera-facing
   triangle, ``rmse`` = RMS distance of those inliers, ``coverage`` = fraction of the visible samples within
   ``tau`` of a segment point. ``scoring="fitness_coverage"`` (default) ranks by
   ``fitness + coverage - rmse / tau``; ``scoring="fitness_rmse"`` by ``fitness - rmse / tau`` (open3d's
   criterion: fitness first, RMSE for the rest). Candidates within ``tie_tol`` of the best score are taken
   as geometrically indistinguishable (a symmetric object's equivalent poses, a hidden mug handle): among
   them the one closest in rotation to the stage-1 rotation wins, so stage 1's choice survives where the
   geometry cannot decide.

Failure: a segment with fewer than ``min_points`` valid points raises :class:`ReconstructionFailed`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.recon.base import ObjectRecon, ReconstructionFailed

HYPOTHESIS_KINDS = ("icosahedral", "cube", "uniform", "stage1")
_GROUP_SIZE = {"icosahedral": 60, "cube": 24, "stage1": 1}
SCORING_RULES = ("fitness_coverage", "fitness_rmse")
ICP_METHODS = ("point_to_plane", "point_to_point", "symmetric", "generalized", "bidirectional")
_GICP_EPS = 1e-3
_W_POINT = 0.1      # weight of the point-to-point residuals in the coarse pass
_DAMPING = 1e-6     # Levenberg damping of the coarse pass, x (number of correspondences)
_MAX_GRID = 64      # voxels per axis at most (the cell grows beyond)
_VIS_EPS = 2e-3     # a ray may stop this much (x s) short of a sample that still counts as seen


@dataclass(frozen=True)
class IcpPoseConfig:
    """Settings of :class:`IcpPoseStage`. Distances are fractions of the object's scale ``s`` (its largest
    extent in metres)."""

    hypotheses: str = "icosahedral"          # one of HYPOTHESIS_KINDS
    n_hypotheses: int | None = None          # "uniform": how many (>= 1, the first is R_1); others: None or the set's size
    top_k: int = 4                           # distinct hypotheses kept after the coarse pass
    n_model_points: int = 800                # samples of the scaled canonical mesh
    n_coarse_points: int = 100               # segment points of the coarse pass
    n_fine_points: int = 600                 # segment points of the fine passes and the score
    max_corr: tuple[float, ...] = (0.25, 0.08, 0.03)  # correspondence radius per pass (coarse first), x s
    iterations: tuple[int, ...] = (15, 10, 10)        # ICP iterations per pass
    methods: tuple[str, ...] = ("bidirectional", "point_to_plane")  # the fine passes' ICP_METHODS
    coarse_cell: float = 0.03                # voxel of the coarse pass's nearest-sample grid, x s
    coarse_score_radius: float = 0.06        # inlier radius of the coarse ranking, x s
    scoring: str = "fitness_coverage"        # one of SCORING_RULES
    score_radius: float = 0.03               # inlier radius of the final score, x s
    tie_tol: float = 0.02                    # scores within this of the best count as tied
    dedupe_deg: float = 10.0                 # coarse results closer than this (and 0.1 s) are one candidate
    min_points: int = 30                     # fewer valid segment points: ReconstructionFailed
    seed: int = 0

    def __post_init__(self) -> None:
        def bad(name: str, value, expected: str) -> None:
            raise ValueError(f"IcpPoseConfig.{name} = {value!r}: expected {expected}")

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
        for name, lo in (("top_k", 1), ("n_model_points", 20), ("n_coarse_points", 10),
                         ("n_fine_points", 10), ("min_points", 6)):
            v = getattr(self, name)
            if not (is_int(v) and v >= lo):
                bad(name, v, f"an int >= {lo}")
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


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _orthonormal(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(R)
    return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt


def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues, batched: (H, 3) rotation vectors -> (H, 3, 3)."""
    th = np.linalg.norm(w, axis=-1)[:, None, None]
    K = _skew(w)
    small = th < 1e-9
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(ths) / ths)
    b = np.where(small, 0.5, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a * K + b * (K @ K)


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

    def __init__(self, config: IcpPoseConfig | None = None, **kwargs) -> None:
        if config is not None and kwargs:
            raise InvalidConfigError("pose stage 'icp': give an IcpPoseConfig or keyword settings, not both")
        if config is None:
            allowed = sorted(f.name for f in fields(IcpPoseConfig))
            unknown = sorted(set(kwargs) - set(allowed))
            if unknown:
                raise InvalidConfigError(f"pose stage 'icp' got unknown settings {unknown}; allowed: {allowed}")
            try:
                config = IcpPoseConfig(**kwargs)
            except (TypeError, ValueError) as e:
                raise InvalidConfigError(f"pose stage 'icp' with {kwargs}: {e}") from e
        elif not isinstance(config, IcpPoseConfig):
            raise InvalidConfigError(f"pose stage 'icp': config must be an IcpPoseConfig, got {type(config).__name__}")
        self.config = config
        self._G = hypothesis_rotations(config)
        self._models: dict[tuple[int, float], _Model] = {}
        import open3d as o3d  # here, not at module import: the rest of rotenv works without open3d

        self._o3d = o3d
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
        """Voxel grid over the model's box plus ``margin`` (metres): per voxel the index of a sample in the
        nearest occupied voxel (Euclidean distance transform), so a lookup is one array read."""
        key = (self.config.coarse_cell, margin)
        hit = model.grid.get(key)
        if hit is not None:
            return hit
        P = model.points
        lo = P.min(axis=0) - margin
        span = P.max(axis=0) + margin - lo
        cell = max(self.config.coarse_cell * model.s, float(span.max()) / _MAX_GRID)
        dims = np.maximum(np.ceil(span / cell).astype(int), 1)
        vox = np.minimum(((P - lo) / cell).astype(int), dims - 1)
        flat = np.ravel_multi_index(vox.T, dims)
        rep = np.full(int(np.prod(dims)), -1, dtype=np.int64)
        rep[flat] = np.arange(len(P))  # deterministic: the last sample of a voxel represents it
        empty = (rep < 0).reshape(dims)
        ind = ndimage.distance_transform_edt(empty, return_distances=False, return_indices=True)
        nearest = rep[np.ravel_multi_index(ind.reshape(3, -1), dims)]
        out = (lo, cell, dims, nearest)
        model.grid[key] = out
        return out

    def _visibility(self, model: _Model, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(H, n) bool: sample j is seen by the camera at pose h, i.e. its normal faces the camera and the ray
        from the camera centre to it meets the mesh no earlier than it (open3d ray casting; self-occlusion
        by the object itself, not by other objects). ``R`` (H, 3, 3), ``t`` (H, 3)."""
        o3d = self._o3d
        P = model.points
        cam = -np.einsum("hji,hj->hi", R, t)                 # camera centres in the canonical frame
        d = P[None] - cam[:, None]                            # (H, n, 3)
        facing = np.einsum("hnj,nj->hn", d, model.normals) < 0.0
        L = np.linalg.norm(d, axis=2)
        rays = np.concatenate([np.broadcast_to(cam[:, None], d.shape), d / L[..., None]], axis=2)
        hit = model.scene.cast_rays(o3d.core.Tensor(rays.reshape(-1, 6).astype(np.float32)))["t_hit"].numpy()
        seen = hit.reshape(L.shape) >= L - _VIS_EPS * model.s
        vis = facing & seen
        few = vis.sum(axis=1) < 3
        vis[few] = facing[few] if facing[few].sum() >= 3 else True  # degenerate views: fall back
        return vis

    def _image_centroid(self, model: _Model, R: np.ndarray, t: np.ndarray) -> np.ndarray:
        """(H, 3) canonical-frame centroid of the seen samples weighted by their pixel density, as the point
        map samples the surface: ``cos(incidence) / range^2`` (a surface seen head-on and close gets more
        pixels). Matching it to the segment's centroid gives a hypothesis its starting translation."""
        vis = self._visibility(model, R, t)
        cam = -np.einsum("hji,hj->hi", R, t)
        d = model.points[None] - cam[:, None]
        r2 = np.einsum("hnj,hnj->hn", d, d)
        w = vis * np.maximum(-np.einsum("hnj,nj->hn", d, model.normals), 0.0) / (r2 * np.sqrt(r2))
        w_sum = w.sum(axis=1, keepdims=True)
        flat = w_sum[:, 0] <= 0
        w[flat], w_sum[flat] = 1.0, len(model.points)
        return np.matmul(w, model.points) / w_sum

    def _visible(self, model: _Model, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points and normals of the samples seen at pose (R, t)."""
        vis = self._visibility(model, R[None], t[None])[0]
        return model.points[vis] @ R.T + t, model.normals[vis] @ R.T

    # ------------------------------------------------------------------ passes
    def _coarse(self, model: _Model, X: np.ndarray, R: np.ndarray, t: np.ndarray, radius: float,
                iters: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Batched ICP of the segment ``X`` (n, 3) for all hypotheses ``R`` (H, 3, 3), ``t`` (H, 3); returns
        the refined poses and the coarse score (H,). Written on (H, n) component arrays: numpy's batched
        small-matrix routines cost more than the arithmetic here."""
        lo, cell, dims, nearest = self._grid(model, radius)
        P, N = model.points, model.normals
        Px, Py, Pz = P.T
        Nx, Ny, Nz = N.T
        inv = 1.0 / cell
        r2max = radius * radius
        X0, X1, X2 = X.T
        H, m = len(R), len(P)
        eye3 = np.eye(3)
        rows = np.arange(H)[:, None] * m
        for it in range(iters + 1):
            if it in (0, iters // 2):  # the seen samples of each hypothesis, refreshed half-way
                seen = self._visibility(model, R, t).ravel()
            D0, D1, D2 = X0 - t[:, 0:1], X1 - t[:, 1:2], X2 - t[:, 2:3]
            Q = [D0 * R[:, 0, k:k + 1] + D1 * R[:, 1, k:k + 1] + D2 * R[:, 2, k:k + 1] for k in range(3)]
            v = [np.clip((Q[k] - lo[k]) * inv, 0, dims[k] - 1).astype(np.int64) for k in range(3)]
            j = nearest[(v[0] * dims[1] + v[1]) * dims[2] + v[2]]
            n0, n1, n2 = Nx[j], Ny[j], Nz[j]
            r0, r1, r2 = Q[0] - Px[j], Q[1] - Py[j], Q[2] - Pz[j]
            d2 = r0 * r0 + r1 * r1 + r2 * r2
            w = ((d2 < r2max) & seen[rows + j]).astype(np.float64)
            rpl = r0 * n0 + r1 * n1 + r2 * n2
            if it == iters:
                break
            # point-to-plane: residual rpl, Jacobian (q x n, n) w.r.t. (omega, v) of q' = q + omega x q + v
            J = np.stack([Q[1] * n2 - Q[2] * n1, Q[2] * n0 - Q[0] * n2, Q[0] * n1 - Q[1] * n0, n0, n1, n2], axis=1)
            Jw = J * w[:, None, :]
            A = np.matmul(Jw, J.transpose(0, 2, 1))
            b = np.einsum("hkn,hn->hk", Jw, rpl)
            # point-to-point: residual r + omega x q + v, normal equations in closed form
            Qm = np.stack(Q, axis=1)                                   # (H, 3, n)
            Qw = Qm * w[:, None, :]
            sw, sq = w.sum(axis=1), Qw.sum(axis=2)
            App = np.zeros((H, 6, 6))
            App[:, :3, :3] = np.einsum("hkn,hkn->h", Qw, Qm)[:, None, None] * eye3 - np.matmul(Qw, Qm.transpose(0, 2, 1))
            S = _skew(sq)
            App[:, :3, 3:], App[:, 3:, :3], App[:, 3:, 3:] = S, -S, sw[:, None, None] * eye3
            rw0, rw1, rw2 = r0 * w, r1 * w, r2 * w
            bpp = np.stack([(Q[1] * rw2 - Q[2] * rw1).sum(axis=1), (Q[2] * rw0 - Q[0] * rw2).sum(axis=1),
                            (Q[0] * rw1 - Q[1] * rw0).sum(axis=1), rw0.sum(axis=1), rw1.sum(axis=1),
                            rw2.sum(axis=1)], axis=1)
            A = A + _W_POINT * App + (_DAMPING * np.maximum(sw, 1.0))[:, None, None] * np.eye(6)
            x = -np.linalg.solve(A, (b + _W_POINT * bpp)[..., None])[..., 0]
            R = np.matmul(R, _exp_so3(x[:, :3]).transpose(0, 2, 1))   # q' = A q + v  =>  R' = R A^T
            t = t - np.einsum("hij,hj->hi", R, x[:, 3:])               #                 t' = t - R' v
        tau = self.config.coarse_score_radius * model.s
        inl = w * (d2 < tau * tau)
        mean_res = (inl * np.abs(rpl)).sum(axis=1) / np.maximum(inl.sum(axis=1), 1.0)
        return R, t, inl.mean(axis=1) - mean_res / tau

    def _fine(self, method: str, src_pcd, obs: np.ndarray, obs_tree: cKDTree, model: _Model, R: np.ndarray,
              t: np.ndarray, radius: float, iters: int) -> tuple[np.ndarray, np.ndarray]:
        if method == "bidirectional":
            return self._bidirectional(obs, obs_tree, model, R, t, radius, iters)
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
        return _orthonormal(A.T @ R), A.T @ (t - b)

    def _bidirectional(self, obs: np.ndarray, obs_tree: cKDTree, model: _Model, R: np.ndarray, t: np.ndarray,
                       radius: float, iters: int) -> tuple[np.ndarray, np.ndarray]:
        """ICP with correspondences both ways: each segment point to its nearest seen sample (point-to-plane
        plus 0.1 x point-to-point) and each seen sample to its nearest segment point (point-to-point). The
        second set pulls back a model that overhangs the segment, which the first cannot see on flat views
        (sliding along a face costs point-to-plane nothing)."""
        vis = self._visibility(model, R[None], t[None])[0]
        M, Nm = model.points[vis], model.normals[vis]
        tree = cKDTree(M)
        eye3 = np.eye(3)
        # a seen sample farther than this from every segment point lies outside the segment (the segment's
        # own point spacing sets it): only those pull, so the samples over the segment add no stiffness
        overhang = 2.0 * float(np.median(obs_tree.query(obs, k=2)[0][:, 1]))
        for _ in range(iters):
            Q = (obs - t) @ R                                   # segment, canonical frame
            d, j = tree.query(Q, distance_upper_bound=radius)
            f = np.isfinite(d)
            qf, pf, nf = Q[f], M[j[f]], Nm[j[f]]
            d, k = obs_tree.query(M @ R.T + t, distance_upper_bound=radius)
            g = np.isfinite(d) & (d > overhang)
            qb, pb = Q[k[g]], M[g]
            if len(qf) + len(qb) < 6:
                break
            rpl = np.einsum("ij,ij->i", qf - pf, nf)
            J = np.hstack([np.cross(qf, nf), nf])
            A = J.T @ J
            b = J.T @ rpl
            for q, p, wt in ((qf, pf, _W_POINT), (qb, pb, 1.0)):  # point-to-point terms
                r = q - p
                S = _skew(q.sum(axis=0))
                App = np.zeros((6, 6))
                App[:3, :3] = np.einsum("ij,ij->", q, q) * eye3 - q.T @ q
                App[:3, 3:], App[3:, :3], App[3:, 3:] = S, -S, len(q) * eye3
                A += wt * App
                b += wt * np.concatenate([np.cross(q, r).sum(axis=0), r.sum(axis=0)])
            A += _DAMPING * max(len(qf) + len(qb), 1) * np.eye(6)
            x = -np.linalg.solve(A, b)
            R = R @ _exp_so3(x[None, :3])[0].T
            t = t - R @ x[3:]
        return _orthonormal(R), t

    def score(self, model: _Model, cand: _Candidate, obs: np.ndarray, obs_tree: cKDTree) -> _Candidate:
        """Fill in ``cand``'s fitness, coverage, rmse and score (module docstring, step 6)."""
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
        vis, _ = self._visible(model, cand.R, cand.t)
        d_mod, _ = obs_tree.query(vis, distance_upper_bound=tau)
        cand.coverage = float(np.isfinite(d_mod).mean())
        cand.score = cand.fitness - cand.rmse / tau
        if cfg.scoring == "fitness_coverage":
            cand.score += cand.coverage
        return cand

    # ------------------------------------------------------------------ API
    def refine(self, recon: ObjectRecon, observed_points: np.ndarray, K: np.ndarray | None = None) -> ObjectRecon:
        """Re-estimate ``(R, t)`` of ``recon`` from the object's segment ``observed_points`` (M, 3) (camera
        frame, metres); mesh and scale are kept. ``K`` is accepted for the pipeline's interface and unused
        (the visible surface comes from the normals, not from a projection)."""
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
            raise ReconstructionFailed(f"pose stage icp: stage-1 rotation is not a finite (3, 3) matrix")
        R1 = _orthonormal(R1)
        model = self._model(recon.canonical_mesh, s)
        rng = np.random.default_rng(cfg.seed)
        fine = obs_all if len(obs_all) <= cfg.n_fine_points else \
            obs_all[np.sort(rng.choice(len(obs_all), cfg.n_fine_points, replace=False))]
        coarse = fine if len(fine) <= cfg.n_coarse_points else \
            fine[np.sort(rng.choice(len(fine), cfg.n_coarse_points, replace=False))]

        # hypotheses, translation from the visible centroid
        R = np.matmul(R1[None], self._G)
        c_obs = obs_all.mean(axis=0)
        t = c_obs - R @ model.points.mean(axis=0)
        for _ in range(2):  # the centroid moves the camera relative to the model: once more with the new t
            t = c_obs - np.einsum("hij,hj->hi", R, self._image_centroid(model, R, t))

        # coarse pass, all hypotheses; keep the best top_k distinct ones
        R, t, coarse_score = self._coarse(model, coarse, R, t, cfg.max_corr[0] * s, cfg.iterations[0])
        kept: list[_Candidate] = []
        for h in np.argsort(-coarse_score, kind="stable"):
            Rh = _orthonormal(R[h])
            if all(_angle_deg(Rh, k.R) > cfg.dedupe_deg or np.linalg.norm(t[h] - k.t) > 0.1 * s for k in kept):
                kept.append(_Candidate(Rh, t[h].copy(), coarse_score=float(coarse_score[h])))
                if len(kept) == cfg.top_k:
                    break

        # fine passes on the survivors
        o3d = self._o3d
        fine_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(fine))
        if any(m in ("symmetric", "generalized") for m in cfg.methods):  # these need the segment's normals
            fine_pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(12))
            fine_pcd.orient_normals_towards_camera_location(np.zeros(3))
            fine_pcd.covariances = o3d.utility.Matrix3dVector(_plane_covariances(np.asarray(fine_pcd.normals)))
        fine_tree = cKDTree(fine)
        for c in kept:
            self.score(model, c, fine, fine_tree)
            for j in range(1, len(cfg.max_corr)):
                Rj, tj = self._fine(cfg.methods[j - 1], fine_pcd, fine, fine_tree, model, c.R, c.t,
                                    cfg.max_corr[j] * s, cfg.iterations[j])
                new = self.score(model, _Candidate(Rj, tj), fine, fine_tree)
                if new.score >= c.score:  # a pass that makes the fit worse (a degenerate flat view) is undone
                    c.R, c.t, c.score, c.fitness, c.coverage, c.rmse = Rj, tj, new.score, new.fitness, new.coverage, new.rmse
            c.prior_deg = _angle_deg(c.R, R1)
        self.last_candidates = kept
        best_score = max(c.score for c in kept)
        best = min((c for c in kept if c.score >= best_score - cfg.tie_tol), key=lambda c: c.prior_deg)
        return ObjectRecon(recon.canonical_mesh, best.R, best.t, s)


POSE_STAGES = {"icp": IcpPoseStage}


def make_pose_stage(name: str, **kwargs) -> IcpPoseStage:
    """The pose stage called ``name`` with its settings (``InvalidConfigError`` for bad ones); an unknown
    name raises ``UnknownNameError`` listing the known ones."""
    if name not in POSE_STAGES:
        raise UnknownNameError("pose stage", name, POSE_STAGES)
    return POSE_STAGES[name](**kwargs)


__all__ = ["HYPOTHESIS_KINDS", "ICP_METHODS", "IcpPoseConfig", "IcpPoseStage", "POSE_STAGES", "SCORING_RULES",
           "hypothesis_rotations", "make_pose_stage"]
