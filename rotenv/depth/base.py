"""The point-map source protocol, and the true depth the sources that start from it read."""
from __future__ import annotations

from typing import Protocol

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.observation import Observation, PointMap, Privileged


class PointMapSource(Protocol):
    def __call__(self, observation: Observation, rng: np.random.Generator) -> PointMap:
        """The point map of one view (camera frame of that view)."""
        ...


def true_depth(privileged: Privileged | None, who: str, uses: str = "starts from",
               instead: str = "use a depth source that reads the image instead") -> np.ndarray:
    """The view's true planar depth (H, W) metres from ``privileged``; a ``ValueError`` naming ``who`` (and what
    it ``uses`` the truth for, and what to do ``instead``) when the view has none."""
    if privileged is None or privileged.depth_gt_m is None:
        raise RotenvInputError(f"{who} {uses} the true depth, but this view has none (a recording without "
                         f"ground-truth depth?); {instead}")
    return privileged.depth_gt_m


__all__ = ["PointMapSource", "true_depth"]
