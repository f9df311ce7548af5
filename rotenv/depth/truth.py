"""``depth="gt"``: the true depth as is."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rotenv.depth.base import true_depth
from rotenv.observation import Observation, PointMap, Privileged


@dataclass(frozen=True)
class GroundTruthDepth:
    """The true depth as is: a perfect RGB-D sensor (in simulation, the rendered planar depth)."""

    name: str = "gt"
    summary: ClassVar[str] = "the camera's depth as is (in simulation: the rendered depth, a perfect sensor)"
    #: its point map is the truth (the MDE-side metrics are off by default)
    is_ground_truth: ClassVar[bool] = True
    uses_privileged: ClassVar[bool] = True

    def __call__(self, observation: Observation, rng: np.random.Generator, privileged: Privileged) -> PointMap:
        return PointMap.from_depth(true_depth(privileged, f"depth source {self.name!r}"), observation.K)


__all__ = ["GroundTruthDepth"]
