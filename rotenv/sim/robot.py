"""The Franka Panda with its wrist D435: model loading, camera forward kinematics and camera IK.

Frames: ``world`` is the MuJoCo world (robot base ``panda_link0`` at its origin, z up). The camera pose is
returned in rotenv's OpenCV camera convention (x right, y down, z forward; see :mod:`rotenv.camera`):
``R_world_cam_cv = R_world_cam_mj @ diag(1, -1, -1)``. The site ``CAMERA_SITE`` carries exactly the MuJoCo
camera frame of ``CAMERA_NAME`` (looks along its -z, y up), so ``mj_jacSite`` on it is the camera Jacobian.

The MJCF lives in ``robots/panda/panda.xml`` (shipped in the wheel as ``rotenv.robots``); its meshes
are the franka_description STL files that gymnasium-robotics ships, found at run time without importing
gymnasium-robotics.
"""
from __future__ import annotations

import importlib.resources
import importlib.util
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from rotenv.errors import ModelError, RotenvInputError
from rotenv import so3
from rotenv.camera import R_MJ_CV

#: Arm joint names in chain order (franka_description naming).
ARM_JOINTS: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Position servos of the arm joints, same order as :data:`ARM_JOINTS`.
ARM_ACTUATORS: tuple[str, ...] = tuple(f"panda_servo{i}" for i in range(1, 8))
#: Every body of the robot (all carry ``gravcomp="1"`` in the MJCF).
ROBOT_BODIES: tuple[str, ...] = tuple(f"panda_link{i}" for i in range(8)) + (
    "panda_hand", "panda_leftfinger", "panda_rightfinger")
#: The wrist colour camera and the site at exactly its frame.
CAMERA_NAME = "wrist_d435"
CAMERA_SITE = "wrist_d435_site"
#: Flange (franka_description ``panda_link8``) and tool-centre-point sites.
FLANGE_SITE = "panda_flange"
TCP_SITE = "panda_tcp"

#: franka_ros "ready" pose (rad).
READY_QPOS = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
READY_QPOS.setflags(write=False)

#: Joint limits (rad), rows in :data:`ARM_JOINTS` order, columns (lower, upper); franka_description.
JOINT_LIMITS_RAD = np.array([
    [-2.8973, 2.8973],
    [-1.7628, 1.7628],
    [-2.8973, 2.8973],
    [-3.0718, -0.0698],
    [-2.8973, 2.8973],
    [-0.0175, 3.7525],
    [-2.8973, 2.8973],
])
JOINT_LIMITS_RAD.setflags(write=False)

#: Reference ("reach") view for a table whose top is at the robot base's height (z = 0): the camera looks
#: at REACH_LOOK_AT_WORLD from REACH_DISTANCE_M away, REACH_DEPRESSION_DEG below the horizontal, image top
#: towards +x. The brief's (0.55, 0, 0) look-at point at 0.5-0.6 m and 55-60 deg puts the camera only
#: 0.2-0.3 m in front of the base, where the Panda must fold its elbow to the joint-4 limit (margins of
#: 0-0.1 rad, and 20-30 deg camera rotations then hit limits); 0.1 m further out the arm has room.
REACH_LOOK_AT_WORLD = np.array([0.65, 0.0, 0.0])
REACH_DISTANCE_M = 0.55
REACH_DEPRESSION_DEG = 60.0
REACH_IMAGE_UP_HINT_WORLD = np.array([1.0, 0.0, 0.0])
#: = REACH_LOOK_AT_WORLD + REACH_DISTANCE_M * (-cos 60 deg, 0, sin 60 deg)
REACH_CAMERA_POSITION = REACH_LOOK_AT_WORLD + REACH_DISTANCE_M * np.array(
    [-np.cos(np.radians(REACH_DEPRESSION_DEG)), 0.0, np.sin(np.radians(REACH_DEPRESSION_DEG))])
#: Arm joints (rad) of that view, from look_at_ik (tests re-derive it).
REACH_QPOS = np.array([-0.02326157, -0.93865215, -0.08151917, -2.85083065, -0.03276613, 2.43575418, 0.71559578])
for _a in (REACH_LOOK_AT_WORLD, REACH_IMAGE_UP_HINT_WORLD, REACH_CAMERA_POSITION, REACH_QPOS):
    _a.setflags(write=False)

#: Placeholder for the mesh folder in panda.xml's ``<compiler meshdir=...>``.
MESH_DIR_PLACEHOLDER = "@FRANKA_MESH_DIR@"

_MESH_SUBDIR = ("envs", "assets", "kitchen_franka", "franka_assets", "meshes")
_PIP_HINT = "pip install gymnasium-robotics"


def franka_mesh_dir() -> Path:
    """The franka_description STL folder shipped by gymnasium-robotics (holds ``visual/`` and ``collision/``).

    Found with ``importlib.util.find_spec`` so gymnasium-robotics is never imported (its import pulls in
    every robotics env). Raises ``ModuleNotFoundError`` naming the pip command when it is not installed.
    """
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(
            "The Panda meshes come from the gymnasium-robotics package, which is not installed; "
            f"run `{_PIP_HINT}`.")
    for location in spec.submodule_search_locations:
        mesh_dir = Path(location).joinpath(*_MESH_SUBDIR)
        if (mesh_dir / "visual" / "link0.stl").is_file():
            return mesh_dir
    raise FileNotFoundError(
        f"gymnasium-robotics is installed at {list(spec.submodule_search_locations)} but has no "
        f"{'/'.join(_MESH_SUBDIR)}/visual/link0.stl; reinstall it with `{_PIP_HINT}`.")


def panda_xml_path() -> Path:
    """Path of ``panda.xml``: the wheel's ``rotenv.robots`` package data, else the source tree's ``robots/``."""
    for package in ("rotenv.robots", "rotenv.sim.assets.robots"):  # the second: older wheel layout
        try:
            candidate = Path(str(importlib.resources.files(package) / "panda" / "panda.xml"))
        except ModuleNotFoundError:
            continue
        if candidate.is_file():
            return candidate
    candidate = Path(__file__).resolve().parents[2] / "robots" / "panda" / "panda.xml"
    if candidate.is_file():
        return candidate
    raise FileNotFoundError(f"panda.xml not found in the rotenv.robots package data nor at {candidate}")


def panda_spec() -> mujoco.MjSpec:
    """A fresh ``MjSpec`` of the Panda with the wrist camera, mesh folder filled in, not compiled.

    Add scene bodies to ``spec.worldbody`` and call ``spec.compile()``. The spec keeps panda.xml's
    ``<option integrator="implicitfast">`` (the servos rely on it).
    """
    text = panda_xml_path().read_text()
    if MESH_DIR_PLACEHOLDER not in text:
        raise RotenvInputError(f"{panda_xml_path()} lacks the meshdir placeholder {MESH_DIR_PLACEHOLDER!r}")
    # str.replace on the text (not spec.meshdir) so the returned spec's to_xml() is self-contained.
    return mujoco.MjSpec.from_string(text.replace(MESH_DIR_PLACEHOLDER, franka_mesh_dir().as_posix()))


@dataclass(frozen=True)
class ArmIndices:
    """Addresses of the arm in a compiled model: ``qpos`` (7,), ``dof`` (7,), ``actuator`` (7,) int arrays."""

    qpos: np.ndarray
    dof: np.ndarray
    actuator: np.ndarray
    camera_id: int
    site_id: int


def arm_indices(model: mujoco.MjModel) -> ArmIndices:
    """Look up the arm's joint, actuator, camera and site addresses by name."""
    joint_ids = [model.joint(name).id for name in ARM_JOINTS]
    return ArmIndices(
        qpos=np.array([model.jnt_qposadr[j] for j in joint_ids]),
        dof=np.array([model.jnt_dofadr[j] for j in joint_ids]),
        actuator=np.array([model.actuator(name).id for name in ARM_ACTUATORS]),
        camera_id=model.camera(CAMERA_NAME).id,
        site_id=model.site(CAMERA_SITE).id,
    )


def set_arm_qpos(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, *, hold: bool = True) -> None:
    """Write arm joint positions (7,) rad into ``data.qpos`` (zero their velocities) and, with ``hold``,
    the servo targets into ``data.ctrl``; then run ``mj_forward``."""
    idx = arm_indices(model)
    q = np.asarray(q, dtype=np.float64).reshape(7)
    data.qpos[idx.qpos] = q
    data.qvel[idx.dof] = 0.0
    if hold:
        data.ctrl[idx.actuator] = q
    mujoco.mj_forward(model, data)


def camera_pose_world(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """Wrist camera pose from ``data.cam_xmat``/``cam_xpos`` (``data`` must be forwarded).

    Returns ``(R_world_cam_cv (3, 3), p_world_cam (3,) m)``: OpenCV camera axes in world coordinates and
    the optical centre in the world frame.
    """
    cam_id = model.camera(CAMERA_NAME).id
    R_world_cam_mj = data.cam_xmat[cam_id].reshape(3, 3)
    return R_world_cam_mj @ R_MJ_CV, data.cam_xpos[cam_id].copy()


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve_camera_ik`.

    ``qpos`` (7,) rad arm joints; ``pos_err_m`` / ``rot_err_deg`` the residual of the achieved camera pose
    against the target (Euclidean, geodesic); ``iterations`` Jacobian updates taken; ``converged`` both
    residuals under tolerance; ``at_limit`` some joint ended on its limit.
    """

    qpos: np.ndarray
    pos_err_m: float
    rot_err_deg: float
    iterations: int
    converged: bool
    at_limit: bool


def _scratch_copy(model: mujoco.MjModel, data: mujoco.MjData) -> mujoco.MjData:
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = data.qpos
    scratch.mocap_pos[:] = data.mocap_pos
    scratch.mocap_quat[:] = data.mocap_quat
    return scratch


def solve_camera_ik(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    R_world_cam_cv_target: np.ndarray,
    p_world_cam_target: np.ndarray,
    q_init: np.ndarray | None = None,
    *,
    max_iterations: int = 200,
    pos_tol_m: float = 1e-6,
    rot_tol_rad: float = 1e-6,
    damping: float = 1e-3,
    max_step_rad: float = 0.3,
    centring_gain: float = 0.0,
    centring_iterations: int = 0,
) -> IKResult:
    """Damped-least-squares IK placing the wrist camera at a pose.

    Args:
        R_world_cam_cv_target: (3, 3) target OpenCV camera axes in world coordinates.
        p_world_cam_target: (3,) m target optical centre in the world frame.
        q_init: (7,) rad start; defaults to the arm joints in ``data.qpos``.
        damping: Levenberg-Marquardt damping lambda of ``dq = J^T (J J^T + lambda^2 I)^-1 e``; errors are
            metres and radians with unit weight, so 1 mm of position counts as 1 mrad of rotation.
        max_step_rad: largest joint step per iteration (infinity norm), for robustness far from the goal.
        centring_gain: gain of a null-space step down the gradient of ``sum(u**8) / 8``,
            ``u = (q - mid) / half_range``, which pushes the redundant (elbow) motion away from the joint
            limits without moving the camera; 0 gives plain DLS (least joint motion, what the rotation
            protocol wants).
        centring_iterations: keep iterating (task error still corrected) at least this many times so the
            null-space centring can act after the task has converged; used for reference poses.

    Joints are clamped to :data:`JOINT_LIMITS_RAD` every step; a clamped joint whose step points out of its
    range is dropped from the Jacobian for that step so the others take up the motion. ``data`` is not
    modified (the solve runs on a scratch ``MjData`` seeded with ``data.qpos``).
    """
    idx = arm_indices(model)
    R_target_mj = np.asarray(R_world_cam_cv_target, dtype=np.float64).reshape(3, 3) @ R_MJ_CV
    p_target = np.asarray(p_world_cam_target, dtype=np.float64).reshape(3)
    lower, upper = JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1]
    q = np.array(data.qpos[idx.qpos] if q_init is None else q_init, dtype=np.float64).reshape(7)
    q = np.clip(q, lower, upper)

    scratch = _scratch_copy(model, data)
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    eye6 = np.eye(6)

    def error_at(q_arm: np.ndarray) -> np.ndarray:
        scratch.qpos[idx.qpos] = q_arm
        mujoco.mj_kinematics(model, scratch)
        R_cur = scratch.site_xmat[idx.site_id].reshape(3, 3)
        return np.concatenate([p_target - scratch.site_xpos[idx.site_id],
                               so3.rotation_vector_between(R_target_mj, R_cur)])

    mid, half = JOINT_LIMITS_RAD.mean(axis=1), 0.5 * np.diff(JOINT_LIMITS_RAD, axis=1)[:, 0]
    err = error_at(q)
    iterations = 0
    while iterations < max_iterations:
        task_done = np.linalg.norm(err[:3]) < pos_tol_m and np.linalg.norm(err[3:]) < rot_tol_rad
        if task_done and iterations >= centring_iterations:
            break
        mujoco.mj_comPos(model, scratch)  # cdof for the Jacobian
        mujoco.mj_jacSite(model, scratch, jacp, jacr, idx.site_id)
        J = np.vstack([jacp[:, idx.dof], jacr[:, idx.dof]])
        free = np.ones(7, dtype=bool)
        for _ in range(2):  # second pass without the joints that the first pass pushed past a limit
            Jf = J * free
            J_pinv = Jf.T @ np.linalg.inv(Jf @ Jf.T + damping**2 * eye6)
            dq = J_pinv @ err
            if centring_gain > 0.0:
                grad = ((q - mid) / half) ** 7 / half
                dq -= centring_gain * ((np.eye(7) - J_pinv @ Jf) @ (grad * free))
            blocked = ((q <= lower) & (dq < 0)) | ((q >= upper) & (dq > 0))
            if not np.any(blocked & free):
                break
            free &= ~blocked
        step = np.max(np.abs(dq))
        if step > max_step_rad:
            dq *= max_step_rad / step
        q = np.clip(q + dq, lower, upper)
        err = error_at(q)
        iterations += 1

    pos_err = float(np.linalg.norm(err[:3]))
    rot_err = float(np.linalg.norm(err[3:]))
    return IKResult(
        qpos=q,
        pos_err_m=pos_err,
        rot_err_deg=float(np.degrees(rot_err)),
        iterations=iterations,
        converged=bool(pos_err < pos_tol_m and rot_err < rot_tol_rad),
        at_limit=bool(np.any((q <= lower) | (q >= upper))),
    )


def look_at_rotation(p_world_cam: np.ndarray, target_world: np.ndarray,
                     image_up_world_hint: np.ndarray) -> np.ndarray:
    """``R_world_cam_cv`` (3, 3) of a camera at ``p_world_cam`` whose optical axis (OpenCV +z) points at
    ``target_world`` and whose image up (-y) is the hint projected perpendicular to the optical axis."""
    z = np.asarray(target_world, dtype=np.float64) - np.asarray(p_world_cam, dtype=np.float64)
    if np.linalg.norm(z) < 1e-9:
        raise RotenvInputError(f"camera position {p_world_cam} and look-at target {target_world} coincide")
    z /= np.linalg.norm(z)
    up = np.asarray(image_up_world_hint, dtype=np.float64).reshape(3)
    up = up - (up @ z) * z
    if np.linalg.norm(up) < 1e-6:
        raise RotenvInputError(f"image up hint {image_up_world_hint} is parallel to the optical axis {z}")
    y = -up / np.linalg.norm(up)
    return np.column_stack([np.cross(y, z), y, z])


def _normalised_margin(q: np.ndarray) -> float:
    """Smallest distance of any joint to a limit, as a fraction of that joint's half range."""
    lower, upper = JOINT_LIMITS_RAD[:, 0], JOINT_LIMITS_RAD[:, 1]
    return float(np.min(np.minimum(q - lower, upper - q) / (0.5 * (upper - lower))))


# Fixed (seeded, hence reproducible) multi-start seeds inside the middle 70 % of every joint range.
_SEEDS = JOINT_LIMITS_RAD[:, 0] + np.diff(JOINT_LIMITS_RAD, axis=1)[:, 0] * np.random.default_rng(0).uniform(
    0.15, 0.85, size=(8, 7))
_SEEDS.setflags(write=False)


def look_at_ik(model: mujoco.MjModel, data: mujoco.MjData, p_world_cam: np.ndarray,
               target_world: np.ndarray, image_up_world_hint: np.ndarray,
               q_init: np.ndarray | None = None, *, min_margin: float = 0.05, multi_start: bool = True,
               centring_iterations: int = 150, **ik_kwargs) -> IKResult:
    """:func:`solve_camera_ik` for the :func:`look_at_rotation` pose, for reference views.

    Plain DLS from ``q_init`` (default ``READY_QPOS``) first: if that converges with every joint at least
    ``min_margin`` of its half range away from its limits, it is the answer (the solution nearest the start,
    e.g. the elbow-up, j1 ~ 0 posture from READY). Otherwise, with ``multi_start``, it also starts from
    ``REACH_QPOS`` and 8 fixed seeds, moves every converged solution along the arm's self-motion away from
    the limits (null-space centring) and keeps the one with the largest normalised joint margin.
    Deterministic. ``iterations`` counts every Jacobian update spent. Collisions are not considered.
    """
    R = look_at_rotation(p_world_cam, target_world, image_up_world_hint)
    q_first = READY_QPOS if q_init is None else np.asarray(q_init, dtype=np.float64)
    first = solve_camera_ik(model, data, R, p_world_cam, q_first, **ik_kwargs)
    spent = first.iterations
    if (first.converged and _normalised_margin(first.qpos) >= min_margin) or not multi_start:
        return first
    best, best_key = first, (first.converged, not first.at_limit, _normalised_margin(first.qpos))
    for q0 in (first.qpos, REACH_QPOS, *_SEEDS):
        result = solve_camera_ik(model, data, R, p_world_cam, q0, **ik_kwargs)
        spent += result.iterations
        if result.converged and centring_iterations > 0:
            centred = solve_camera_ik(model, data, R, p_world_cam, result.qpos, centring_gain=0.02,
                                      centring_iterations=centring_iterations,
                                      max_iterations=centring_iterations + 50, **ik_kwargs)
            spent += centred.iterations
            if centred.converged:
                result = centred
        key = (result.converged, not result.at_limit, _normalised_margin(result.qpos))
        if key > best_key:
            best, best_key = result, key
    return replace(best, iterations=spent)


class IKNotConvergedError(ModelError):
    """The camera pose asked of the arm is out of its reach (the message gives the residuals)."""


def look_at_qpos(model: mujoco.MjModel, data: mujoco.MjData, p_world_cam: np.ndarray,
                 target_world: np.ndarray, image_up_world_hint: np.ndarray,
                 q_init: np.ndarray | None = None) -> np.ndarray:
    """Arm joints (7,) rad putting the optical centre at ``p_world_cam`` (m, world) looking at
    ``target_world`` with image up as close as possible to ``image_up_world_hint``.

    Raises :class:`IKNotConvergedError` if the arm cannot reach that pose.
    """
    result = look_at_ik(model, data, p_world_cam, target_world, image_up_world_hint, q_init)
    if not result.converged:
        raise IKNotConvergedError(
            f"camera at {np.round(p_world_cam, 4).tolist()} looking at {np.round(target_world, 4).tolist()} "
            f"is out of reach: residual {result.pos_err_m * 1e3:.3f} mm, {result.rot_err_deg:.3f} deg "
            f"after {result.iterations} iterations (at_limit={result.at_limit})")
    return result.qpos


def reach_camera_pose(look_at_world: np.ndarray = REACH_LOOK_AT_WORLD, distance_m: float = REACH_DISTANCE_M,
                      depression_deg: float = REACH_DEPRESSION_DEG) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera placement for a reference ("reach") view of a table in front of the robot (+x).

    The camera sits ``distance_m`` from ``look_at_world`` on the robot's side (-x), looking at it
    ``depression_deg`` below the horizontal, image top towards +x (the table's far side). Returns
    ``(p_world_cam, target_world, image_up_world_hint)`` for :func:`look_at_qpos`.
    """
    target = np.asarray(look_at_world, dtype=np.float64).reshape(3)
    a = np.radians(depression_deg)
    p_cam = target + distance_m * np.array([-np.cos(a), 0.0, np.sin(a)])
    return p_cam, target, REACH_IMAGE_UP_HINT_WORLD.copy()
