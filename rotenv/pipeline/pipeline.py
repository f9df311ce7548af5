"""One view -> point map -> per-object reconstruction -> optional pose stage -> gravity cue -> optional GAR.

Data flow: :class:`~rotenv.observation.Observation` -> point-map source -> :class:`~rotenv.observation.PointMap`
-> reconstructor (per object, or one ``reconstruct_view`` call per view) -> pose stage -> gravity cue -> GAR.
Components see the observation only; those that declare ``uses_privileged = True`` also get the view's
:class:`~rotenv.observation.Privileged` truth as ``privileged=``. A failing reconstructor or pose stage
(exception, NaN, empty output) marks only that object as failed, with its reason; a failing point-map source
marks every object of the view; a gravity cue without an estimate skips GAR for the view; nothing else is lost.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rotenv.errors import InvalidConfigError, ModelError, RotenvInputError
from rotenv.config import config_from_kwargs
from rotenv.gravity.base import GravityEstimate
from rotenv.pipeline.gar import GARConfig, refine_rotation
from rotenv.pipeline.results import ObjectResult, ViewResult
from rotenv.metrics.physics import ConvexHull3, convex_hull3
from rotenv.metrics.pointcloud import sample_surface, subsample
from rotenv.observation import Observation, PointMap, Privileged, uses_privileged
from rotenv.recon.base import BatchedReconstructor, ObjectRecon
from rotenv.registry import DEPTH_SOURCES, GRAVITY_CUES, POSE_STAGES, RECONSTRUCTORS


@dataclass(frozen=True)
class PipelineConfig:
    """What runs on each view: the defaults of every env, sweep and command. Names are registry names
    (:mod:`rotenv.registry`); ``*_kwargs`` are JSON-like dicts of the named component's options."""

    reconstructor: str = "geometric"
    reconstructor_kwargs: dict = field(default_factory=dict)
    depth: str = "gt"
    depth_kwargs: dict = field(default_factory=dict)
    pose_stage: str | None = None   # None (one-stage) | "icp" (two-stage: register the stage-1 mesh) | a plugin
    pose_stage_kwargs: dict = field(default_factory=dict)
    gar: bool = True
    gar_kwargs: dict = field(default_factory=dict)
    gravity: str = "gt"             # the gravity cue GAR uses (rotenv.gravity)
    gravity_kwargs: dict = field(default_factory=dict)
    n_canonical_points: int = 500   # canonical samples per object used by GAR and the layout metrics
    n_observed_points: int = 1500   # observed point-map samples per object used by GAR

    def __post_init__(self) -> None:
        if self.n_canonical_points < 10 or self.n_observed_points < 10:
            raise InvalidConfigError("n_canonical_points and n_observed_points must be >= 10")


def _call(component, method: str, *args, privileged: Privileged | None, **kwargs):
    """``component.method(*args, **kwargs)``, with ``privileged=`` only for components that declare they read it."""
    fn = getattr(component, method)
    return fn(*args, privileged=privileged, **kwargs) if uses_privileged(component) else fn(*args, **kwargs)


class Pipeline:
    def __init__(self, config: PipelineConfig) -> None:
        self.config = config
        self.depth_source = DEPTH_SOURCES.make(config.depth, **config.depth_kwargs)
        self.reconstructor = RECONSTRUCTORS.make(config.reconstructor, **config.reconstructor_kwargs)
        self.gar_config = config_from_kwargs(GARConfig, config.gar_kwargs, "gar_kwargs")
        self._canonical_cache: dict[int, tuple] = {}
        self.pose_stage = None
        if config.pose_stage is not None:
            self.pose_stage = POSE_STAGES.make(config.pose_stage, **config.pose_stage_kwargs)
        #: the gravity cue GAR uses (:mod:`rotenv.gravity`)
        self.gravity = GRAVITY_CUES.make(config.gravity, **config.gravity_kwargs)
        self._open = (self.depth_source, self.reconstructor, self.pose_stage)  # what close() still has to close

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

    def _point_map(self, observation: Observation, rng: np.random.Generator, priv: Privileged) -> PointMap:
        pm = _call(self.depth_source, "__call__", observation, rng, privileged=priv)
        if not isinstance(pm, PointMap):
            raise ModelError(f"it returned {type(pm).__name__}, expected a rotenv.observation.PointMap")
        if pm.points_cam.shape[:2] != observation.instance.shape:
            raise RotenvInputError(f"its point map is {pm.points_cam.shape[1]}x{pm.points_cam.shape[0]} px, the image "
                             f"{observation.instance.shape[1]}x{observation.instance.shape[0]} px; a point-map "
                             "source returns one point per image pixel (resize its output to the image)")
        return pm

    def _stage1(self, obs: Observation, indices: Sequence[int], priv: Privileged) -> dict[int, object]:
        """Reconstructor output per index: an :class:`ObjectRecon`, or the exception that stopped it."""
        rec = self.reconstructor
        if isinstance(rec, BatchedReconstructor):  # one call per view (GPU models batch the objects)
            try:
                out = dict(_call(rec, "reconstruct_view", obs, list(indices), privileged=priv) or {})
            except Exception as e:  # the whole view failed: every object carries the reason
                return {i: e for i in indices}
            return {i: out.get(i, ValueError("reconstruct_view returned nothing for this object")) for i in indices}
        res: dict[int, object] = {}
        for i in indices:
            try:
                res[i] = _call(rec, "reconstruct", obs, i, privileged=priv)
            except Exception as e:  # a model's failure marks the object invalid; the view goes on
                res[i] = e
        return res

    def run(self, observation: Observation, privileged: Privileged, rng: np.random.Generator,
            only: np.ndarray | None = None, gravity_prior_cam: np.ndarray | None = None) -> ViewResult:
        """Reconstruct (and refine) every object of ``observation``, or those with ``only[i]`` True (the rest
        are skipped). ``observation`` carries the camera's own depth channel where it has one; ``rng`` is the
        view's generator for the point-map source. The gravity cue runs once the point map exists; if it has no
        estimate, GAR is skipped for the view and the reason kept in ``ViewResult.gravity_error``.
        ``gravity_prior_cam``: the reference view's cue estimate turned into this view by the known camera
        rotation (None at the reference view; NaN where the reference view had no estimate), given only to a cue
        that declares ``uses_reference_gravity``."""
        t0 = time.perf_counter()
        n = observation.n_objects
        todo = [i for i in range(n) if only is None or only[i]]
        depth_failure: BaseException | None = None
        try:
            point_map = self._point_map(observation, rng, privileged)
        except Exception as e:  # no point map for this view: every object fails with the reason, the episode goes on
            h, w = observation.instance.shape
            point_map = PointMap(np.zeros((h, w, 3), np.float32), np.zeros((h, w), bool), observation.K)
            depth_failure = e
        obs = observation.with_point_map(point_map)
        gravity_error, gravity_note, gravity_details = "", "", {}
        try:
            kw = {"gravity_prior_cam": gravity_prior_cam} if getattr(self.gravity, "uses_reference_gravity", False) else {}
            est = _call(self.gravity, "__call__", obs, privileged=privileged, **kw)
            if isinstance(est, GravityEstimate):
                est, gravity_note, gravity_details = est.gravity_cam, est.note, dict(est.details)
            gravity_cam = np.asarray(est, dtype=np.float64)
        except (ValueError, RuntimeError) as e:  # no estimate (PlaneGravityError, open3d on degenerate input): GAR is skipped, the layouts count
            gravity_cam, gravity_error = np.full(3, np.nan), f"{type(e).__name__}: {e}"
        t1 = time.perf_counter()
        stage1 = self._stage1(obs, todo, privileged) if depth_failure is None else dict.fromkeys(todo)
        results: list[ObjectResult] = []
        t_gar = t_pose = 0.0
        for i in range(n):
            if i not in stage1:
                results.append(ObjectResult(None, error="skipped (not visible in this pair)"))
                continue
            if depth_failure is not None:
                results.append(ObjectResult(None, failure=depth_failure, error=f"depth source {self.config.depth!r} "
                                            f"failed: {type(depth_failure).__name__}: {depth_failure}"))
                continue
            try:
                recon = stage1[i]
                if isinstance(recon, BaseException):
                    raise recon
                if recon is None:
                    raise RotenvInputError("reconstructor returned None")
                recon = recon.check()
                if self.pose_stage is not None:  # two-stage: keep mesh and scale, re-estimate R, t
                    tp = time.perf_counter()
                    try:
                        recon = _call(self.pose_stage, "refine", obs, i, recon, privileged=privileged).check()
                    finally:
                        t_pose += time.perf_counter() - tp
            except Exception as e:  # a model's failure marks the object invalid; the episode goes on
                results.append(ObjectResult(None, error=f"{type(e).__name__}: {e}", failure=e))
                continue
            pts, hull = self._canonical(recon, seed=i)
            seg = obs.object_points(i)
            res = ObjectResult(recon, canonical_points=pts, canonical_hull=hull, segment_points=seg,
                               observed_points=subsample(seg, self.config.n_observed_points, seed=i))
            if self.config.gar and np.isfinite(gravity_cam).all():
                tg = time.perf_counter()
                if len(res.observed_points) >= 10:
                    res.gar_R = refine_rotation(recon.R, recon.t, recon.s, res.canonical_points,
                                                res.observed_points, gravity_cam, self.gar_config).R
                else:
                    res.gar_R = recon.R.copy()
                t_gar += time.perf_counter() - tg
            results.append(res)
        t2 = time.perf_counter()
        return ViewResult(point_map, results, timings_ms={
            "depth": 1e3 * (t1 - t0), "reconstruct": 1e3 * (t2 - t1 - t_gar - t_pose),
            "pose_stage": 1e3 * t_pose, "gar": 1e3 * t_gar}, gravity_cam=gravity_cam, gravity_error=gravity_error,
            gravity_note=gravity_note, gravity_details=gravity_details)

    def close(self) -> None:
        """Close every component that has a ``close()`` (models, worker processes, GPU memory), once; a
        component whose ``close()`` fails does not keep the others open (the first error is raised after)."""
        components, self._open = self._open, ()
        error = None
        for c in components:
            close = getattr(c, "close", None)
            if callable(close):
                try:
                    close()
                except Exception as e:  # noqa: BLE001 - re-raised below, after the rest are closed
                    error = error or e
        if error is not None:
            raise error


__all__ = ["Pipeline", "PipelineConfig"]
