"""``geometric``: a real baseline from the masked point map alone (no ground truth).

Rule, stated because it is exactly the kind of prior the study probes:

1. Canonical +Z (upright) is a fixed direction *in the camera frame*, ``up_prior_cam``: where world up
   is for the wrist camera in its nominal reach pose (looking ~60 deg down, image top away from the
   robot). It is what a model trained on upright views believes; it does not rotate with the camera.
2. Canonical X is the principal axis (PCA) of the points projected on the plane orthogonal to Z, its sign
   chosen towards the camera's +x (image right); Y = Z x X.
3. The canonical mesh is the box spanned by the points in that frame (an oriented bounding box of the
   visible surface), normalised into [-0.5, 0.5]^3; t is its centre, s its largest extent.
"""
from __future__ import annotations

from typing import ClassVar
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh

from rotenv.errors import InvalidConfigError
from rotenv.metrics.pointcloud import subsample
from rotenv.observation import Observation
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed

#: World up seen by the wrist camera looking 60 deg below the horizon with the image top away from the
#: robot: (0, -cos 60, -sin 60) in OpenCV axes.
DEFAULT_UP_PRIOR_CAM = (0.0, -0.5, -float(np.sqrt(3.0) / 2.0))


@dataclass(frozen=True)
class Geometric:
    up_prior_cam: tuple[float, float, float] = DEFAULT_UP_PRIOR_CAM
    min_points: int = 50
    max_points: int = 4000
    name: str = "geometric"
    summary: ClassVar[str] = "baseline from the point map alone: oriented box, up = a fixed image direction"

    def __post_init__(self) -> None:
        u = np.asarray(self.up_prior_cam, dtype=np.float64)
        if u.shape != (3,) or not np.isfinite(u).all() or np.linalg.norm(u) < 1e-9:
            raise InvalidConfigError(f"geometric up_prior_cam must be a non-zero 3-vector, got {self.up_prior_cam}")

    def reconstruct(self, observation: Observation, i: int) -> ObjectRecon:
        pts = observation.object_points(i)
        if len(pts) < self.min_points:
            raise ReconstructionFailed(f"{len(pts)} valid points in the mask (< {self.min_points})")
        pts = subsample(pts, self.max_points, seed=i)
        z = np.asarray(self.up_prior_cam, dtype=np.float64)
        z = z / np.linalg.norm(z)
        centred = pts - pts.mean(axis=0)
        planar = centred - np.outer(centred @ z, z)
        _, _, vt = np.linalg.svd(planar, full_matrices=False)
        x = vt[0] - (vt[0] @ z) * z
        x /= np.linalg.norm(x)
        if x[0] < 0:
            x = -x
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=1)
        local = pts @ R
        lo, hi = local.min(axis=0), local.max(axis=0)
        ext = hi - lo
        s = float(ext.max())
        if not s > 0:
            raise ReconstructionFailed("degenerate point set (zero extent)")
        t = R @ ((lo + hi) / 2.0)
        V, F = _unit_box()
        box = trimesh.Trimesh(vertices=V * np.maximum(ext / s, 1e-3), faces=F, process=False)
        return ObjectRecon(box, R, t, s)


@lru_cache(maxsize=1)
def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and faces (12, 3) of ``trimesh.creation.box`` with unit extents: scaling the vertices
    gives the same mesh as ``box(extents=...)`` (same vertex and face order) without its processing."""
    b = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    V, F = np.array(b.vertices, dtype=np.float64), np.array(b.faces)
    V.setflags(write=False)
    F.setflags(write=False)
    return V, F
