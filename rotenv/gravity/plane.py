"""``gravity="plane"``: gravity without ground truth, from the plane the objects stand on.

A view of a table-top holds several planes (the table, the floor, walls, a partition, a robot's base plate).
The cue takes the one the view's objects (its instance masks) stand on:

1. candidate planes among the *background* points (instance id 0, valid depth; a seeded subsample of at most
   ``max_points``): :func:`rotenv.segment.planes.candidate_planes`, up to ``max_planes`` planes, each a seeded
   RANSAC (open3d's ``segment_plane``) refined by least-squares refits that re-select the inliers until they
   no longer change, its normal turned towards the camera; inlier distance ``distance_m``, or three sigmas of
   the depth noise at the median depth where that is larger (``noise_sigma0_m + noise_quad_per_m2 z^2``);
2. the plane that most objects stand on (:func:`rotenv.segment.planes.support_score`: at most 5 % of an
   object's points more than ``below_m`` under it, its lowest points within ``contact_m`` of it), then the
   one with the most inliers; with no objects in the view, the largest plane; with objects but none standing
   on any plane, no estimate;
3. gravity is minus the chosen normal (the "down" of the env's ``obs["gravity"]``, ``docs/conventions.md``).

Consistency: where the pipeline hands the cue the reference view's estimate turned by the known camera
rotation (``gravity_prior_cam``; the cue declares ``uses_reference_gravity``, and no model sees it), an own estimate more than ``max_disagreement_deg`` from it, or no own
estimate, gives way to that turned estimate; the note says which and why (``info["gravity_note"]``). Where the
reference view had no estimate (a NaN ``gravity_prior_cam``), a view's own estimate stands unchecked and the
note says so; with none of its own either, the view has no estimate. The
chosen plane's inlier count and its offset (the camera's height above it, m) are
``info["gravity_plane_inliers"]`` / ``info["gravity_plane_offset_m"]`` (NaN after a fallback).

A view without an estimate (:class:`PlaneGravityError`) has GAR skipped (its GAR metrics are NaN).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rotenv import so3
from rotenv.errors import InvalidConfigError, ModelError, RotenvInputError, import_open3d
from rotenv.gravity.base import GravityEstimate
from rotenv.observation import Observation
from rotenv.segment.planes import Plane, candidate_planes, refit_plane, support_score


class PlaneGravityError(ModelError):
    """No supporting plane could be found in the view."""


@dataclass(frozen=True)
class PlaneGravityConfig:
    """The plane search and the choice among planes (metres, degrees).

    ``max_points``: background points used (a seeded subsample); ``distance_m``: the smallest RANSAC inlier
    distance; ``noise_sigma0_m``, ``noise_quad_per_m2``: the depth noise ``sigma(z)`` whose three sigmas at
    the median depth widen it; ``iterations``: RANSAC iterations per plane; ``min_inliers``: fewest inliers
    for a plane; ``max_planes``: candidate planes; ``contact_m``, ``below_m``: an object stands on a plane
    when its lowest points are within ``contact_m`` of it and at most 5 % of its points ``below_m`` under it;
    ``max_disagreement_deg``: the largest angle to the reference view's turned estimate an own estimate may
    have; ``seed``: the subsample's and open3d's RANSAC seed."""

    max_points: int = 20000
    distance_m: float = 0.005
    noise_sigma0_m: float = 0.001
    noise_quad_per_m2: float = 0.0015
    iterations: int = 300
    min_inliers: int = 500
    max_planes: int = 4
    contact_m: float = 0.05
    below_m: float = 0.01
    max_disagreement_deg: float = 10.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.max_points >= 3 and self.distance_m > 0 and self.iterations >= 1 and self.min_inliers >= 3
                and self.max_planes >= 1 and self.contact_m > 0 and self.below_m >= 0 and self.noise_sigma0_m >= 0
                and self.noise_quad_per_m2 >= 0 and 0 < self.max_disagreement_deg <= 180):
            raise InvalidConfigError(f"PlaneGravityConfig needs max_points >= 3, distance_m > 0, iterations >= 1, "
                                     f"min_inliers >= 3, max_planes >= 1, contact_m > 0, below_m >= 0, noise terms >= 0, "
                                     f"0 < max_disagreement_deg <= 180; got {self}")


def _subsample(P: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return P if len(P) <= n else P[np.sort(rng.choice(len(P), n, replace=False))]


def supporting_plane(background_cam: np.ndarray, objects_cam: list[np.ndarray],
                     config: PlaneGravityConfig = PlaneGravityConfig()) -> Plane:
    """The plane the objects stand on (module docstring, steps 1-2) among the background points
    ``background_cam`` (N, 3); ``objects_cam``: per object its points (M_i, 3), camera frame, metres."""
    import_open3d("gravity='plane'")
    P = np.asarray(background_cam, dtype=np.float64)
    if len(P) < config.min_inliers:
        raise PlaneGravityError(f"only {len(P)} background points with depth (need >= {config.min_inliers})")
    rng = np.random.default_rng(config.seed)
    P = _subsample(P, config.max_points, rng)
    z_med = float(np.median(P[:, 2]))
    dist = max(config.distance_m, 3.0 * (config.noise_sigma0_m + config.noise_quad_per_m2 * z_med ** 2))
    objs = [_subsample(np.asarray(o, dtype=np.float64), 2000, rng) for o in objects_cam if len(o)]
    # without objects to choose by, the largest plane: the search's first, so it need not look for more
    planes = candidate_planes(P, dist, max_planes=config.max_planes if objs else 1, min_inliers=config.min_inliers,
                              iterations=config.iterations, seed=config.seed)
    if not planes:
        raise PlaneGravityError(f"no plane with >= {config.min_inliers} inliers among {len(P)} background points")
    if not objs:
        best = planes[0]
    else:
        scored = [(support_score(pl, objs, config.contact_m, config.below_m), pl.n_inliers, -k)
                  for k, pl in enumerate(planes)]
        top = max(scored)
        if top[0] == 0:
            raise PlaneGravityError(f"none of the {len(planes)} planes found supports any of the {len(objs)} objects "
                                    f"(their lowest points within {config.contact_m} m of it, on its camera side)")
        best = planes[-top[2]]
    # refit on all the (subsampled) background points near the chosen plane: the estimate then does not depend
    # on which of several near-equal RANSAC planes the seeded search returned
    near = np.abs(best.height_m(P)) < dist
    return refit_plane(P, np.flatnonzero(near), dist, config.min_inliers) if near.sum() >= 3 else best


def plane_gravity(points_cam: np.ndarray, config: PlaneGravityConfig = PlaneGravityConfig()) -> np.ndarray:
    """(3,) unit gravity in the camera frame from background points ``points_cam`` (N, 3) metres, without
    objects to choose by: minus the normal of the largest plane."""
    return supporting_plane(points_cam, [], config).gravity_cam


def observation_plane_gravity(observation: Observation, config: PlaneGravityConfig = PlaneGravityConfig(),
                              gravity_prior_cam: np.ndarray | None = None) -> GravityEstimate:
    """The cue on one view: the supporting plane of its point map (background: instance id 0; objects: ids
    1..n), checked against ``gravity_prior_cam`` (3,), the reference view's estimate turned into this view
    (None at the reference view; NaN where the reference view had no estimate; module docstring)."""
    pm = observation.point_map
    if pm is None:
        raise RotenvInputError("gravity='plane' needs the view's point map (the point-map source runs first)")
    bg = pm.valid & (observation.instance == 0)
    objects = [observation.object_points(i) for i in range(observation.n_objects)]
    prior = gravity_prior_cam
    unchecked = prior is not None and not np.isfinite(prior).all()
    if unchecked:
        prior = None
    nan = {"gravity_plane_inliers": float("nan"), "gravity_plane_offset_m": float("nan")}
    try:
        plane = supporting_plane(pm.points_cam[bg], objects, config)
    except PlaneGravityError as e:
        if unchecked:
            raise PlaneGravityError(f"{e}; the reference view had no estimate to fall back to") from None
        if prior is None:
            raise
        return GravityEstimate(np.asarray(prior, dtype=np.float64), f"no plane of its own ({e}): used the reference "
                               "view's estimate turned by the known rotation", nan)
    g = plane.gravity_cam
    if prior is not None:
        off = float(so3.vector_angle_deg(g, prior))
        if off > config.max_disagreement_deg:
            return GravityEstimate(np.asarray(prior, dtype=np.float64), f"its plane is {off:.1f} deg from the reference "
                                   f"view's estimate turned by the known rotation (bound {config.max_disagreement_deg:g} "
                                   "deg): used that", nan)
    note = "unchecked: the reference view had no estimate to check it against" if unchecked else ""
    return GravityEstimate(g, note, {"gravity_plane_inliers": float(plane.n_inliers),
                                   "gravity_plane_offset_m": float(plane.offset_m)})


class PlaneGravity:
    """The cue ``plane``: :func:`observation_plane_gravity` of each view. Options: :class:`PlaneGravityConfig`.
    open3d is imported when the cue is built, so a missing open3d is one error before the first view."""

    name = "plane"
    summary = "minus the normal of the plane the objects stand on (RANSAC on the point map), checked against the reference view's"
    needs: ClassVar[str] = "point_map"
    #: the pipeline hands it the reference view's estimate turned by the known rotation (``gravity_prior_cam``)
    uses_reference_gravity: ClassVar[bool] = True
    options = PlaneGravityConfig

    def __init__(self, **options) -> None:
        import_open3d("gravity='plane' (its RANSAC plane fit)")
        self.config = PlaneGravityConfig(**options)

    def __call__(self, observation: Observation, privileged=None, gravity_prior_cam=None) -> GravityEstimate:
        return observation_plane_gravity(observation, self.config, gravity_prior_cam)


__all__ = ["PlaneGravity", "PlaneGravityConfig", "PlaneGravityError", "observation_plane_gravity", "plane_gravity",
           "supporting_plane"]
