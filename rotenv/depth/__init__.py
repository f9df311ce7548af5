"""Point-map sources (a registry): a depth source turns the rendered planar depth into the depth the
pipeline sees; the point map is its back-projection with the colour intrinsics (depth aligned to colour).

Each source is ``fn(depth_m (H,W) float32, K (3,3), rng: np.random.Generator) -> depth_m (H,W) float32``
with 0 marking invalid pixels. Names: ``gt``, ``sensor``.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rotenv.depth.sensor import SensorNoiseConfig, d435_sensor_depth
from rotenv.errors import InvalidConfigError, UnknownNameError, config_from_kwargs

DepthSource = Callable[[np.ndarray, np.ndarray, np.random.Generator], np.ndarray]


def _gt(**kwargs) -> DepthSource:
    if kwargs:
        raise InvalidConfigError(f"depth 'gt' takes no depth_kwargs, got {sorted(kwargs)}")
    return lambda depth_m, K, rng: depth_m.copy()


def _sensor(**kwargs) -> DepthSource:
    cfg = config_from_kwargs(SensorNoiseConfig, kwargs, "depth 'sensor' depth_kwargs")
    return lambda depth_m, K, rng: d435_sensor_depth(depth_m, rng, cfg)


DEPTH_SOURCES: dict[str, Callable[..., DepthSource]] = {"gt": _gt, "sensor": _sensor}


def make_depth_source(name: str, **kwargs) -> DepthSource:
    if name not in DEPTH_SOURCES:
        raise UnknownNameError("depth source", name, DEPTH_SOURCES)
    return DEPTH_SOURCES[name](**kwargs)
