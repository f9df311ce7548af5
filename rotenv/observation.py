"""What a model sees (:class:`Observation`, :class:`PointMap`) and what only declared components may read
(:class:`Privileged`).

Every depth source, reconstructor and pose stage receives an :class:`Observation`: the RGB image, the
instance masks, the intrinsics and, once a point-map source has run, the point map (and its depth). The
simulator's ground truth (object meshes and poses, the rendered depth, gravity) and the known camera motion
are in :class:`Privileged`, which the pipeline hands only to components that declare
``uses_privileged = True`` (the depth sources ``gt`` and ``sensor``, which start from the true depth; the
harness checks ``oracle`` and ``prior_bias``; a relative-depth alignment against true depth) as the keyword
argument ``privileged``; any other component gets nothing to read. Evaluation gets the truth from the env
directly.

Frames and units (see ``docs/conventions.md``): OpenCV camera frame of the current view (x right, y down,
z forward), metres, pixel centres at integer coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import trimesh

from rotenv.errors import RotenvInputError
from rotenv.camera import backproject


@dataclass(frozen=True)
class PointMap:
    """A point-map source's output for one view.

    Attributes:
        points_cam: (H, W, 3) float32 camera-frame points (metres when ``is_metric``), one per pixel.
        valid: (H, W) bool, pixels with a usable point (``points_cam`` is 0 elsewhere).
        K_used: (3, 3) float64 intrinsics the points were back-projected with (a monocular model may estimate
            its own).
        is_metric: True when the points are in metres; False for relative (up-to-scale) geometry.
        aligned_to_truth: ``""``, or the alignment mode (``"scale"``, ``"scale_shift"``,
            ``"disparity_affine"``) with which a relative prediction was fitted to the *true* depth of this
            view (:mod:`rotenv.depth.align`): such points are metric only thanks to privileged truth.
    """

    points_cam: np.ndarray
    valid: np.ndarray
    K_used: np.ndarray
    is_metric: bool = True
    aligned_to_truth: str = ""

    def __post_init__(self) -> None:
        p, v = np.asarray(self.points_cam), np.asarray(self.valid)
        if p.ndim != 3 or p.shape[2] != 3 or v.shape != p.shape[:2] or v.dtype != bool:
            raise RotenvInputError(f"PointMap needs points_cam (H, W, 3) and a bool valid mask (H, W); got "
                             f"{p.shape} and {v.shape} {v.dtype}")
        if np.asarray(self.K_used).shape != (3, 3):
            raise RotenvInputError(f"PointMap.K_used must be (3, 3), got {np.asarray(self.K_used).shape}")

    @classmethod
    def from_depth(cls, depth_m: np.ndarray, K: np.ndarray, is_metric: bool = True) -> "PointMap":
        """Back-project planar depth (H, W) with ``K`` (3, 3); pixels with depth <= 0 or not finite are
        invalid (their points are 0)."""
        z = np.asarray(depth_m, dtype=np.float32)
        valid = np.isfinite(z) & (z > 0)
        z = np.where(valid, z, np.float32(0.0))
        return cls(backproject(z, K), valid, np.asarray(K, dtype=np.float64), bool(is_metric))

    @cached_property
    def depth_m(self) -> np.ndarray:
        """(H, W) float32 planar depth of the points (z), 0 where invalid (computed once)."""
        return np.where(self.valid, self.points_cam[..., 2], np.float32(0.0)).astype(np.float32, copy=False)


@dataclass(frozen=True)
class Observation:
    """One view as a model sees it.

    Attributes:
        rgb: (H, W, 3) uint8 colour image.
        instance: (H, W) int32 instance masks: 0 background, ``i + 1`` for object index ``i``.
        K: (3, 3) float64 intrinsics of ``rgb`` (pixels).
        n_objects: number of object indices ``0 .. n_objects - 1`` a component is asked about.
        depth_m: (H, W) float32 depth aligned to ``rgb`` (metres, 0 = no reading) or None. What a
            point-map source sees: a depth channel the camera measured itself (a real RGB-D recording), else
            None; in simulation the rendered depth is truth (:attr:`Privileged.depth_gt_m`). What
            reconstructors and pose stages see: the point map's z.
        point_map: the point-map source's :class:`PointMap`, or None before it has run.
        measured_gravity_cam: (3,) float64 unit gravity the camera measured itself (a recording's IMU), in this view's
            camera frame, or None (the simulator's truth is :attr:`Privileged.gravity_cam`).
    """

    rgb: np.ndarray
    instance: np.ndarray
    K: np.ndarray
    n_objects: int
    depth_m: np.ndarray | None = None
    point_map: PointMap | None = field(default=None, repr=False)
    measured_gravity_cam: np.ndarray | None = None

    def with_point_map(self, point_map: PointMap) -> "Observation":
        """This view as the stages after the point-map source see it: ``point_map`` set and ``depth_m`` its z."""
        return replace(self, point_map=point_map, depth_m=point_map.depth_m)

    def mask(self, i: int) -> np.ndarray:
        """(H, W) bool mask of object index i (instance id i + 1)."""
        return self.instance == i + 1

    def object_points(self, i: int) -> np.ndarray:
        """(M, 3) float64 point-map points inside object i's mask with a valid point (camera frame), in
        row-major pixel order; (0, 3) when there are none. Needs the point map."""
        return self._points_by_object.get(i + 1, np.empty((0, 3)))

    @cached_property
    def _points_by_object(self) -> dict[int, np.ndarray]:
        if self.point_map is None:
            raise RotenvInputError("this Observation has no point map yet (the point-map source runs first)")
        # one pass over the image for all objects (a mask per object costs a full-image compare each)
        inst = self.instance.ravel()
        pts = self.point_map.points_cam.reshape(-1, 3)
        idx = np.flatnonzero((inst > 0) & self.point_map.valid.ravel())
        ids = inst[idx]
        # a stable sort of small ids: as uint16 numpy radix-sorts them (same order, a fraction of the time)
        order = np.argsort(ids.astype(np.uint16) if ids.max(initial=0) < 65536 else ids, kind="stable")
        idx, ids = idx[order], ids[order]
        bounds = np.flatnonzero(np.diff(ids)) + 1
        return {int(g[0]): pts[j].astype(np.float64) for g, j in
                zip(np.split(ids, bounds), np.split(idx, bounds)) if len(g)}


@dataclass(frozen=True)
class ObjectTruth:
    """Simulator ground truth for one object, in the *current* camera frame."""

    name: str
    kind: str
    symmetry: str
    canonical_mesh: trimesh.Trimesh
    scale_m: float
    R_cam_obj: np.ndarray  # (3, 3)
    t_cam_obj: np.ndarray  # (3,) metres, canonical origin (bbox centre) in the camera frame


@dataclass(frozen=True)
class Privileged:
    """What a real model never sees: the simulator's truth for one view.

    Attributes:
        truth: per object index, :class:`ObjectTruth` in the current camera frame.
        R_cur_ref, t_cur_ref: (3, 3), (3,) metres, the known camera motion, reference -> current view:
            ``x_cur = R_cur_ref @ x_ref + t_cur_ref``.
        gravity_cam: (3,) unit vector, true gravity in the current camera frame.
        depth_gt_m: (H, W) float32 true planar depth of the view (metres, 0 = nothing hit), or None.
    """

    truth: tuple[ObjectTruth, ...]
    R_cur_ref: np.ndarray
    t_cur_ref: np.ndarray
    gravity_cam: np.ndarray
    depth_gt_m: np.ndarray | None = None


def uses_privileged(component) -> bool:
    """Whether a component declared that it reads :class:`Privileged` (class attribute ``uses_privileged``)."""
    return bool(getattr(component, "uses_privileged", False))


__all__ = ["Observation", "ObjectTruth", "PointMap", "Privileged", "uses_privileged"]
