"""Pose stage ``icp``: the second stage of the two-stage pipeline (DESIGN section 6).

The paper's two-stage pipeline keeps SAM3D's canonical mesh and scale and replaces its layout branch with
FoundationPose. :class:`IcpPoseStage` plays FoundationPose's role with plain geometry instead of a learned
scorer: it keeps the stage-1 canonical mesh ``C`` and scale ``s`` and re-estimates the camera-space pose
``(R, t)`` (``X = s R C + t``) by registering the scaled mesh to the object's masked point-map segment.

Algorithm (all of it deterministic for a config):

1. **Model.** ``n_model_points`` area-weighted samples of ``s * C`` with their face normals (cached per
   mesh object).
2. **Hypotheses.** ``R_h = R_1 G_k`` for the stage-1 rotation ``R_1`` and a set ``{G_k}`` of canonical-
   frame rotations that contains the identity (so ``R_1`` itself is always tried): the 60 rotations of the
   icosahedral group (default; every rotation is within 44 deg of one of them), the 24 of the cube group
   (within 62 deg), ``n_hypotheses`` seeded uniform draws, or ``R_1`` alone. Each hypothesis starts with
   the translation that puts the centroid of its *visible* model points on the centroid of the segment.
3. **Visible surface.** The point map sees one side of the object, so for every pose the model is cut
   to the samples whose normal faces the camera (``n_cam . x_cam < 0``, back-face culling; self-occlusion
   is not modelled). ICP registers the segment (source) onto this visible model (target).
4. **Coarse-to-fine ICP.** open3d ``registration_icp`` (point-to-plane with the mesh's exact normals, or
   point-to-point), one pass per entry of ``max_corr`` (correspondence radius ``max_corr[j] * s``) with
   ``iterations[j]`` iterations, recomputing the visible model between passes. The first pass runs on
   every hypothesis with ``n_coarse_points`` segment points; after it the hypotheses are scored, near-
   duplicates (within ``dedupe_deg`` and ``0.1 s``) are merged and the best ``top_k`` go on to the later
   passes with up to ``n_fine_points`` segment points.
5. **Score** (:meth:`IcpPoseStage.score`), at radius ``tau = score_radius * s`` against the visible model
   of the candidate pose: ``fitness`` = fraction of segment points within ``tau`` of the visible model,
   ``coverage`` = fraction of visible model points within ``tau`` of the segment, ``rmse`` = RMS distance
   of the segment's inliers. ``scoring="fitness_coverage"`` (default) ranks by
   ``fitness + coverage - rmse / tau``; ``scoring="fitness_rmse"`` by ``fitness - rmse / tau`` (open3d's
   own criterion, fitness first, RMSE breaking the rest). Candidates within ``tie_tol`` of the best score
   are geometrically indistinguishable (a symmetric object's equivalent poses): among those the one whose
   rotation is closest to the stage-1 rotation wins, so symmetric shapes keep stage 1's choice.

Failure: a segment with fewer than ``min_points`` points raises :class:`ReconstructionFailed`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.recon.base import ObjectRecon, ReconstructionFailed

HYPOTHESIS_KINDS = ("icosahedral", "cube", "uniform", "stage1")
_GROUP_SIZE = {"icosahedral": 60, "cube": 24, "stage1": 1}
SCORING_RULES = ("fitness_coverage", "fitness_rmse")
ICP_METHODS = ("point_to_plane", "point_to_point", "symmetric", "generalized")
_GICP_EPS = 1e-3


@dataclass(frozen=True)
class IcpPoseConfig:
    """Settings of :class:`IcpPoseStage` (distances are fractions of the object's scale ``s``)."""

    hypotheses: str = "icosahedral"          # one of HYPOTHESIS_KINDS
    n_hypotheses: int | None = None          # "uniform": how many (>= 1, first is R_1); others: None or the group size
    top_k: int = 3                           # distinct hypotheses kept after the coarse pass
    n_model_points: int = 600                # samples of the scaled canonical mesh
    n_coarse_points: int = 100               # segment points used by the coarse pass (all hypotheses)
    n_fine_points: int = 600                 # segment points used by the later passes
    max_corr: tuple[float, ...] = (0.25, 0.08, 0.03)  # ICP correspondence radius per pass, x s
    iterations: tuple[int, ...] = (10, 10, 15)        # ICP iterations per pass
    methods: tuple[str, ...] = ("point_to_point", "point_to_plane", "point_to_plane")  # ICP_METHODS, per pass
    scoring: str = "fitness_coverage"        # one of SCORING_RULES
    coarse_score_radius: float = 0.1         # inlier radius of the score that ranks the coarse results, x s
    score_radius: float = 0.03               # inlier radius of the final score, x s
    tie_tol: float = 0.02                    # scores within this of the best count as tied
    dedupe_deg: float = 10.0                 # coarse results closer than this (and 0.1 s) are one candidate
    min_points: int = 30                     # fewer segment points than this: ReconstructionFailed
    seed: int = 0

    def __post_init__(self) -> None:
        def bad(field: str, value, expected: str) -> None:
            raise ValueError(f"IcpPoseConfig.{field} = {value!r}: expected {expected}")

        if self.hypotheses not in HYPOTHESIS_KINDS:
            bad("hypotheses", self.hypotheses, f"one of {', '.join(HYPOTHESIS_KINDS)}")
        if self.hypotheses == "uniform":
            if not (isinstance(self.n_hypotheses, int) and self.n_hypotheses >= 1):
                bad("n_hypotheses", self.n_hypotheses, "an int >= 1 for hypotheses='uniform'")
        elif self.n_hypotheses not in (None, _GROUP_SIZE[self.hypotheses]):
            bad("n_hypotheses", self.n_hypotheses,
                f"None or {_GROUP_SIZE[self.hypotheses]} for hypotheses={self.hypotheses!r} (a fixed set)")
        for name, lo in (("top_k", 1), ("n_model_points", 20), ("n_coarse_points", 10),
                         ("n_fine_points", 10), ("min_points", 3)):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= lo):
                bad(name, v, f"an int >= {lo}")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool):
            bad("seed", self.seed, "an int")
        mc, it = tuple(self.max_corr), tuple(self.iterations)
        if len(mc) == 0 or not all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0 for x in mc):
            bad("max_corr", self.max_corr, "a non-empty sequence of positive fractions of the scale")
        if any(b > a for a, b in zip(mc, mc[1:])):
            bad("max_corr", self.max_corr, "non-increasing radii (coarse to fine)")
        if len(it) != len(mc) or not all(isinstance(x, (int, np.integer)) and x >= 1 for x in it):
            bad("iterations", self.iterations, f"{len(mc)} ints >= 1 (one per max_corr entry)")
        object.__setattr__(self, "max_corr", tuple(float(x) for x in mc))
        object.__setattr__(self, "iterations", tuple(int(x) for x in it))
        ms = (self.methods,) if isinstance(self.methods, str) else tuple(self.methods)
        if len(ms) != len(mc) or not all(m in ICP_METHODS for m in ms):
            bad("methods", self.methods, f"{len(mc)} of {', '.join(ICP_METHODS)} (one per max_corr entry)")
        object.__setattr__(self, "methods", ms)
        if self.scoring not in SCORING_RULES:
            bad("scoring", self.scoring, f"one of {', '.join(SCORING_RULES)}")
        for name in ("coarse_score_radius", "score_radius", "dedupe_deg"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, v, "a positive finite number")
        if not (isinstance(self.tie_tol, (int, float)) and math.isfinite(self.tie_tol) and self.tie_tol >= 0):
            bad("tie_tol", self.tie_tol, "a finite number >= 0")


def hypothesis_rotations(config: IcpPoseConfig) -> np.ndarray:
    """The canonical-frame rotations ``G_k`` (K, 3, 3) composed as ``R_1 G_k``; ``G_0`` is the identity."""
    kind = config.hypotheses
    if kind == "stage1":
        return np.eye(3)[None]
    if kind == "uniform":
        rest = Rotation.random(config.n_hypotheses - 1, random_state=config.seed).as_matrix().reshape(-1, 3, 3)
        return np.concatenate([np.eye(3)[None], rest])
    G = Rotation.create_group("I" if kind == "icosahedral" else "O").as_matrix()
    ident = int(np.argmin(np.abs(G - np.eye(3)).reshape(len(G), -1).sum(axis=1)))
    G[ident] = np.eye(3)  # exact identity, first
    return np.concatenate([G[ident:ident + 1], np.delete(G, ident, axis=0)])


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _plane_covariances(normals: np.ndarray) -> np.ndarray:
    """(n, 3, 3) GICP covariances of surface points: unit spread in the tangent plane, eps along the normal."""
    return np.eye(3) - (1.0 - _GICP_EPS) * normals[:, :, None] * normals[:, None, :]


def _orthonormal(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(R)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


@dataclass(frozen=True)
class _Model:
    mesh: trimesh.Trimesh  # kept so id(mesh) stays unique while cached
    s: float
    points: np.ndarray     # (n, 3) samples of s * C
    normals: np.ndarray    # (n, 3) unit face normals
    scene: object          # open3d RaycastingScene of s * C (exact closest points for the score)
    face_normals: np.ndarray  # (F, 3) unit normals of the scene's triangles


@dataclass
class _Candidate:
    R: np.ndarray
    t: np.ndarray
    score: float = -np.inf
    fitness: float = 0.0
    coverage: float = 0.0
    rmse: float = np.inf
    prior_deg: float = 0.0


class IcpPoseStage:
    """Pose stage ``icp``: keeps the stage-1 mesh and scale, re-estimates ``(R, t)`` by multi-hypothesis,
    visible-surface-aware ICP against the masked point-map segment (see the module docstring)."""

    name = "icp"

    def __init__(self, config: IcpPoseConfig | None = None, **kwargs) -> None:
        if config is not None and kwargs:
            raise InvalidConfigError("give either an IcpPoseConfig or keyword settings, not both")
        if config is None:
            allowed = {f.name for f in fields(IcpPoseConfig)}
            unknown = sorted(set(kwargs) - allowed)
            if unknown:
                raise InvalidConfigError(f"pose stage 'icp' got unknown settings {unknown}; allowed: {sorted(allowed)}")
            try:
                config = IcpPoseConfig(**kwargs)
            except (TypeError, ValueError) as e:
                raise InvalidConfigError(f"pose stage 'icp' with {kwargs}: {e}") from e
        self.config = config
        self._G = hypothesis_rotations(config)
        self._models: dict[tuple[int, float], _Model] = {}
        import open3d as o3d  # imported here: the rest of rotenv works without it

        self._o3d = o3d
        reg = o3d.pipelines.registration
        self._estimation = {"point_to_plane": reg.TransformationEstimationPointToPlane(),
                            "point_to_point": reg.TransformationEstimationPointToPoint(),
                            "symmetric": reg.TransformationEstimationSymmetric(),
                            "generalized": reg.TransformationEstimationForGeneralizedICP(_GICP_EPS)}

    # ------------------------------------------------------------------ helpers
    def _model(self, mesh: trimesh.Trimesh, s: float) -> _Model:
        key = (id(mesh), float(s))
        hit = self._models.get(key)
        if hit is not None and hit.mesh is mesh:
            return hit
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces)
        if len(f) == 0:
            raise ReconstructionFailed("pose stage icp: the canonical mesh has no faces")
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        keep = area > 1e-12 * max(area.max(), 1e-300)
        if not keep.any():
            raise ReconstructionFailed("pose stage icp: the canonical mesh has zero area")
        tri, cross, area = tri[keep], cross[keep], area[keep]
        rng = np.random.default_rng(self.config.seed)
        n = self.config.n_model_points
        face = rng.choice(len(tri), size=n, p=area / area.sum())
        r = rng.random((n, 2))
        flip = r.sum(axis=1) > 1.0
        r[flip] = 1.0 - r[flip]
        pts = tri[face, 0] + r[:, :1] * (tri[face, 1] - tri[face, 0]) + r[:, 1:] * (tri[face, 2] - tri[face, 0])
        nrm = cross[face] / np.linalg.norm(cross[face], axis=1, keepdims=True)
        o3d = self._o3d
        scene = o3d.t.geometry.RaycastingScene()
        vf = (s * tri.reshape(-1, 3)).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(vf), o3d.core.Tensor(np.arange(len(vf), dtype=np.uint32).reshape(-1, 3)))
        model = _Model(mesh, float(s), s * pts, nrm, scene, cross / np.linalg.norm(cross, axis=1, keepdims=True))
        if len(self._models) > 64:
            self._models.clear()
        self._models[key] = model
        return model

    @staticmethod
    def _visible(model: _Model, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points and normals of the model samples that face the camera at pose (R, t)."""
        p = model.points @ R.T + t
        n = model.normals @ R.T
        vis = np.einsum("ij,ij->i", p, n) < 0.0
        if vis.sum() < 3:  # degenerate (camera inside the object): use everything
            vis[:] = True
        return p[vis], n[vis]

    def _icp(self, src_pcd, model: _Model, R: np.ndarray, t: np.ndarray, radius: float,
             iters: int, method: str) -> tuple[np.ndarray, np.ndarray]:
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
        T = np.asarray(res.transformation)  # T @ segment ~ model; the model moves by T^-1
        A, b = T[:3, :3], T[:3, 3]
        return _orthonormal(A.T @ R), A.T @ (t - b)

    def score(self, model: _Model, cand: _Candidate, obs: np.ndarray, obs_tree: cKDTree,
              radius: float) -> _Candidate:
        """Fill in the candidate's fitness, coverage, rmse and score (module docstring, step 5) at inlier
        radius ``radius * s``."""
        cfg = self.config
        tau = radius * model.s
        o3d = self._o3d
        q = (obs - cand.t) @ cand.R  # segment in the (scaled) canonical frame
        ans = model.scene.compute_closest_points(o3d.core.Tensor(q.astype(np.float32)))
        p = ans["points"].numpy().astype(np.float64)
        fid = ans["primitive_ids"].numpy().astype(np.int64)
        d = np.linalg.norm(q - p, axis=1)
        cam = -cand.R.T @ cand.t  # camera centre in the canonical frame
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
        frame, metres); the mesh and scale are kept. ``K`` is accepted for interface compatibility (the
        visible surface comes from normals, not from a projection) and is unused."""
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
        model = self._model(recon.canonical_mesh, s)
        rng = np.random.default_rng(cfg.seed)

        def pick(n: int) -> np.ndarray:
            if len(obs_all) <= n:
                return obs_all
            return obs_all[np.sort(rng.choice(len(obs_all), n, replace=False))]

        o3d = self._o3d
        fine = pick(cfg.n_fine_points)
        fine_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(fine))
        if any(m in ("symmetric", "generalized") for m in cfg.methods):  # these need the segment's normals
            fine_pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(12))
            fine_pcd.orient_normals_towards_camera_location(np.zeros(3))
            fn = np.asarray(fine_pcd.normals)
            fine_pcd.covariances = o3d.utility.Matrix3dVector(_plane_covariances(fn))
        sub = (np.sort(rng.choice(len(fine), cfg.n_coarse_points, replace=False)) if len(fine) > cfg.n_coarse_points
               else np.arange(len(fine)))
        coarse = fine[sub]
        coarse_pcd = fine_pcd.select_by_index(sub.tolist())
        fine_tree = cKDTree(fine)
        coarse_tree = cKDTree(coarse)
        c_obs = obs_all.mean(axis=0)
        c_model = model.points.mean(axis=0)

        # pass 1: every hypothesis
        cands: list[_Candidate] = []
        for G in self._G:
            R = R1 @ G
            t = c_obs - R @ c_model
            vis, _ = self._visible(model, R, t)
            t = t + c_obs - vis.mean(axis=0)  # visible centroid onto the segment's centroid
            R, t = self._icp(coarse_pcd, model, R, t, cfg.max_corr[0] * s, cfg.iterations[0], cfg.methods[0])
            cands.append(self.score(model, _Candidate(R, t), coarse, coarse_tree, cfg.coarse_score_radius))

        # keep the best top_k distinct ones
        cands.sort(key=lambda c: -c.score)
        kept: list[_Candidate] = []
        for c in cands:
            if all(_angle_deg(c.R, k.R) > cfg.dedupe_deg or np.linalg.norm(c.t - k.t) > 0.1 * s for k in kept):
                kept.append(c)
            if len(kept) == cfg.top_k:
                break

        # later passes: the survivors, finer radii
        for c in kept:
            self.score(model, c, fine, fine_tree, cfg.score_radius)
            for j in range(1, len(cfg.max_corr)):
                R, t = self._icp(fine_pcd, model, c.R, c.t, cfg.max_corr[j] * s, cfg.iterations[j], cfg.methods[j])
                new = self.score(model, _Candidate(R, t), fine, fine_tree, cfg.score_radius)
                if new.score >= c.score:  # a pass that makes the fit worse (e.g. a degenerate plane) is dropped
                    c.R, c.t, c.score, c.fitness, c.coverage, c.rmse = R, t, new.score, new.fitness, new.coverage, new.rmse
            c.prior_deg = _angle_deg(c.R, R1)
        self.last_coarse, self.last_kept = cands, kept  # for diagnostics
        best_score = max(c.score for c in kept)
        tied = [c for c in kept if c.score >= best_score - cfg.tie_tol]
        best = min(tied, key=lambda c: c.prior_deg)
        return ObjectRecon(recon.canonical_mesh, best.R, best.t, s)


POSE_STAGES = {"icp": IcpPoseStage}


def make_pose_stage(name: str, **kwargs) -> IcpPoseStage:
    """The pose stage called ``name`` with its settings; unknown names list the known ones."""
    if name not in POSE_STAGES:
        raise UnknownNameError("pose stage", name, POSE_STAGES)
    return POSE_STAGES[name](**kwargs)


__all__ = ["HYPOTHESIS_KINDS", "ICP_METHODS", "IcpPoseConfig", "IcpPoseStage", "POSE_STAGES", "SCORING_RULES",
           "hypothesis_rotations", "make_pose_stage"]
