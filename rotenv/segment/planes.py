"""Planes of a point cloud, and the plane a set of objects stands on.

A view of a table-top holds several planes (the table, the floor, walls, a partition, a robot's base plate);
the one that matters (for masks and for the gravity cue) is the table: the plane the objects *stand on*. Here:

* :func:`candidate_planes` -- up to ``max_planes`` planes, largest first: open3d's RANSAC
  (``PointCloud.segment_plane``, seeded) on the points not yet explained, each refined by least-squares refits
  that re-select the inliers until they no longer change (so a plane does not depend on which of many
  near-equal RANSAC planes open3d's parallel search returned), its normal turned towards the camera;
* :func:`support_score` -- how many objects (point sets) stand on a plane: on its camera side, their lowest
  points within a contact distance of it.

Frames and units: the camera frame of the view (OpenCV axes, camera at the origin), metres. A plane is
``n . x + d = 0`` with ``n`` the unit normal towards the camera, so ``height(x) = n . x + d`` is the height
above the plane on the camera's side and ``d > 0`` the camera's height above it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rotenv.errors import import_open3d


@dataclass(frozen=True)
class Plane:
    """``normal_cam`` (3,) unit, towards the camera; ``offset_m``: the camera's height above the plane;
    ``n_inliers``: points within the inlier distance of it (of the points it was fitted to)."""

    normal_cam: np.ndarray
    offset_m: float
    n_inliers: int

    def height_m(self, points_cam: np.ndarray) -> np.ndarray:
        """(N,) signed height of ``points_cam`` (N, 3) above the plane (positive on the camera's side)."""
        return np.asarray(points_cam, dtype=np.float64) @ self.normal_cam + self.offset_m

    @property
    def gravity_cam(self) -> np.ndarray:
        """(3,) the unit "down" this plane gives: minus its normal (``docs/conventions.md``)."""
        return -self.normal_cam


def refit_plane(P: np.ndarray, inliers: np.ndarray, distance_m: float, min_inliers: int) -> Plane:
    """Least-squares refits of the plane through ``P[inliers]`` (N, 3), re-selecting the points within
    ``distance_m`` of the refit plane until the set no longer changes (at most 20 rounds)."""
    sel = np.zeros(len(P), dtype=bool)
    sel[np.asarray(inliers)] = True
    for _ in range(20):
        c = P[sel].mean(axis=0)
        n = np.linalg.svd(P[sel] - c, full_matrices=False)[2][2]
        new = np.abs((P - c) @ n) < distance_m
        if (new == sel).all() or new.sum() < min_inliers:
            break
        sel = new
    if n @ (-c) < 0:  # towards the camera (at the origin)
        n = -n
    n = n / np.linalg.norm(n)
    return Plane(n, float(-n @ c), int(sel.sum()))


def candidate_planes(points_cam: np.ndarray, distance_m: float, *, max_planes: int = 4, min_inliers: int = 500,
                     iterations: int = 500, seed: int = 0) -> list[Plane]:
    """Up to ``max_planes`` planes of ``points_cam`` (N, 3), largest first: each a seeded RANSAC on the points
    the earlier planes do not explain (within ``distance_m``), refit by :func:`refit_plane`; planes with fewer
    than ``min_inliers`` inliers end the search."""
    o3d = import_open3d("the plane search")
    P = np.asarray(points_cam, dtype=np.float64)
    left = np.ones(len(P), dtype=bool)
    planes: list[Plane] = []
    o3d.utility.random.seed(int(seed))
    while len(planes) < max_planes and left.sum() >= max(min_inliers, 3):
        idx = np.flatnonzero(left)
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[idx]))
        _, inl = pcd.segment_plane(distance_threshold=distance_m, ransac_n=3, num_iterations=iterations)
        if len(inl) < min_inliers:
            break
        plane = refit_plane(P[idx], np.asarray(inl), distance_m, min_inliers)
        if plane.n_inliers < min_inliers:
            break
        planes.append(plane)
        left &= np.abs(plane.height_m(P)) >= distance_m
    return planes


def support_score(plane: Plane, objects: list[np.ndarray], contact_m: float, below_m: float) -> int:
    """How many objects stand on the plane: an object (its points (M, 3)) stands on ``plane``
    when at most 5 % of its points lie more than ``below_m`` under it and its lowest points (the 2nd
    percentile of height) are within ``contact_m`` of it."""
    n_obj = 0
    for pts in objects:
        if len(pts) == 0:
            continue
        h = plane.height_m(pts)
        if np.mean(h < -below_m) > 0.05:
            continue
        if np.percentile(h, 2) <= contact_m:
            n_obj += 1
    return n_obj


__all__ = ["Plane", "candidate_planes", "refit_plane", "support_score"]
