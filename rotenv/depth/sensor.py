"""``depth="sensor"``: a D435-like depth noise model (seeded): depth-dependent noise, edge dropout, quantisation, range.

Stereo depth error grows with the square of depth: ``sigma_z = z^2 * sigma_disp_px / (f_px * baseline_m)``
(the standard active-stereo model; Intel's D400 depth-quality white paper, "RMS error" section). Defaults:
baseline 50 mm and a 640x480 depth focal length of ~383 px (D435 datasheet / calibration of a typical unit),
sub-pixel disparity noise 0.08 px (Intel's stated typical subpixel RMS). That is ~1.8 mm at 0.65 m. Depth
discontinuities lose pixels (stereo matching fails at occlusion edges), values are quantised to the
D435's default depth unit of 1 mm, and depth outside [min_z_m, max_z_m] reads 0 (invalid).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rotenv.depth.base import true_depth
from rotenv.config import options_config
from rotenv.errors import InvalidConfigError
from rotenv.observation import Observation, PointMap, Privileged


@dataclass(frozen=True)
class SensorNoiseConfig:
    baseline_m: float = 0.050
    focal_px: float = 383.0
    subpixel_rms_px: float = 0.08
    edge_jump_m: float = 0.02       # a 4-neighbour depth jump above this marks an edge pixel
    edge_dropout_prob: float = 0.5  # chance an edge pixel reads 0
    random_dropout_prob: float = 0.002
    depth_unit_m: float = 0.001
    min_z_m: float = 0.175          # D435 minimum depth at 640x480 (datasheet)
    max_z_m: float = 10.0

    def __post_init__(self) -> None:
        for k in ("baseline_m", "focal_px", "depth_unit_m", "max_z_m"):
            if not getattr(self, k) > 0:
                raise InvalidConfigError(f"SensorNoiseConfig.{k} must be > 0, got {getattr(self, k)}")
        for k in ("edge_dropout_prob", "random_dropout_prob"):
            if not 0.0 <= getattr(self, k) <= 1.0:
                raise InvalidConfigError(f"SensorNoiseConfig.{k} must be in [0, 1], got {getattr(self, k)}")

    def sigma_z_m(self, z_m: np.ndarray) -> np.ndarray:
        return z_m**2 * self.subpixel_rms_px / (self.focal_px * self.baseline_m)


def d435_sensor_depth(depth_m: np.ndarray, rng: np.random.Generator, cfg: SensorNoiseConfig) -> np.ndarray:
    """Noisy depth (H, W) float32 metres from ground-truth planar depth (H, W); 0 stays 0."""
    z = depth_m.astype(np.float64)
    valid = z > 0
    noisy = z + rng.standard_normal(z.shape) * cfg.sigma_z_m(z)
    jump = np.zeros_like(valid)
    dz_x = np.abs(np.diff(z, axis=1)) > cfg.edge_jump_m
    dz_y = np.abs(np.diff(z, axis=0)) > cfg.edge_jump_m
    jump[:, 1:] |= dz_x
    jump[:, :-1] |= dz_x
    jump[1:, :] |= dz_y
    jump[:-1, :] |= dz_y
    drop = (jump & (rng.random(z.shape) < cfg.edge_dropout_prob)) | (rng.random(z.shape) < cfg.random_dropout_prob)
    noisy = np.round(noisy / cfg.depth_unit_m) * cfg.depth_unit_m
    keep = valid & ~drop & (noisy >= cfg.min_z_m) & (noisy <= cfg.max_z_m)
    return np.where(keep, noisy, 0.0).astype(np.float32)


class SensorDepth:
    """D435-like depth: depth-dependent noise, edge dropout, 1 mm quantisation, range limits (seeded)."""

    name = "sensor"
    summary = 'D435-like depth noise, edge dropout, 1 mm quantisation (seeded per view)'
    options = SensorNoiseConfig
    uses_privileged = True

    def __init__(self, config: SensorNoiseConfig | None = None, /, **options) -> None:
        self.config = options_config(SensorNoiseConfig, config, options, "depth source 'sensor' options")

    def __call__(self, observation: Observation, rng: np.random.Generator, privileged: Privileged) -> PointMap:
        depth = d435_sensor_depth(true_depth(privileged, f"depth source {self.name!r}"), rng, self.config)
        return PointMap.from_depth(depth, observation.K)


__all__ = ["SensorDepth", "SensorNoiseConfig", "d435_sensor_depth"]
