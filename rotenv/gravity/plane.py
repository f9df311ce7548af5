"""``gravity="plane"``: gravity without ground truth, from the supporting plane of the point map.

The objects stand on a table; the largest plane among the *background* points (instance id 0) is that
table. open3d's RANSAC (``PointCloud.segment_plane``) finds it, least-squares refits (the smallest principal
axis of the inliers, re-selected by distance to the refit plane until they no longer change) refine the normal, the normal is oriented towards the camera (the camera
looks down at the table from above it), and gravity is minus that normal: the unit "down" direction in the
camera frame, the sign convention of the env's ``obs["gravity"]`` (``docs/conventions.md``).

A view with too few background points, or whose plane holds too few inliers, has no estimate
(:class:`PlaneGravityError`); the pipeline then skips GAR for the view (its GAR metrics are NaN).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rotenv.errors import InvalidConfigError, ModelError, RotenvInputError, import_open3d
from rotenv.observation import Observation


class PlaneGravityError(ModelError):
    """No supporting plane could be found in the view."""


@dataclass(frozen=True)
class PlaneGravityConfig:
    """RANSAC plane fit on the background points.

    ``max_points``: background points used (a seeded subsample); ``distance_m``: RANSAC inlier distance;
    ``iterations``: RANSAC iterations; ``min_inliers``: fewest inliers for an estimate; ``seed``: the
    subsample's and open3d's RANSAC seed (the estimate is deterministic per view)."""

    max_points: int = 20000
    distance_m: float = 0.005
    iterations: int = 300
    min_inliers: int = 500
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.max_points >= 3 and self.distance_m > 0 and self.iterations >= 1 and self.min_inliers >= 3):
            raise InvalidConfigError(f"PlaneGravityConfig needs max_points >= 3, distance_m > 0, iterations >= 1, "
                             f"min_inliers >= 3; got {self}")


def plane_gravity(points_cam: np.ndarray, config: PlaneGravityConfig = PlaneGravityConfig()) -> np.ndarray:
    """(3,) unit gravity in the camera frame from background points ``points_cam`` (N, 3) metres."""
    o3d = import_open3d("gravity='plane'")
    P = np.asarray(points_cam, dtype=np.float64)
    if len(P) < config.min_inliers:
        raise PlaneGravityError(f"only {len(P)} background points with depth (need >= {config.min_inliers})")
    if len(P) > config.max_points:
        idx = np.random.default_rng(config.seed).choice(len(P), config.max_points, replace=False)
        P = P[np.sort(idx)]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    o3d.utility.random.seed(config.seed)
    _, inliers = pcd.segment_plane(distance_threshold=config.distance_m, ransac_n=3,
                                   num_iterations=config.iterations)
    if len(inliers) < config.min_inliers:
        raise PlaneGravityError(f"the largest plane has {len(inliers)} inliers (need >= {config.min_inliers})")
    # Least-squares refits, re-selecting the inliers by distance to the refit plane until the set is stable:
    # the result then no longer depends on which of many near-equal RANSAC planes open3d's parallel search
    # returned (on noisy depth it varies run to run), so a view's estimate is reproducible.
    sel = np.zeros(len(P), dtype=bool)
    sel[np.asarray(inliers)] = True
    for _ in range(20):
        c = P[sel].mean(axis=0)
        n = np.linalg.svd(P[sel] - c, full_matrices=False)[2][2]
        new = np.abs((P - c) @ n) < config.distance_m
        if (new == sel).all() or new.sum() < config.min_inliers:
            break
        sel = new
    if n @ (-c) < 0:  # towards the camera (at the origin)
        n = -n
    return -n / np.linalg.norm(n)


def observation_plane_gravity(observation: Observation, config: PlaneGravityConfig = PlaneGravityConfig()) -> np.ndarray:
    """:func:`plane_gravity` of the observation's point map over its background pixels (instance id 0)."""
    pm = observation.point_map
    if pm is None:
        raise RotenvInputError("gravity='plane' needs the view's point map (the point-map source runs first)")
    bg = pm.valid & (observation.instance == 0)
    return plane_gravity(pm.points_cam[bg], config)


class PlaneGravity:
    """The cue ``plane``: :func:`observation_plane_gravity` of each view. Options: :class:`PlaneGravityConfig`.
    open3d is imported when the cue is built, so a missing open3d is one error before the first view."""

    name = "plane"
    summary = 'minus the normal of the supporting plane under the objects (RANSAC on the point map)'
    needs: ClassVar[str] = "point_map"
    options = PlaneGravityConfig

    def __init__(self, **options) -> None:
        import_open3d("gravity='plane' (its RANSAC plane fit)")
        self.config = PlaneGravityConfig(**options)

    def __call__(self, observation: Observation, privileged=None) -> np.ndarray:
        return observation_plane_gravity(observation, self.config)


__all__ = ["PlaneGravity", "PlaneGravityConfig", "PlaneGravityError", "observation_plane_gravity", "plane_gravity"]
