"""Headless RGB, metric depth and instance segmentation of one MuJoCo camera.

Two GPU passes per view instead of ``mujoco.Renderer``'s three: a colour pass, and a pass with MuJoCo's
segmentation flags whose depth buffer is read together with the ids (``mjr_readPixels(ids, depth)``). MuJoCo
draws segmentation without multisampling, so the depth is each pixel's own also with the ``quality``
profile's MSAA (read from the colour pass it would be averaged across depth edges). The depth conversion and id decoding follow ``mujoco.Renderer`` exactly (mujoco
4.0 ``rendering/classic/renderer.py``); ``tests/test_render.py`` checks all three images against it.

Facts this relies on (checked with mujoco 4.0): depth is metric planar z; empty pixels read the far plane (we
zero them using the segmentation); segmentation decodes to [object id, object type] with -1 for background.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import numpy as np

from rotenv.sim import gl_backend
from rotenv.errors import InvalidConfigError, UsageError

PROFILES = ("fast", "quality")

# The process that created the first GL context. Mesa's llvmpipe keeps worker threads that do not survive
# fork(): a forked child that renders after its parent has rendered hangs in mjr_render. We refuse clearly
# instead (the fix is the "spawn" start method).
_GL_OWNER_PID: int | None = None


@dataclass(frozen=True)
class RenderConfig:
    """Image size (pixels) and render profile: ``fast`` = no shadows, no MSAA, no reflections."""

    width: int = 640
    height: int = 480
    profile: str = "fast"

    def __post_init__(self) -> None:
        if self.profile not in PROFILES:
            raise InvalidConfigError(f"render_profile {self.profile!r} is not one of {PROFILES}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise InvalidConfigError(f"image size {self.width}x{self.height} outside 16..4096 pixels")


@dataclass(frozen=True)
class Frame:
    """One rendered view. ``depth_m`` (H, W) float32 planar z, 0 where nothing was hit; ``instance``
    (H, W) int32 object instance ids (0 = background/table/robot, i+1 = scene object i)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    instance: np.ndarray


def prepare_model_for_rendering(model: mujoco.MjModel, config: RenderConfig) -> None:
    """Settings that must be on the model before a render context is created (MSAA, framebuffer,
    shadow map, headlight)."""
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
        global _GL_OWNER_PID
        if _GL_OWNER_PID is not None and _GL_OWNER_PID != os.getpid():
            raise UsageError(
                "rotenv cannot render in a process forked from one that already rendered (Mesa llvmpipe/EGL "
                "state does not survive fork and rendering would hang). Use the 'spawn' start method, e.g. "
                "gymnasium.make_vec(..., vectorization_mode='async', vector_kwargs={'context': 'spawn'}) or "
                "multiprocessing.get_context('spawn').")
        _GL_OWNER_PID = os.getpid()
        prepare_model_for_rendering(model, config)
        self.config = config
        self._model = model
        w, h = config.width, config.height
        self._con, self._gl = None, None
        # the backend in effect (rotenv.sim.gl_backend: headless by itself without a display), made current
        self._gl = gl_backend.create_gl_context(w, h)
        try:
            self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        except mujoco.FatalError as e:  # e.g. "an OpenGL platform library has not been loaded"
            raise gl_backend.GLBackendError(gl_backend.describe_failure(e)) from e
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._opt = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, w, h)
        flags = self._scene.flags
        quality = config.profile == "quality"
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = quality
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = quality
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._rgb = np.empty((h, w, 3), np.uint8)
        self._seg_rgb = np.empty((h, w, 3), np.uint8)
        self._depth = np.empty((h, w), np.float32)
        # segmentation id -> instance lookup; index 0 is for background (-1 -> 0 after the +1 shift).
        self._geom_instance = np.concatenate([[0], np.asarray(geom_instance, dtype=np.int32)])

    def _update(self, data: mujoco.MjData, camera: int) -> None:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = int(camera)
        mujoco.mjv_updateScene(self._model, data, self._opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL.value,
                               self._scene)

    def _metric_depth(self, buf: np.ndarray) -> np.ndarray:
        # reversed-Z perspective depth -> metric planar z, as mujoco.Renderer does it (float64 math)
        extent = self._model.stat.extent
        znear = np.float32(self._model.vis.map.znear * extent)
        zfar = np.float32(self._model.vis.map.zfar * extent)
        c_coef = -(zfar + znear) / (zfar - znear)
        d_coef = -(np.float32(2) * zfar * znear) / (zfar - znear)
        c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
        d_coef = np.float32(-0.5) * d_coef
        return (d_coef / (buf.astype(np.float64) + c_coef)).astype(np.float32)

    def render(self, data: mujoco.MjData, camera: int) -> Frame:
        if self._gl is not None:
            self._gl.make_current()
        self._update(data, camera)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        flags = self._scene.flags
        saved = flags.copy()
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            # depth from the segmentation pass: MuJoCo draws it without multisampling, so with the quality
            # profile's MSAA the depth is still each pixel's own (the colour pass would average it across edges)
            mujoco.mjr_render(self._rect, self._scene, self._con)
            mujoco.mjr_readPixels(self._seg_rgb, self._depth, self._rect, self._con)
        finally:
            np.copyto(flags, saved)
        # GL images are bottom-up
        rgb = np.ascontiguousarray(self._rgb[::-1])
        seg = self._seg_rgb[::-1]
        if self._scene.ngeom < 255:  # every id + 1 fits the red byte (green and blue stay 0)
            segid = seg[..., 0]
        else:
            seg = seg.astype(np.int32)
            segid = seg[..., 0] + (seg[..., 1] << 8) + (seg[..., 2] << 16)  # 0 = background, else segid + 1
        lut = np.zeros(max(self._scene.ngeom + 1, 256), dtype=np.int32)
        geoms = self._scene.geoms
        for k in range(self._scene.ngeom):
            g = geoms[k]
            if g.segid != -1 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = self._geom_instance[g.objid + 1]
        hit = segid > 0
        instance = lut[segid]
        depth = np.where(hit, self._metric_depth(self._depth[::-1]), 0.0).astype(np.float32)
        return Frame(rgb=rgb, depth_m=depth, instance=instance)

    def close(self) -> None:
        if self._con is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
