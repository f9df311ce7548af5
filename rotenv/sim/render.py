"""Headless RGB, metric depth and instance segmentation from ``mujoco.Renderer``.

Facts this relies on (DESIGN section 8): ``mujoco.Renderer`` depth is metric planar z; empty pixels read
the far plane (we zero them using the segmentation); segmentation is (H, W, 2) int32 [object id, object
type] with -1 for background. One ``update_scene`` serves the three passes.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

PROFILES = ("fast", "quality")


@dataclass(frozen=True)
class RenderConfig:
    """Image size (pixels) and render profile: ``fast`` = no shadows, no MSAA, no reflections."""

    width: int = 640
    height: int = 480
    profile: str = "fast"

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise ValueError(f"render_profile {self.profile!r} is not one of {PROFILES}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"image size {self.width}x{self.height} outside 16..4096 pixels")


@dataclass(frozen=True)
class Frame:
    """One rendered view. ``depth_m`` (H, W) float32 planar z, 0 where nothing was hit; ``instance``
    (H, W) int32 object instance ids (0 = background/table/robot, i+1 = scene object i)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    instance: np.ndarray


def prepare_model_for_rendering(model: mujoco.MjModel, config: RenderConfig) -> None:
    """Settings that must be on the model before a Renderer is created (MSAA, framebuffer, headlight)."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, config.width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, config.height)
    model.vis.quality.offsamples = 0 if config.profile == "fast" else 4
    if config.profile == "quality":  # a finer, tighter shadow map: less shadow acne on curved sides
        model.vis.quality.shadowsize = 8192
        model.vis.map.shadowclip = 0.5
        model.vis.map.shadowscale = 0.3
    # The headlight follows the camera: with it on, rotated views are not a pure rotation of one another.
    model.vis.headlight.active = 0


class SceneRenderer:
    """Renders one camera of a model into :class:`Frame` s; maps geoms to object instance ids."""

    def __init__(self, model: mujoco.MjModel, config: RenderConfig, geom_instance: np.ndarray) -> None:
        """``geom_instance`` (ngeom,) int32: instance id of each geom (0 for non-objects)."""
        prepare_model_for_rendering(model, config)
        self.config = config
        self._model = model
        self._renderer = mujoco.Renderer(model, height=config.height, width=config.width)
        flags = self._renderer.scene.flags
        quality = config.profile == "quality"
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = quality
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = quality
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        # segmentation id -> instance lookup; index 0 is for background (-1 -> 0 after the +1 shift).
        self._geom_instance = np.concatenate([[0], np.asarray(geom_instance, dtype=np.int32)])

    def render(self, data: mujoco.MjData, camera: str | int) -> Frame:
        r = self._renderer
        r.update_scene(data, camera=camera)
        rgb = r.render()
        r.enable_depth_rendering()
        depth = r.render()
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        seg = r.render()
        r.disable_segmentation_rendering()
        hit = seg[..., 0] >= 0
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
        geom_ids = np.where(hit & is_geom, seg[..., 0], -1)
        instance = self._geom_instance[geom_ids + 1]
        depth = np.where(hit, depth, 0.0).astype(np.float32)
        return Frame(rgb=rgb, depth_m=depth, instance=instance.astype(np.int32))

    def render_rgb(self, data: mujoco.MjData, camera: str | int) -> np.ndarray:
        self._renderer.update_scene(data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()
