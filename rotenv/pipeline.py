"""One view -> per-object reconstruction (-> optional GAR): the reconstruction pipeline.

Data flow (DESIGN section 1): rendered frame -> depth source -> point map -> reconstructor per object
-> (pose stage, later) -> GAR. A failing reconstructor (exception, NaN, empty output) marks only that
object as failed, with its reason; nothing else is lost.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from rotenv.camera import backproject
from rotenv.depth import make_depth_source
from rotenv.gar import GARConfig, refine_rotation
from rotenv.metrics.physics import ConvexHull3, convex_hull3
from rotenv.metrics.pointcloud import sample_surface, subsample
from rotenv.recon import ObjectRecon, ObjectTruth, ReconInput, make_reconstructor
from rotenv.errors import InvalidConfigError, config_from_kwargs


@dataclass(frozen=True)
class PipelineConfig:
    """What runs on each view. ``*_kwargs`` are JSON-like dicts passed to the named component."""

    reconstructor: str = "geometric"
    reconstructor_kwargs: dict = field(default_factory=dict)
    depth: str = "gt"
    depth_kwargs: dict = field(default_factory=dict)
    pose_stage: str | None = None   # None (one-stage) | "icp" (two-stage: register the stage-1 mesh)
    pose_stage_kwargs: dict = field(default_factory=dict)
    gar: bool = True
    gar_kwargs: dict = field(default_factory=dict)
    n_canonical_points: int = 500   # canonical samples per object used by GAR and the layout metrics
    n_observed_points: int = 1500   # observed point-map samples per object used by GAR

    def __post_init__(self) -> None:
        if self.n_canonical_points < 10 or self.n_observed_points < 10:
            raise InvalidConfigError("n_canonical_points and n_observed_points must be >= 10")


@dataclass
class ObjectResult:
    """Pipeline output for one object in one view (camera frame of that view)."""

    recon: ObjectRecon | None
    error: str = ""
    canonical_points: np.ndarray | None = None  # (n, 3) samples of the canonical mesh
    observed_points: np.ndarray | None = None   # (m, 3) masked point-map segment (subsampled)
    segment_points: np.ndarray | None = None    # (M, 3) the whole masked point-map segment
    gar_R: np.ndarray | None = None             # (3, 3) GAR-refined rotation (None when GAR is off)
    canonical_hull: ConvexHull3 | None = None   # convex hull of the canonical mesh (penetration)

    @property
    def ok(self) -> bool:
        return self.recon is not None

    def camera_points(self, R: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) ``s R C + t`` of the canonical samples (with GAR's R if given)."""
        r = self.recon
        R = r.R if R is None else R
        return r.s * self.canonical_points @ R.T + r.t

    def hull_in_camera(self, R: np.ndarray | None = None) -> ConvexHull3:
        """The placed mesh's convex hull in the camera frame (with GAR's R if given)."""
        r = self.recon
        return self.canonical_hull.transformed(r.R if R is None else R, r.t, r.s)


@dataclass
class ViewResult:
    depth_m: np.ndarray
    objects: list[ObjectResult]
    timings_ms: dict
    truth: tuple = ()  # ObjectTruth per object in this view's camera frame (for accuracy metrics)
    depth_gt_m: np.ndarray | None = None  # the rendered depth the depth source started from


class Pipeline:
    def __init__(self, config: PipelineConfig) -> None:
        self.config = config
        self.depth_source = make_depth_source(config.depth, **config.depth_kwargs)
        self.reconstructor = make_reconstructor(config.reconstructor, **config.reconstructor_kwargs)
        self.gar_config = config_from_kwargs(GARConfig, config.gar_kwargs, "gar_kwargs")
        self._canonical_cache: dict[int, tuple] = {}
        self.pose_stage = None
        if config.pose_stage is not None:
            from rotenv.recon.pose_icp import make_pose_stage

            self.pose_stage = make_pose_stage(config.pose_stage, **config.pose_stage_kwargs)

    def _canonical(self, recon: ObjectRecon, seed: int) -> tuple[np.ndarray, ConvexHull3]:
        """Surface samples (n, 3) and convex hull of a canonical mesh, computed once per mesh object (the
        same mesh, as oracle and prior_bias return, gets the same samples in every view). The cache keeps
        the mesh alive, so its id cannot be reused by another mesh while cached."""
        mesh = recon.canonical_mesh
        hit = self._canonical_cache.get(id(mesh))
        if hit is not None and hit[0] is mesh:
            return hit[1], hit[2]
        pts = sample_surface(mesh, self.config.n_canonical_points, seed=seed)
        hull = convex_hull3(np.asarray(mesh.vertices, dtype=np.float64))
        if len(self._canonical_cache) > 64:
            self._canonical_cache.clear()
        self._canonical_cache[id(mesh)] = (mesh, pts, hull)
        return pts, hull

    def run(self, rgb: np.ndarray, depth_gt_m: np.ndarray, instance: np.ndarray, K: np.ndarray,
            gravity_cam: np.ndarray, truth: tuple[ObjectTruth, ...], R_cur_ref: np.ndarray,
            t_cur_ref: np.ndarray, rng: np.random.Generator, only: np.ndarray | None = None) -> ViewResult:
        """Reconstruct (and refine) every object, or those with ``only[i]`` True (the rest are skipped)."""
        t0 = time.perf_counter()
        depth = self.depth_source(depth_gt_m, K, rng)
        point_map = backproject(depth, K)
        t1 = time.perf_counter()
        inp = ReconInput(rgb=rgb, depth_m=depth, point_map_cam=point_map, instance=instance, K=K,
                         gravity_cam=gravity_cam, truth=truth, R_cur_ref=R_cur_ref, t_cur_ref=t_cur_ref)
        results: list[ObjectResult] = []
        t_gar = t_pose = 0.0
        for i in range(len(truth)):
            if only is not None and not only[i]:
                results.append(ObjectResult(None, error="skipped (not visible in this pair)"))
                continue
            try:
                recon = self.reconstructor.reconstruct(inp, i)
                if recon is None:
                    raise ValueError("reconstructor returned None")
                recon = recon.check()
                if self.pose_stage is not None:  # two-stage: keep mesh and scale, re-estimate R, t
                    tp = time.perf_counter()
                    recon = self.pose_stage.refine(recon, inp.object_points(i), inp.K).check()
                    t_pose += time.perf_counter() - tp
            except Exception as e:  # a model's failure marks the object invalid; the episode goes on
                results.append(ObjectResult(None, error=f"{type(e).__name__}: {e}"))
                continue
            pts, hull = self._canonical(recon, seed=i)
            seg = inp.object_points(i)
            res = ObjectResult(recon, canonical_points=pts, canonical_hull=hull, segment_points=seg,
                               observed_points=subsample(seg, self.config.n_observed_points, seed=i))
            if self.config.gar:
                tg = time.perf_counter()
                if len(res.observed_points) >= 10:
                    res.gar_R = refine_rotation(recon.R, recon.t, recon.s, res.canonical_points,
                                                res.observed_points, gravity_cam, self.gar_config).R
                else:
                    res.gar_R = recon.R.copy()
                t_gar += time.perf_counter() - tg
            results.append(res)
        t2 = time.perf_counter()
        return ViewResult(depth, results, truth=truth, depth_gt_m=depth_gt_m, timings_ms={"depth": 1e3 * (t1 - t0), "reconstruct": 1e3 * (t2 - t1 - t_gar - t_pose),
                                          "pose_stage": 1e3 * t_pose, "gar": 1e3 * t_gar})
