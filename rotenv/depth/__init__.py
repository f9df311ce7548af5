"""Point-map sources: ``source(observation, rng) -> PointMap``.

A point-map source sees the view's :class:`~rotenv.observation.Observation` (RGB, masks, intrinsics, and a
depth channel only where the camera measured one itself) and a per-view ``numpy.random.Generator`` (seeded per episode and view, so noise is
reproducible), and returns a :class:`~rotenv.observation.PointMap`: camera-frame points per pixel, a valid mask,
the intrinsics it back-projected with and whether it is metric. The registry
(:data:`rotenv.registry.DEPTH_SOURCES`) maps names to sources:

* ``gt`` -- the true depth as is (in simulation the rendered planar depth: a perfect sensor);
* ``sensor`` -- a D435-like noise model on the true depth (:mod:`rotenv.depth.sensor`).

Both start from the simulator's true depth, so both declare ``uses_privileged = True`` and read
``privileged.depth_gt_m``. A monocular depth model implements the same call from ``observation.rgb`` (and
``observation.K`` or its own intrinsics) and, not declaring it, is never given the true depth.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np

from rotenv.depth.sensor import SensorNoiseConfig, d435_sensor_depth
from rotenv.observation import Observation, PointMap, Privileged


class PointMapSource(Protocol):
    def __call__(self, observation: Observation, rng: np.random.Generator) -> PointMap:
        """The point map of one view (camera frame of that view)."""
        ...


def _true_depth(privileged: Privileged | None, who: str) -> np.ndarray:
    if privileged is None or privileged.depth_gt_m is None:
        raise ValueError(f"depth source {who!r} starts from the true depth, but this view has none (a recording "
                         "without ground-truth depth? use a depth source that reads the image instead)")
    return privileged.depth_gt_m


@dataclass(frozen=True)
class GroundTruthDepth:
    """The true depth as is: a perfect RGB-D sensor (in simulation, the rendered planar depth)."""

    name: str = "gt"
    uses_privileged: ClassVar[bool] = True

    def __call__(self, observation: Observation, rng: np.random.Generator, privileged: Privileged) -> PointMap:
        return PointMap.from_depth(_true_depth(privileged, self.name), observation.K)


class SensorDepth:
    """D435-like depth: depth-dependent noise, edge dropout, 1 mm quantisation, range limits (seeded)."""

    name = "sensor"
    uses_privileged = True

    def __init__(self, config: SensorNoiseConfig | None = None) -> None:
        self.config = SensorNoiseConfig() if config is None else config

    def __call__(self, observation: Observation, rng: np.random.Generator, privileged: Privileged) -> PointMap:
        depth = d435_sensor_depth(_true_depth(privileged, self.name), rng, self.config)
        return PointMap.from_depth(depth, observation.K)


def make_depth_source(name: str, **kwargs) -> PointMapSource:
    """The point-map source called ``name`` (:data:`rotenv.registry.DEPTH_SOURCES`) with its options."""
    from rotenv.registry import DEPTH_SOURCES

    return DEPTH_SOURCES.make(name, **kwargs)


__all__ = ["GroundTruthDepth", "PointMapSource", "SensorDepth", "SensorNoiseConfig", "make_depth_source"]
