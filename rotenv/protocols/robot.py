"""``rotation_mode="robot"``: the arm moves the camera (IK, position servos, physics; :mod:`rotenv.protocols.arm`)."""
from __future__ import annotations

import numpy as np

from rotenv.camera import rot_from_action
from rotenv.protocols.arm import ArmDriver, RobotMotionConfig
from rotenv.protocols.base import CameraMotion
from rotenv.protocols.camera import CameraReRender
from rotenv.sim.render import Frame, RenderConfig
from rotenv.sim.scene import Scene


class RobotMotion:
    """``robot``: the arm moves the camera (damped-least-squares IK on the camera site, position servos,
    physics), rendered as in ``camera`` mode. Every step starts from the reference arm state, so steps do not
    depend on their order. Options: :class:`rotenv.protocols.arm.RobotMotionConfig`. ``CameraMotion.info``:
    ``robot_ok``, ``robot_warning``, ``camera_rotation_error_deg`` (achieved vs requested), ``ik_converged``,
    ``at_joint_limit``, ``arm_settle_time_s``."""

    name = "robot"
    summary = 'the arm reaches the view (IK, servos, physics); metrics use the achieved pose'
    subject = "scene"
    options = RobotMotionConfig

    def __init__(self, render: RenderConfig, control: str = "camera", **options) -> None:
        self.robot_config = RobotMotionConfig(**options)
        self._camera = CameraReRender(render, control)
        self.driver = None

    rotator = property(lambda self: self._camera.rotator)
    renderer = property(lambda self: self._camera.renderer)
    intrinsics = property(lambda self: self._camera.intrinsics)

    def reset(self, scene: Scene, arm_qpos: np.ndarray | None = None) -> CameraMotion:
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


__all__ = ["RobotMotion"]
