"""Rotation protocols: how a view at a requested camera rotation comes about (one plugin family).

Each protocol implements the same calls (dm_control's Task idea), so the env's ``step`` is one fixed sequence:

* ``reset(subject, arm_qpos=None) -> CameraMotion``: take the episode's subject -- a freshly built simulated
  :class:`~rotenv.sim.scene.Scene` for a protocol with ``subject = "scene"``, a recorded
  :class:`~rotenv.io.frames.FrameData` for ``subject = "frame"`` -- put the camera at the episode's reference
  pose (for a scene optionally from another arm pose) and return that (identity) motion;
* ``apply(action) -> CameraMotion``: move to the view of ``action`` and return the achieved camera motion;
* ``observe() -> (Frame, valid_px)``: the current view's RGB, depth and instance ids, and (H, W) bool pixels
  that hold image data (None when every pixel does);

plus ``intrinsics`` (the observation's :class:`~rotenv.camera.Intrinsics`, set by ``reset`` at the latest) and
``close()``. Registered in :data:`rotenv.registry.ROTATION_PROTOCOLS`; factories are called as
``factory(**options, render=RenderConfig, control="camera" | "joints")``; a protocol's ``options`` class
attribute (a frozen dataclass) lists its options.

* ``camera`` (:class:`~rotenv.protocols.camera.CameraReRender`) -- the wrist camera is rotated about its optical
  centre (``model.cam_quat``) and the scene re-rendered.
* ``homography`` (:class:`~rotenv.protocols.homography.HomographyCrop`) -- one wide-FOV reference render; each view
  is the study's constant-FOV crop of it (:mod:`rotenv.protocols.crop`). The camera is still moved, so the truth
  and gravity of a view are those of the rotated camera.
* ``robot`` (:class:`~rotenv.protocols.robot.RobotMotion`) -- the arm reaches the view (IK, position servos,
  physics, :mod:`rotenv.protocols.arm`); the *achieved* pose is the motion, and ``CameraMotion.info`` reports how
  the move went.
* ``frames`` (:class:`~rotenv.protocols.frames.RecordedFrameCrop`) -- the constant-FOV crop of a recorded frame.

With ``control="joints"`` the action is the 7 arm joint positions and the camera follows by forward
kinematics (kinematically in ``camera`` mode, through the servos in ``robot`` mode).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from rotenv.camera import Intrinsics, action_from_rot
from rotenv.sim.render import Frame
from rotenv.sim.scene import Scene

if TYPE_CHECKING:
    from rotenv.io.frames import FrameData

CONTROLS = ("camera", "joints")


@dataclass(frozen=True)
class CameraMotion:
    """The camera of the current view, absolute and relative to the episode's reference view.

    Attributes:
        R_world_cam, p_world_cam: (3, 3), (3,) metres, OpenCV camera axes and optical centre in the world.
        R_cur_ref, t_cur_ref: (3, 3), (3,) metres, reference -> current camera coordinates,
            ``x_cur = R_cur_ref @ x_ref + t_cur_ref`` (the study's ``R_a``; ``t = 0`` for a pure rotation).
        info: extra ``info`` keys of the protocol for this view (robot mode: how the move went).
        rotation_rad: (3,) the achieved (roll, pitch, yaw) relative to the reference view,
            ``action_from_rot(R_world_cam_ref^T R_world_cam)``; default from ``R_cur_ref``.
        translation_m: (3,) metres, the achieved optical-centre displacement in the reference camera frame,
            ``-R_cur_ref^T t_cur_ref``; default from the relative pose.
    """

    R_world_cam: np.ndarray
    p_world_cam: np.ndarray
    R_cur_ref: np.ndarray
    t_cur_ref: np.ndarray
    info: Mapping[str, Any] = field(default_factory=dict)
    rotation_rad: np.ndarray | None = None
    translation_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.rotation_rad is None:
            object.__setattr__(self, "rotation_rad", action_from_rot(np.asarray(self.R_cur_ref).T).astype(np.float64))
        if self.translation_m is None:
            object.__setattr__(self, "translation_m", -np.asarray(self.R_cur_ref).T @ np.asarray(self.t_cur_ref))


class RotationProtocol(Protocol):
    name: str
    #: what ``reset`` takes: "scene" (a simulated Scene) or "frame" (a recorded FrameData)
    subject: str
    intrinsics: Intrinsics

    def reset(self, subject: Scene | FrameData, arm_qpos: np.ndarray | None = None) -> CameraMotion: ...

    def apply(self, action: np.ndarray) -> CameraMotion: ...

    def observe(self) -> tuple[Frame, np.ndarray | None]: ...

    def close(self) -> None: ...


__all__ = ["CONTROLS", "CameraMotion", "RotationProtocol"]
