"""What the pipeline returns: one :class:`ViewResult` per view, one :class:`ObjectResult` per object."""
from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from rotenv.metrics.canonical import revolution_axes
from rotenv.metrics.physics import ConvexHull3
from rotenv.observation import PointMap
from rotenv.recon.base import ObjectRecon


@dataclass
class ObjectResult:
    """Pipeline output for one object in one view (camera frame of that view)."""

    recon: ObjectRecon | None
    error: str = ""
    #: the exception that made the object fail (None when it did not): callers decide by its type (a sweep
    #: runs views again whose objects failed with a TransportError)
    failure: BaseException | None = None
    canonical_points: np.ndarray | None = None  # (n, 3) samples of the canonical mesh
    observed_points: np.ndarray | None = None   # (m, 3) masked point-map segment (subsampled)
    segment_points: np.ndarray | None = None    # (M, 3) the whole masked point-map segment
    gar_R: np.ndarray | None = None             # (3, 3) GAR-refined rotation (None when GAR is off)
    canonical_hull: ConvexHull3 | None = None   # convex hull of the canonical mesh (penetration)

    @property
    def ok(self) -> bool:
        return self.recon is not None

    @functools.cached_property
    def revolution_axes(self) -> tuple[int, ...]:
        """Canonical axes (0 = X, 1 = Y, 2 = Z) about which the canonical mesh is a solid of revolution
        (:func:`rotenv.metrics.canonical.revolution_axes`); computed on first use, i.e. for the reference
        view's objects, whose shape the ICP-based metrics compare against."""
        return revolution_axes(self.recon.canonical_mesh)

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
    """The pipeline's output for one view: the point map, and one :class:`ObjectResult` per object index."""

    point_map: PointMap
    objects: list[ObjectResult]
    timings_ms: dict
    #: (3,) the gravity cue GAR used (camera frame); NaN where an estimate failed (GAR was then skipped)
    gravity_cam: np.ndarray | None = None
    gravity_error: str = ""
    #: what the cue says about its estimate (e.g. a fallback to the reference view's), "" when nothing
    gravity_note: str = ""
    #: the cue's numbers for the view (``plane``: ``gravity_plane_inliers``, ``gravity_plane_offset_m``)
    gravity_details: dict = field(default_factory=dict)

    @property
    def depth_m(self) -> np.ndarray:
        """(H, W) float32 planar depth of the point map (metres when metric), 0 where invalid."""
        return self.point_map.depth_m


__all__ = ["ObjectResult", "ViewResult"]
