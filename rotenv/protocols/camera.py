"""``rotation_mode="camera"``: rotate the wrist camera about its optical centre and re-render.

The camera is rotated by writing ``model.cam_quat`` (wxyz, camera-in-body, MuJoCo camera axes). With
``R_world_cam_cv(a) = R_world_cam_cv(0) @ Rot(a)`` and ``R_cv = R_mj @ diag(1,-1,-1)``, the MuJoCo camera
rotates by ``diag(1,-1,-1) Rot(a) diag(1,-1,-1)`` in its own frame, so the new body quaternion is
``q0 * quat(C Rot(a) C)``; at ``a = 0`` this is ``q0`` bit for bit. MuJoCo's headlight is off in rotenv's
scenes, so views are a pure rotation of one another. :class:`CameraMover` is shared by the simulated
protocols: it moves the camera for an action (a rotation, or the arm's joints kinematically) and measures
the motion against the reference pose.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from rotenv.camera import R_MJ_CV, Intrinsics, action_from_rot, rot_from_action
from rotenv.errors import UnknownNameError
from rotenv.protocols.base import CONTROLS, CameraMotion
from rotenv.sim import robot
from rotenv.sim.render import Frame, RenderConfig, SceneRenderer
from rotenv.sim.scene import Scene


class CameraRotator:
    """Rotates one MuJoCo camera about its optical centre; remembers the reference orientation."""

    def __init__(self, model: mujoco.MjModel, camera_id: int) -> None:
        self._model = model
        self._cam = camera_id
        self.quat_ref = model.cam_quat[camera_id].copy()

    def set_rotation(self, data: mujoco.MjData, rot: np.ndarray) -> None:
        """Point the camera at ``R_world_cam_cv(0) @ rot`` (rot = ``Rot(a)``, 3x3) and update kinematics."""
        r_mj = R_MJ_CV @ rot @ R_MJ_CV
        dq = np.empty(4)
        mujoco.mju_mat2Quat(dq, np.ascontiguousarray(r_mj).ravel())
        if np.allclose(rot, np.eye(3), atol=0.0, rtol=0.0):
            dq = np.array([1.0, 0.0, 0.0, 0.0])
        q = np.empty(4)
        mujoco.mju_mulQuat(q, self.quat_ref, dq)
        self._model.cam_quat[self._cam] = q
        mujoco.mj_kinematics(self._model, data)
        mujoco.mj_camlight(self._model, data)

    def reset(self, data: mujoco.MjData) -> None:
        self.set_rotation(data, np.eye(3))


def _check_control(control: str) -> str:
    if control not in CONTROLS:
        raise UnknownNameError("control", control, CONTROLS)
    return control


class CameraMover:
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
        self.R_world_cam_ref, self.p_world_cam_ref = robot.camera_pose_world(self.scene.model, self.scene.data)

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
        R_wc, p_wc = robot.camera_pose_world(self.scene.model, self.scene.data)
        R_ref, p_ref = self.R_world_cam_ref, self.p_world_cam_ref
        return CameraMotion(R_wc, p_wc, R_wc.T @ R_ref, R_wc.T @ (p_ref - p_wc), dict(info or {}),
                            rotation_rad=action_from_rot(R_ref.T @ R_wc).astype(np.float64),
                            translation_m=R_ref.T @ (p_wc - p_ref))


def _wrist_intrinsics(scene: Scene, render: RenderConfig) -> Intrinsics:
    return Intrinsics.from_fovy(float(scene.model.cam_fovy[scene.camera_id]), render.width, render.height)


class CameraReRender:
    """``camera``: rotate the wrist camera about its optical centre and re-render (the headlight is off, so
    views are a pure rotation of one another)."""

    name = "camera"
    summary = 'rotate the wrist camera about its optical centre and re-render'
    subject = "scene"

    def __init__(self, render: RenderConfig, control: str = "camera") -> None:
        self.render = render
        self.mover = CameraMover(control)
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


__all__ = ["CameraMover", "CameraReRender", "CameraRotator"]
