"""Robot motion: move the Panda's arm to a camera pose or a joint target with its servos and physics.

This is the ``rotation_mode="robot"`` protocol of docs/protocol.md and the ``control="joints"`` path of
section 3. A requested camera rotation ``Rot(a)`` (the camera's new axes in its reference axes, see
:mod:`rotenv.camera`) becomes the camera target ``R_world_cam_cv(0) @ Rot(a)`` with the optical centre held
at the reference ``p_world_cam(0)``; damped-least-squares IK on the camera site
(:func:`rotenv.sim.robot.solve_camera_ik`, started from the current joints) turns it into joint targets;
those are written to the position servos (``data.ctrl``) and physics is stepped (``mj_step``) until the arm
has settled. The camera pose that is *achieved* after settling (forward kinematics,
:func:`rotenv.sim.robot.camera_pose_world`) differs slightly from the target: the servos have finite
gains and stop within a velocity / position tolerance (gravity compensation is on, so there is no
steady-state sag). That achieved pose, rotation and residual translation, is what the metrics must
compensate; :class:`MotionResult` carries both and the relative pose ``T_a0`` the metrics need.

Unreachable or joint-limited targets are not errors: the arm goes to the closest pose IK finds and the
result says so (``ik_converged``, ``at_joint_limit``, ``warning``). Only malformed input (wrong shape, NaN,
not a rotation) raises :class:`rotenv.errors.InvalidActionError`.

The objects on the table are free bodies simulated alongside the arm. The arm's geoms do not collide and
the objects are at rest after :func:`rotenv.sim.scene.build_scene`, so they should not move; the largest
object displacement during a move is measured (``object_drift_m``) and a warning raised above
``RobotMotionConfig.object_drift_tol_m``. :meth:`ArmDriver.reset` restores the whole integration state
saved at construction (arm joints, servo targets, objects, solver warm start, time), so the same sequence
of moves after a reset gives bit-identical results.

Measured on the tabletop scene (seeds 0-4, 2 ms timestep, defaults): +-10/20/30 deg roll, pitch or yaw
settle in 0.37-0.48 s of simulated time (186-242 physics steps of ~60 us each) with the optical centre 0.016-0.027 mm from the reference and the rotation 0.002-0.003 deg
from the request; objects creep by 1-2 um. The residual scales with the settle tolerances: 10x looser
(1e-2 rad/s, 1e-3 rad) gives 0.16 mm / 0.027 deg in 0.29 s, 10x tighter 0.002 mm / 0.0003 deg in 0.54 s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from rotenv import so3
from rotenv.errors import InvalidActionError, InvalidConfigError, RotenvInputError
from rotenv.config import as_finite_vector
from rotenv.sim import robot as rb

_LIMIT_EPS_RAD = 1e-9


@dataclass(frozen=True)
class RobotMotionConfig:
    """How the arm is moved and when a move counts as finished (SI units).

    Attributes:
        step_physics: True steps MuJoCo with the servos (the physical protocol); False writes the joint
            targets straight into ``qpos`` (kinematic, no servo lag; useful as an idealised reference).
        max_settle_time_s: simulated time after which a move stops even if the arm has not settled.
        joint_vel_tol_rad_s: settled when every arm joint is slower than this ...
        joint_pos_tol_rad: ... and within this of its servo target.
        ik_max_iterations, ik_pos_tol_m, ik_rot_tol_rad, ik_damping, ik_max_step_rad: passed to
            :func:`rotenv.sim.robot.solve_camera_ik`.
        object_drift_tol_m: a move that displaces any free body (object) by more than this is reported.
    """

    step_physics: bool = True
    max_settle_time_s: float = 3.0
    joint_vel_tol_rad_s: float = 1e-3
    joint_pos_tol_rad: float = 1e-4
    ik_max_iterations: int = 200
    ik_pos_tol_m: float = 1e-6
    ik_rot_tol_rad: float = 1e-6
    ik_damping: float = 1e-3
    ik_max_step_rad: float = 0.3
    object_drift_tol_m: float = 1e-4

    def __post_init__(self) -> None:
        positive = ("max_settle_time_s", "joint_vel_tol_rad_s", "joint_pos_tol_rad", "ik_pos_tol_m",
                    "ik_rot_tol_rad", "ik_max_step_rad", "object_drift_tol_m")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidConfigError(f"RobotMotionConfig.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.ik_damping, (int, float)) and math.isfinite(self.ik_damping)
                and self.ik_damping >= 0):
            raise InvalidConfigError(f"RobotMotionConfig.ik_damping must be a finite number >= 0, got "
                                     f"{self.ik_damping!r}")
        if not (isinstance(self.ik_max_iterations, int) and self.ik_max_iterations >= 1):
            raise InvalidConfigError(f"RobotMotionConfig.ik_max_iterations must be an int >= 1, got "
                                     f"{self.ik_max_iterations!r}")
        if not isinstance(self.step_physics, bool):
            raise InvalidConfigError(f"RobotMotionConfig.step_physics must be a bool, got {self.step_physics!r}")


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class MotionResult:
    """Outcome of one arm move. Arrays are read-only float64; frames as in :mod:`rotenv.camera`.

    Attributes:
        R_world_cam_requested, p_world_cam_requested: (3, 3), (3,) m the camera pose asked for: the IK
            target for a camera move, forward kinematics of the requested (unclipped) joints for a joint move.
        R_world_cam_achieved, p_world_cam_achieved: (3, 3), (3,) m the camera pose by forward kinematics
            after the move; this, not the requested pose, is what metrics compensate.
        R_world_cam_ref, p_world_cam_ref: (3, 3), (3,) m the reference camera pose of the driver.
        q_target: (7,) rad joint targets given to the servos (IK solution, or clipped requested joints).
        q_achieved: (7,) rad arm joints after the move.
        ik_converged: IK met its tolerances (True for a joint move, which needs no IK).
        ik_iterations, ik_pos_err_m, ik_rot_err_deg: IK effort and its own residual (0 for a joint move).
        at_joint_limit: some joint target lies on its limit (IK clamped it, or the requested joint was
            clipped); ``limited_joints`` lists those joints, 1-based (``4`` = ``panda_joint4``).
        settled: the arm came to rest (joint speeds and target errors under tolerance) in time.
        settle_time_s, physics_steps: simulated time and ``mj_step`` calls spent (0 when kinematic).
        residual_translation_m: (3,) achieved optical centre minus the reference one, in the reference
            (OpenCV) camera frame.
        rotation_error_deg: geodesic angle between the achieved and the requested camera rotation.
        object_drift_m: largest displacement of any free body (object origin) from the start to the end
            of the move.
        warning: human-readable problems, '' when the move went as asked.
    """

    R_world_cam_requested: np.ndarray
    p_world_cam_requested: np.ndarray
    R_world_cam_achieved: np.ndarray
    p_world_cam_achieved: np.ndarray
    R_world_cam_ref: np.ndarray
    p_world_cam_ref: np.ndarray
    q_target: np.ndarray
    q_achieved: np.ndarray
    ik_converged: bool
    ik_iterations: int
    ik_pos_err_m: float
    ik_rot_err_deg: float
    at_joint_limit: bool
    limited_joints: tuple[int, ...]
    settled: bool
    settle_time_s: float
    physics_steps: int
    residual_translation_m: np.ndarray
    rotation_error_deg: float
    object_drift_m: float
    warning: str = field(default="")

    @property
    def ok(self) -> bool:
        """True when nothing was reported (IK converged, no limit, settled, objects still)."""
        return self.warning == ""

    @property
    def rot_achieved(self) -> np.ndarray:
        """Achieved ``Rot(a)`` (3, 3): the camera's axes after the move in its reference axes."""
        return self.R_world_cam_ref.T @ self.R_world_cam_achieved

    @property
    def R_cur_ref(self) -> np.ndarray:
        """(3, 3) the paper's ``R_a`` of the achieved pose: reference-frame point coords -> current frame."""
        return self.R_world_cam_achieved.T @ self.R_world_cam_ref

    @property
    def t_cur_ref_m(self) -> np.ndarray:
        """(3,) m translation of ``T_a0``: ``x_a = R_cur_ref @ x_0 + t_cur_ref_m`` for camera-frame points."""
        return self.R_world_cam_achieved.T @ (self.p_world_cam_ref - self.p_world_cam_achieved)


class ArmDriver:
    """Moves the arm of a compiled scene (``model``, ``data``) relative to a reference pose.

    At construction the arm is put kinematically at ``q_ref`` (7,) rad (servo targets too), the reference
    camera pose is read by forward kinematics and the whole integration state of ``data`` (arm, objects,
    solver warm start, time) is saved for :meth:`reset`. ``data`` is then modified in place by every move
    and is left forwarded (``mj_forward``), ready to render.

    Raises ``ValueError`` if the camera and its IK site disagree (e.g. ``model.cam_quat`` was rotated by
    :class:`rotenv.protocols.camera.CameraRotator`): IK would then steer a frame that is not the rendered camera.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, q_ref: np.ndarray,
                 config: RobotMotionConfig | None = None) -> None:
        self.model = model
        self.data = data
        self.config = RobotMotionConfig() if config is None else config
        q_ref = np.asarray(q_ref, dtype=np.float64)
        if q_ref.shape != (7,) or not np.isfinite(q_ref).all():
            raise InvalidActionError(f"reference joints must be 7 finite radians, got shape {q_ref.shape}: "
                                     f"{np.asarray(q_ref).tolist()}")
        self.idx = rb.arm_indices(model)
        self.q_ref = _frozen(q_ref)
        self._lower, self._upper = rb.JOINT_LIMITS_RAD[:, 0], rb.JOINT_LIMITS_RAD[:, 1]
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        self._free_pos_adr = np.array([model.jnt_qposadr[j] + k for j in free for k in range(3)], dtype=np.int64)

        rb.set_arm_qpos(model, data, self.q_ref, hold=True)
        cam, site = self.idx.camera_id, self.idx.site_id
        if not (np.allclose(data.cam_xmat[cam], data.site_xmat[site], atol=1e-9)
                and np.allclose(data.cam_xpos[cam], data.site_xpos[site], atol=1e-9)):
            raise RotenvInputError(f"camera {rb.CAMERA_NAME!r} and its IK site {rb.CAMERA_SITE!r} no longer coincide "
                             "(was model.cam_quat changed, e.g. by CameraRotator?); robot motion needs the "
                             "camera mount of the MJCF")
        R_ref, p_ref = rb.camera_pose_world(model, data)
        self.R_world_cam_ref, self.p_world_cam_ref = _frozen(R_ref), _frozen(p_ref)
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_ref = np.empty(mujoco.mj_stateSize(model, self._spec))
        mujoco.mj_getState(model, data, self._state_ref, self._spec)
        self._scratch = mujoco.MjData(model)

    # -- public API
    def reset(self) -> None:
        """Restore the state saved at construction exactly: arm at ``q_ref`` at rest, servo targets
        ``q_ref``, objects at their settled poses and velocities, solver warm start and time; forwarded."""
        mujoco.mj_setState(self.model, self.data, self._state_ref, self._spec)
        mujoco.mj_forward(self.model, self.data)

    def move_to_camera_rotation(self, rot: np.ndarray) -> MotionResult:
        """Rotate the camera to ``R_world_cam_cv(0) @ rot`` about the reference optical centre.

        ``rot`` (3, 3) is ``Rot(a)`` (:func:`rotenv.camera.rot_from_action`), relative to the reference view
        of this driver (not to the current pose). IK starts from the current joints.
        """
        rot = self._check_rotation(rot)
        R_target = self.R_world_cam_ref @ rot
        p_target = np.array(self.p_world_cam_ref)
        c = self.config
        ik = rb.solve_camera_ik(self.model, self.data, R_target, p_target, self.data.qpos[self.idx.qpos],
                                max_iterations=c.ik_max_iterations, pos_tol_m=c.ik_pos_tol_m,
                                rot_tol_rad=c.ik_rot_tol_rad, damping=c.ik_damping, max_step_rad=c.ik_max_step_rad)
        warnings = []
        if not ik.converged:
            warnings.append(f"IK did not converge: target outside the workspace (pos err "
                            f"{ik.pos_err_m * 1e3:.1f} mm, rot err {ik.rot_err_deg:.2f} deg after "
                            f"{ik.iterations} iterations)")
        return self._drive(ik.qpos, R_target, p_target, warnings, ik_converged=ik.converged,
                           ik_iterations=ik.iterations, ik_pos_err_m=ik.pos_err_m, ik_rot_err_deg=ik.rot_err_deg)

    def move_to_joints(self, q: np.ndarray) -> MotionResult:
        """Drive the arm to joint positions ``q`` (7,) rad, clipped to :data:`rotenv.sim.robot.JOINT_LIMITS_RAD`
        (reported in ``at_joint_limit`` / ``limited_joints`` / ``warning``). The requested camera pose is
        the forward kinematics of the unclipped ``q``, so clipping shows in ``rotation_error_deg``."""
        q = as_finite_vector(q, 7, "joint target", f"{rb.ARM_JOINTS} in radians")
        R_req, p_req = self._fk(q)
        q_target = np.clip(q, self._lower, self._upper)
        warnings = []
        clipped = np.flatnonzero(q_target != q)
        if len(clipped):
            warnings.append("joint target clipped to the limits: " + ", ".join(
                f"joint {j + 1} {q[j]:.4f} -> {q_target[j]:.4f} rad" for j in clipped))
        return self._drive(q_target, R_req, p_req, warnings, ik_converged=True, ik_iterations=0,
                           ik_pos_err_m=0.0, ik_rot_err_deg=0.0)

    # -- internals
    @staticmethod
    def _check_rotation(rot) -> np.ndarray:
        try:
            R = np.asarray(rot, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise InvalidActionError(
                f"camera rotation {rot!r} is not numeric; expected a (3, 3) rotation matrix") from e
        if R.shape != (3, 3):
            raise InvalidActionError(f"camera rotation has shape {R.shape}; expected a (3, 3) rotation matrix Rot(a)")
        if not np.isfinite(R).all():
            raise InvalidActionError(f"camera rotation {R.tolist()} contains NaN or inf")
        if not so3.is_rotation(R):
            raise InvalidActionError(f"camera rotation {np.round(R, 6).tolist()} is not a rotation matrix "
                                     "(orthonormal, det +1); build it with rotenv.camera.rot_from_action")
        return R

    def _fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = self._scratch
        s.qpos[:] = self.data.qpos
        s.qpos[self.idx.qpos] = q
        mujoco.mj_kinematics(self.model, s)
        mujoco.mj_camlight(self.model, s)  # cam_xpos / cam_xmat are not set by mj_kinematics
        return rb.camera_pose_world(self.model, s)

    def _limited(self, q_target: np.ndarray) -> tuple[int, ...]:
        on = (q_target <= self._lower + _LIMIT_EPS_RAD) | (q_target >= self._upper - _LIMIT_EPS_RAD)
        return tuple(int(j) + 1 for j in np.flatnonzero(on))

    def _drive(self, q_target: np.ndarray, R_req: np.ndarray, p_req: np.ndarray, warnings: list[str],
               **ik_fields) -> MotionResult:
        m, d, c, idx = self.model, self.data, self.config, self.idx
        obj0 = d.qpos[self._free_pos_adr].reshape(-1, 3).copy()
        steps = 0
        drift = 0.0
        if c.step_physics:
            d.ctrl[idx.actuator] = q_target
            max_steps = int(round(c.max_settle_time_s / m.opt.timestep))
            settled = self._at_rest(q_target)
            while not settled and steps < max_steps:
                mujoco.mj_step(m, d)
                steps += 1
                settled = self._at_rest(q_target)
            mujoco.mj_forward(m, d)  # mj_step leaves positions-dependent quantities one step behind
            if len(obj0):
                drift = float(np.linalg.norm(d.qpos[self._free_pos_adr].reshape(-1, 3) - obj0, axis=1).max())
        else:
            rb.set_arm_qpos(m, d, q_target, hold=True)
            settled = True

        limited = self._limited(q_target)
        if limited and not any(w.startswith("joint target clipped") for w in warnings):
            warnings.append(", ".join(f"joint {j}" for j in limited)
                            + (" at its limit" if len(limited) == 1 else " at their limits"))
        q_now = d.qpos[idx.qpos].copy()
        if not settled:
            warnings.append(f"servos did not settle within {c.max_settle_time_s:g} s (max joint speed "
                            f"{np.abs(d.qvel[idx.dof]).max():.2g} rad/s, max joint error "
                            f"{np.abs(q_now - q_target).max():.2g} rad)")
        if drift > c.object_drift_tol_m:
            warnings.append(f"objects moved by up to {drift * 1e3:.2f} mm during the arm motion")

        R_ach, p_ach = rb.camera_pose_world(m, d)
        return MotionResult(
            R_world_cam_requested=_frozen(R_req), p_world_cam_requested=_frozen(p_req),
            R_world_cam_achieved=_frozen(R_ach), p_world_cam_achieved=_frozen(p_ach),
            R_world_cam_ref=self.R_world_cam_ref, p_world_cam_ref=self.p_world_cam_ref,
            q_target=_frozen(q_target), q_achieved=_frozen(q_now),
            at_joint_limit=bool(limited), limited_joints=limited, settled=bool(settled),
            settle_time_s=steps * float(m.opt.timestep), physics_steps=steps,
            residual_translation_m=_frozen(self.R_world_cam_ref.T @ (p_ach - self.p_world_cam_ref)),
            rotation_error_deg=so3.relative_angle_deg(R_req, R_ach), object_drift_m=drift,
            warning="; ".join(warnings), **ik_fields)

    def _at_rest(self, q_target: np.ndarray) -> bool:
        d, idx, c = self.data, self.idx, self.config
        return bool(np.abs(d.qvel[idx.dof]).max() < c.joint_vel_tol_rad_s
                    and np.abs(d.qpos[idx.qpos] - q_target).max() < c.joint_pos_tol_rad)
