"""``rotation_mode="homography"``: the study's constant-FOV crops of one wide-FOV reference render.

The crop geometry (the homography, the sampling, the paper's source and target cameras) is
:mod:`rotenv.protocols.crop`; this module renders the source view of a simulated scene with the wrist camera
at a temporarily changed ``cam_fovy`` (MuJoCo renders a ``fovy`` camera with square pixels and the principal
point at the image centre) and serves each rotated view as a crop of it. The camera is still moved, so the
truth and gravity of a view are those of the rotated camera.
"""
from __future__ import annotations

import mujoco
import numpy as np

from rotenv.camera import Intrinsics
from rotenv.errors import InvalidConfigError, UsageError
from rotenv.protocols.base import CameraMotion
from rotenv.protocols.camera import CameraMover, CameraRotator
from rotenv.protocols.crop import HomographyConfig, HomographyOptions, fov_deg, homography_config, warp_view
from rotenv.sim.render import Frame, RenderConfig, SceneRenderer
from rotenv.sim.scene import Scene


class HomographyCrop:
    """``homography``: the study's constant-FOV crops of one wide-FOV reference render. Options
    (``rotation_kwargs``): :class:`~rotenv.protocols.crop.HomographyOptions`; the observation's intrinsics are
    the target crop's."""

    name = "homography"
    summary = "the study's constant-FOV crops of one wide-FOV reference render"
    subject = "scene"
    options = HomographyOptions

    def __init__(self, render: RenderConfig, control: str = "camera", **options) -> None:
        if control != "camera":
            raise InvalidConfigError("rotation_mode='homography' synthesises rotations of one reference image; "
                                     f"it needs control='camera', got control={control!r}")
        self.render = render
        #: validated source / target intrinsics; the target is the observation's
        self.homography_config = homography_config(HomographyOptions(**options), render.width, render.height)
        check_mujoco_renderable(self.homography_config.source)
        self.intrinsics = self.homography_config.target
        self.mover = CameraMover(control)
        self.source = None
        self._target_renderer: SceneRenderer | None = None
        self._R_cur_ref = np.eye(3)

    @property
    def rotator(self) -> CameraRotator:
        return self.mover.rotator

    def reset(self, scene: Scene, arm_qpos: np.ndarray | None = None) -> CameraMotion:
        self.close()
        self.mover.reset(scene, arm_qpos)
        self.source = HomographySource(scene.model, scene.geom_instance, self.homography_config,
                                       profile=self.render.profile)
        self.source.render_reference(scene.data, scene.camera_id)  # every view is a crop of this one render
        self._R_cur_ref = np.eye(3)
        return self.mover.reference_motion()

    def apply(self, action: np.ndarray) -> CameraMotion:
        self.mover.move(action)  # the camera moves too: truth and gravity are the rotated camera's
        m = self.mover.motion()
        self._R_cur_ref = m.R_cur_ref
        return m

    def observe(self) -> tuple[Frame, np.ndarray]:
        return self.source.view(self._R_cur_ref)

    def target_renderer(self) -> SceneRenderer:
        """A wrist-camera renderer at the target's image size, for true re-renders to compare the crops with
        (:mod:`rotenv.protocols.check`); made on first use, kept until the next reset."""
        if self._target_renderer is None:
            sc = self.mover.scene
            self._target_renderer = SceneRenderer(sc.model, self.render, sc.geom_instance)
        return self._target_renderer

    def close(self) -> None:
        if self.source is not None:
            self.source.close()
            self.source = None
        if self._target_renderer is not None:
            self._target_renderer.close()
            self._target_renderer = None


class HomographySource:
    """Convenience for the env's ``homography`` mode: owns the source renderer of one compiled model,
    renders the reference source once, then synthesises rotated target views from it."""

    def __init__(self, model: mujoco.MjModel, geom_instance: np.ndarray, cfg: HomographyConfig,
                 profile: str = "fast") -> None:
        self.cfg = cfg
        self._model = model
        self._renderer = make_source_renderer(model, geom_instance, cfg, profile)
        self.frame: Frame | None = None

    def render_reference(self, data: mujoco.MjData, camera_id: int) -> Frame:
        """Render (and keep) the source view; the camera must be at its reference pose."""
        self.frame = render_source(self._model, data, camera_id, self._renderer, self.cfg)
        return self.frame

    def view(self, R_a: np.ndarray) -> tuple[Frame, np.ndarray]:
        """Target view and valid mask for rotation ``R_a`` (reference -> rotated)."""
        if self.frame is None:
            raise UsageError("call render_reference() before view()")
        t = self.cfg.target
        return warp_view(self.frame, self.cfg.source, t, R_a, (t.width, t.height))

    def close(self) -> None:
        self._renderer.close()


def source_camera_fovy_deg(cfg: HomographyConfig) -> float:
    """The ``cam_fovy`` (degrees) that makes a MuJoCo camera render ``cfg.source`` at its resolution."""
    return fov_deg(cfg.source.height, cfg.source.fy)


def check_mujoco_renderable(K: Intrinsics, what: str = "source") -> None:
    tol = 1e-6 * max(K.fx, 1.0)
    if abs(K.fx - K.fy) > tol or abs(K.cx - (K.width - 1) / 2) > 1e-6 or abs(K.cy - (K.height - 1) / 2) > 1e-6:
        raise InvalidConfigError(
            f"MuJoCo renders a fovy camera with square pixels and the principal point at the image centre; the "
            f"{what} intrinsics {K} are not of that form (need fx == fy, cx == (W-1)/2, cy == (H-1)/2)")


def make_source_renderer(model: mujoco.MjModel, geom_instance: np.ndarray, cfg: HomographyConfig,
                         profile: str = "fast") -> SceneRenderer:
    """A second :class:`SceneRenderer` at the source resolution (raises the model's offscreen buffer size).
    Call it after the model is compiled; it is tied to that model."""
    check_mujoco_renderable(cfg.source)
    return SceneRenderer(model, RenderConfig(width=cfg.source.width, height=cfg.source.height, profile=profile),
                         geom_instance)


def render_at_fovy(model: mujoco.MjModel, data: mujoco.MjData, camera_id: int, renderer: SceneRenderer,
                   K: Intrinsics, what: str = "requested") -> Frame:
    """Render camera ``camera_id`` as it is posed now with intrinsics ``K`` (square pixels, principal point at
    the image centre, ``renderer``'s size) by setting ``model.cam_fovy[camera_id]`` to ``K``'s vertical FOV
    for the duration of the render; the original value is restored even if rendering fails."""
    check_mujoco_renderable(K, what)
    rc = renderer.config
    if (rc.width, rc.height) != (K.width, K.height):
        raise InvalidConfigError(f"renderer is {rc.width}x{rc.height}, the intrinsics need {K.width}x{K.height}")
    if model.cam_sensorsize[camera_id].any():
        raise InvalidConfigError(f"camera {camera_id} is defined by sensorsize/focal, not fovy; it cannot be "
                                 "re-rendered at other intrinsics by changing cam_fovy")
    saved = float(model.cam_fovy[camera_id])
    model.cam_fovy[camera_id] = fov_deg(K.height, K.fy)
    try:
        return renderer.render(data, camera_id)
    finally:
        model.cam_fovy[camera_id] = saved


def render_source(model: mujoco.MjModel, data: mujoco.MjData, camera_id: int, renderer_src: SceneRenderer,
                  cfg: HomographyConfig) -> Frame:
    """Render the wide source view with camera ``camera_id`` as it is posed now (put it at the reference
    pose first), by setting ``model.cam_fovy[camera_id]`` to the source's vertical FOV for the duration of
    the render; the original value is restored even if rendering fails."""
    rc = renderer_src.config
    if (rc.width, rc.height) != (cfg.source.width, cfg.source.height):
        raise InvalidConfigError(f"source renderer is {rc.width}x{rc.height}, the source intrinsics need "
                                 f"{cfg.source.width}x{cfg.source.height}; use make_source_renderer")
    return render_at_fovy(model, data, camera_id, renderer_src, cfg.source, "source")


__all__ = ["HomographyCrop", "HomographySource", "make_source_renderer", "render_at_fovy", "render_source",
           "source_camera_fovy_deg"]
