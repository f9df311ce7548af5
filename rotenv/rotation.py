"""Rotation protocols: how a view at a requested camera rotation comes about (one plugin family).

Each protocol implements the same three calls (dm_control's Task idea), so ``env.step`` is one fixed sequence:

* ``reset(scene, arm_qpos=None) -> CameraMotion``: take a freshly built scene, put the camera at the episode's
  reference pose (optionally from another arm pose) and return that (identity) motion;
* ``apply(action) -> CameraMotion``: move to the view of ``action`` and return the achieved camera motion;
* ``observe() -> (Frame, valid_px)``: the current view's RGB, depth and instance ids, and (H, W) bool pixels
  that hold image data (None when every pixel does);

plus ``intrinsics`` (the observation's :class:`~rotenv.camera.Intrinsics`, set by ``reset``) and ``close()``.
Registered in :data:`rotenv.registry.ROTATION_PROTOCOLS`; factories are called as
``factory(options..., render=RenderConfig, control="camera" | "joints")``.

* ``camera`` (:class:`CameraReRender`) -- the wrist camera is rotated about its optical centre
  (``model.cam_quat``) and the scene re-rendered.
* ``homography`` (:class:`HomographyCrop`) -- one wide-FOV reference render; each view is the study's
  constant-FOV crop of it (:mod:`rotenv.homography`). The camera is still moved, so the truth and gravity of
  a view are those of the rotated camera.
* ``robot`` (:class:`RobotMotion`) -- the arm reaches the view (IK, position servos, physics,
  :mod:`rotenv.robot_motion`); the *achieved* pose is the motion, and ``CameraMotion.info`` reports how the
  move went.

With ``control="joints"`` the action is the 7 arm joint positions and the camera follows by forward
kinematics (kinematically in ``camera`` mode, through the servos in ``robot`` mode).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from rotenv.camera import R_MJ_CV, Intrinsics, rot_from_action
from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.sim import robot
from rotenv.sim.render import Frame, RenderConfig, SceneRenderer
from rotenv.sim.scene import Scene
from rotenv.views import CameraRotator

CONTROLS = ("camera", "joints")


@dataclass(frozen=True)
class CameraMotion:
    """The camera of the current view, absolute and relative to the episode's reference view.

    Attributes:
        R_world_cam, p_world_cam: (3, 3), (3,) metres, OpenCV camera axes and optical centre in the world.
        R_cur_ref, t_cur_ref: (3, 3), (3,) metres, reference -> current camera coordinates,
            ``x_cur = R_cur_ref @ x_ref + t_cur_ref`` (the study's ``R_a``; ``t = 0`` for a pure rotation).
        info: extra ``info`` keys of the protocol for this view (robot mode: how the move went).
    """

    R_world_cam: np.ndarray
    p_world_cam: np.ndarray
    R_cur_ref: np.ndarray
    t_cur_ref: np.ndarray
    info: Mapping[str, Any] = field(default_factory=dict)


class RotationProtocol(Protocol):
    name: str
    intrinsics: Intrinsics

    def reset(self, scene: Scene, arm_qpos: np.ndarray | None = None) -> CameraMotion: ...

    def apply(self, action: np.ndarray) -> CameraMotion: ...

    def observe(self) -> tuple[Frame, np.ndarray | None]: ...

    def close(self) -> None: ...


def camera_pose(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """(R_world_cam (3, 3) in OpenCV axes, p_world_cam (3,) m) of the scene's wrist camera, as simulated now."""
    d, c = scene.data, scene.camera_id
    return d.cam_xmat[c].reshape(3, 3) @ R_MJ_CV, d.cam_xpos[c].copy()


def _check_control(control: str) -> str:
    if control not in CONTROLS:
        raise UnknownNameError("control", control, CONTROLS)
    return control


class _CameraMover:
    """Moves the simulated wrist camera for an action (camera rotation or arm joints, kinematically) and
    measures the motion against the reference pose saved at :meth:`reset`."""

    def __init__(self, control: str) -> None:
        self.control = _check_control(control)
        self.scene: Scene | None = None
        self.rotator: CameraRotator | None = None

    def reset(self, scene: Scene, arm_qpos: np.ndarray | None) -> None:
        self.scene = scene
        self.rotator = CameraRotator(scene.model, scene.camera_id)
        self.rotator.reset(scene.data)
        if arm_qpos is not None:  # the reference view from another arm pose (e.g. a trajectory's first frame)
            robot.set_arm_qpos(scene.model, scene.data, arm_qpos)
        self.mark_reference()

    def mark_reference(self) -> None:
        """The camera pose as simulated now becomes the reference view's."""
        self.R_world_cam_ref, self.p_world_cam_ref = camera_pose(self.scene)

    def move(self, action: np.ndarray) -> None:
        sc = self.scene
        if self.control == "joints":  # kinematic: the arm is put at the joints, the camera follows by FK
            robot.set_arm_qpos(sc.model, sc.data, action)
        else:
            self.rotator.set_rotation(sc.data, rot_from_action(action))

    def reference_motion(self) -> CameraMotion:
        """The reference view's motion: exactly the identity."""
        return CameraMotion(self.R_world_cam_ref.copy(), self.p_world_cam_ref.copy(), np.eye(3), np.zeros(3))

    def motion(self, info: Mapping[str, Any] | None = None) -> CameraMotion:
        R_wc, p_wc = camera_pose(self.scene)
        return CameraMotion(R_wc, p_wc, R_wc.T @ self.R_world_cam_ref, R_wc.T @ (self.p_world_cam_ref - p_wc),
                            dict(info or {}))


def _wrist_intrinsics(scene: Scene, render: RenderConfig) -> Intrinsics:
    return Intrinsics.from_fovy(float(scene.model.cam_fovy[scene.camera_id]), render.width, render.height)


class CameraReRender:
    """``camera``: rotate the wrist camera about its optical centre and re-render (the headlight is off, so
    views are a pure rotation of one another)."""

    name = "camera"

    def __init__(self, render: RenderConfig, control: str = "camera") -> None:
        self.render = render
        self.mover = _CameraMover(control)
        self.renderer: SceneRenderer | None = None
        self.intrinsics: Intrinsics | None = None

    @property
    def rotator(self) -> CameraRotator:
        return self.mover.rotator

    def reset(self, scene: Scene, arm_qpos: np.ndarray | None = None) -> CameraMotion:
        self.close()
        self.renderer = SceneRenderer(scene.model, self.render, scene.geom_instance)
        self.mover.reset(scene, arm_qpos)
        self.intrinsics = _wrist_intrinsics(scene, self.render)
        return self.mover.reference_motion()

    def apply(self, action: np.ndarray) -> CameraMotion:
        self.mover.move(action)
        return self.mover.motion()

    def observe(self) -> tuple[Frame, None]:
        sc = self.mover.scene
        return self.renderer.render(sc.data, sc.camera_id), None

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None


class HomographyCrop:
    """``homography``: the study's constant-FOV crops of one wide-FOV reference render. Options are the
    env's ``homography_kwargs`` (:data:`rotenv.homography.HOMOGRAPHY_KWARGS`); the observation's intrinsics
    are the target crop's."""

    name = "homography"

    def __init__(self, render: RenderConfig, control: str = "camera", **homography_kwargs) -> None:
        from rotenv.homography import config_from_kwargs

        if control != "camera":
            raise InvalidConfigError("rotation_mode='homography' synthesises rotations of one reference image; "
                                     f"it needs control='camera', got control={control!r}")
        self.render = render
        #: validated source / target intrinsics; the target is the observation's
        self.homography_config = config_from_kwargs(homography_kwargs, render.width, render.height)
        self.intrinsics = self.homography_config.target
        self.mover = _CameraMover(control)
        self.source = None
        self._target_renderer: SceneRenderer | None = None
        self._R_cur_ref = np.eye(3)

    @property
    def rotator(self) -> CameraRotator:
        return self.mover.rotator

    def reset(self, scene: Scene, arm_qpos: np.ndarray | None = None) -> CameraMotion:
        from rotenv.homography import HomographySource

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
        (:mod:`rotenv.protocol_check`); made on first use, kept until the next reset."""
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


class RobotMotion:
    """``robot``: the arm moves the camera (damped-least-squares IK on the camera site, position servos,
    physics), rendered as in ``camera`` mode. Every step starts from the reference arm state, so steps do not
    depend on their order. Options: :class:`rotenv.robot_motion.RobotMotionConfig`. ``CameraMotion.info``:
    ``robot_ok``, ``robot_warning``, ``camera_rotation_error_deg`` (achieved vs requested), ``ik_converged``,
    ``at_joint_limit``, ``arm_settle_time_s``."""

    name = "robot"

    def __init__(self, config=None, render: RenderConfig | None = None, control: str = "camera") -> None:
        from rotenv.robot_motion import RobotMotionConfig

        self.robot_config = RobotMotionConfig() if config is None else config
        self._camera = CameraReRender(render or RenderConfig(), control)
        self.driver = None

    rotator = property(lambda self: self._camera.rotator)
    renderer = property(lambda self: self._camera.renderer)
    intrinsics = property(lambda self: self._camera.intrinsics)

    def reset(self, scene: Scene, arm_qpos: np.ndarray | None = None) -> CameraMotion:
        from rotenv.robot_motion import ArmDriver

        self._camera.reset(scene, arm_qpos)
        # Built at the reference arm pose: the driver puts the arm there and saves that state, which every
        # step's driver.reset() returns to; that state is the episode's reference view.
        self.driver = ArmDriver(scene.model, scene.data, scene.arm_qpos if arm_qpos is None else arm_qpos,
                                self.robot_config)
        mover = self._camera.mover
        mover.mark_reference()
        return mover.reference_motion()

    def apply(self, action: np.ndarray) -> CameraMotion:
        self.driver.reset()
        res = (self.driver.move_to_joints(action) if self._camera.mover.control == "joints"
               else self.driver.move_to_camera_rotation(rot_from_action(action)))
        return self._camera.mover.motion({
            "robot_ok": bool(res.ok), "robot_warning": res.warning,
            "camera_rotation_error_deg": float(res.rotation_error_deg), "ik_converged": bool(res.ik_converged),
            "at_joint_limit": bool(res.at_joint_limit), "arm_settle_time_s": float(res.settle_time_s)})

    def observe(self) -> tuple[Frame, None]:
        return self._camera.observe()

    def close(self) -> None:
        self._camera.close()


__all__ = ["CONTROLS", "CameraMotion", "CameraReRender", "HomographyCrop", "RobotMotion", "RotationProtocol",
           "camera_pose"]
