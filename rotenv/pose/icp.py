"""Pose stage ``icp``: the second stage of the two-stage pipeline.

The paper's two-stage pipeline keeps SAM3D's canonical mesh and scale and replaces its layout branch with
FoundationPose. :class:`IcpPoseStage` plays FoundationPose's role with geometry instead of a learned
scorer: it keeps the stage-1 canonical mesh ``C`` and scale ``s`` and re-estimates the camera-space pose
``(R, t)`` (``X = s R C + t``, OpenCV camera frame, metres) by registering the scaled mesh to the object's
masked point-map segment. Deterministic for a config (seeded sampling, no randomness in the search, open3d's ICP
on one thread inside :func:`rotenv.threads.limit` so its reductions sum in one order).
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
   point-to-plane, plus the overhang pairs both ways, see :func:`rotenv.pose.icp_passes.bidirectional`) or an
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
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rotenv import so3, threads
from rotenv.config import options_config
from rotenv.errors import InvalidConfigError, ReconstructionFailed, import_open3d
from rotenv.observation import Observation
from rotenv.pose.hypotheses import GROUP_SIZE, HYPOTHESIS_KINDS, hypothesis_rotations
from rotenv.pose.icp_model import MeshModel, build_model, image_centroid, nearest_equivalent, visibility, visible
from rotenv.pose.icp_passes import bidirectional, coarse_pass, nearest_grid
from rotenv.recon.base import ObjectRecon

SCORING_RULES = ("fitness_coverage", "fitness_rmse")
ICP_METHODS = ("point_to_plane", "point_to_point", "symmetric", "generalized", "bidirectional")
_GICP_EPS = 1e-3
_OVERHANG = 1.0     # overhang distance, x the segment's median point spacing (then / cos incidence)
_MIN_OVERHANG = 0.005  # floor of the overhang distance, x s
_MAX_DENSE = 4000   # segment points kept for the coverage / overhang look-ups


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
        elif self.n_hypotheses is not None and self.n_hypotheses != GROUP_SIZE[self.hypotheses]:
            bad("n_hypotheses", self.n_hypotheses,
                f"None or {GROUP_SIZE[self.hypotheses]} for hypotheses={self.hypotheses!r} (a fixed set)")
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


def _plane_covariances(normals: np.ndarray) -> np.ndarray:
    """(n, 3, 3) GICP covariances of surface points: unit spread in the tangent plane, eps along the normal."""
    return np.eye(3) - (1.0 - _GICP_EPS) * normals[:, :, None] * normals[:, None, :]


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
        self._models: dict[tuple[int, float], MeshModel] = {}
        self._o3d = o3d = import_open3d("pose stage 'icp'")  # here: the rest of rotenv works without open3d
        reg = o3d.pipelines.registration
        self._estimation = {"point_to_plane": reg.TransformationEstimationPointToPlane(),
                            "point_to_point": reg.TransformationEstimationPointToPoint(),
                            "symmetric": reg.TransformationEstimationSymmetric(),
                            "generalized": reg.TransformationEstimationForGeneralizedICP(_GICP_EPS)}
        self.last_candidates: list[_Candidate] = []  # the final candidates of the last refine (diagnostics)

    def _model(self, mesh: trimesh.Trimesh, s: float) -> MeshModel:
        """The :class:`MeshModel` of ``s * mesh``, cached per mesh object and scale (at most 64)."""
        key = (id(mesh), float(s))
        hit = self._models.get(key)
        if hit is not None and hit.mesh is mesh:
            return hit
        model = build_model(self._o3d, mesh, s, self.config.n_model_points, self.config.seed)
        if len(self._models) >= 64:
            self._models.clear()
        self._models[key] = model
        return model

    def _fine(self, method: str, src_pcd, obs: np.ndarray, dense: np.ndarray, dense_tree: cKDTree,
              overhang: float, model: MeshModel, R: np.ndarray, t: np.ndarray, radius: float,
              iters: int) -> tuple[np.ndarray, np.ndarray]:
        """One fine pass of ``method`` (one of ``ICP_METHODS``) from the pose ``(R, t)``: the numpy
        :func:`~rotenv.pose.icp_passes.bidirectional` pass, or open3d's ICP of the segment ``src_pcd`` onto
        the samples seen at ``(R, t)``."""
        if method == "bidirectional":
            return bidirectional(self._o3d, obs, dense, dense_tree, overhang, model, R, t, radius, iters)
        o3d = self._o3d
        reg = o3d.pipelines.registration
        tp, tn = visible(o3d, model, R, t)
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

    def score(self, model: MeshModel, cand: _Candidate, obs: np.ndarray, dense_tree: cKDTree) -> _Candidate:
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
        seen = visibility(o3d, model, cand.R[None], cand.t[None])[0]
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

        It runs inside :func:`rotenv.threads.limit` (one thread for open3d's ICP, whose threaded reductions
        change the last bits from run to run, and every other pool; on these sizes one thread is no slower);
        the previous counts are restored."""
        with threads.limit():
            return self._refine(recon, observed_points)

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
        centroid, _ = image_centroid(self._o3d, model, R, t, nc)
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
        ogrid = nearest_grid(dense, radius, cfg.coarse_cell * s)
        rounds = cfg.screen_iterations + (cfg.iterations[0],)
        coarse_kw = dict(n_model=nc, cell=cfg.coarse_cell, score_radius=cfg.coarse_score_radius)
        for rnd, iters in enumerate(rounds):
            _, unocc = visibility(self._o3d, model, R, t, nc, split=True)
            R, t, coarse_score = coarse_pass(model, coarse, dense, ogrid, max(overhang, cfg.coarse_cell * s), R, t,
                                             unocc, radius, iters, **coarse_kw)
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
            centroid, _ = image_centroid(self._o3d, model, Rs, ts, nc)
            ts = c_obs - np.einsum("hij,hj->hi", Rs, centroid)
            _, unocc = visibility(self._o3d, model, Rs, ts, nc, split=True)
            Rs, ts, sc = coarse_pass(model, coarse, dense, ogrid, max(overhang, cfg.coarse_cell * s), Rs, ts,
                                     unocc, radius, cfg.iterations[0], **coarse_kw)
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
        R_out = nearest_equivalent(self._o3d, model, best.R, R1) if cfg.symmetric_choice else best.R
        return ObjectRecon(recon.canonical_mesh, R_out, best.t, s)


__all__ = ["ICP_METHODS", "IcpPoseConfig", "IcpPoseStage", "SCORING_RULES"]
