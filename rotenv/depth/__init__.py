"""Point-map sources: ``source(observation, rng) -> PointMap``.

A point-map source sees the view's :class:`~rotenv.observation.Observation` (RGB, masks, intrinsics and the
camera's depth channel) and a per-view ``numpy.random.Generator`` (seeded per episode and view, so noise is
reproducible), and returns a :class:`~rotenv.observation.PointMap`: camera-frame points per pixel, a valid mask,
the intrinsics it back-projected with and whether it is metric. The registry
(:data:`rotenv.registry.DEPTH_SOURCES`) maps names to sources:

* ``gt`` -- the camera's depth as is (in simulation the rendered planar depth: a perfect sensor);
* ``sensor`` -- a D435-like noise model on that depth (:mod:`rotenv.depth.sensor`).

A monocular depth model implements the same call from ``observation.rgb`` (and ``observation.K`` or its own
intrinsics). A source that must read the truth (e.g. a relative-depth alignment against true depth) declares
``uses_privileged = True`` and is called with ``privileged=``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rotenv.depth.sensor import SensorNoiseConfig, d435_sensor_depth
from rotenv.observation import Observation, PointMap


class PointMapSource(Protocol):
    def __call__(self, observation: Observation, rng: np.random.Generator) -> PointMap:
        """The point map of one view (camera frame of that view)."""
        ...


def _camera_depth(observation: Observation, who: str) -> np.ndarray:
    if observation.depth_m is None:
        raise ValueError(f"depth source {who!r} reads the camera's depth channel, but this observation has none "
                         "(an RGB-only source? use a monocular depth source instead)")
    return observation.depth_m


@dataclass(frozen=True)
class GroundTruthDepth:
    """The camera's depth as is: a perfect RGB-D sensor (in simulation, the rendered planar depth)."""

    name: str = "gt"

    def __call__(self, observation: Observation, rng: np.random.Generator) -> PointMap:
        return PointMap.from_depth(_camera_depth(observation, self.name), observation.K)


class SensorDepth:
    """D435-like depth: depth-dependent noise, edge dropout, 1 mm quantisation, range limits (seeded)."""

    name = "sensor"

    def __init__(self, config: SensorNoiseConfig | None = None) -> None:
        self.config = SensorNoiseConfig() if config is None else config

    def __call__(self, observation: Observation, rng: np.random.Generator) -> PointMap:
        depth = d435_sensor_depth(_camera_depth(observation, self.name), rng, self.config)
        return PointMap.from_depth(depth, observation.K)


def make_depth_source(name: str, **kwargs) -> PointMapSource:
    """The point-map source called ``name`` (:data:`rotenv.registry.DEPTH_SOURCES`) with its options."""
    from rotenv.registry import DEPTH_SOURCES

    return DEPTH_SOURCES.make(name, **kwargs)


__all__ = ["GroundTruthDepth", "PointMapSource", "SensorDepth", "SensorNoiseConfig", "make_depth_source"]
