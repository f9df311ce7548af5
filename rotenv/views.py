"""The rotation protocol: rotated views of the wrist camera, and the visibility filter.

``camera`` mode (docs/protocol.md): the wrist camera is rotated about its optical centre by writing
``model.cam_quat`` (wxyz, camera-in-body, MuJoCo camera axes) and the scene is re-rendered. With
``R_world_cam_cv(a) = R_world_cam_cv(0) @ Rot(a)`` and ``R_cv = R_mj @ diag(1,-1,-1)``, the MuJoCo camera
rotates by ``diag(1,-1,-1) Rot(a) diag(1,-1,-1)`` in its own frame, so the new body quaternion is
``q0 * quat(C Rot(a) C)``; at ``a = 0`` this is ``q0`` bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from rotenv.camera import R_MJ_CV
from rotenv.errors import InvalidConfigError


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


@dataclass(frozen=True)
class VisibilityConfig:
    """An object counts in a (reference, rotated) pair only if, in both views, it has at least
    ``min_pixels`` mask pixels and no mask pixel within ``border_px`` of the image border (not truncated).
    Under a pure rotation the two conditions together put the whole object in the field of view the two
    views share."""

    min_pixels: int = 150
    border_px: int = 2

    def __post_init__(self) -> None:
        if self.min_pixels < 1 or self.border_px < 0:
            raise InvalidConfigError(f"visibility needs min_pixels >= 1 and border_px >= 0, got {self}")


def mask_visibility(instance: np.ndarray, n_objects: int, config: VisibilityConfig,
                    valid_px: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """Per object (N,) bool "fully visible in this view" and a reason string ('' when visible).

    ``instance`` (H, W) int32 with ids 1..N for objects. ``valid_px`` (H, W) bool, for synthesised views
    (homography): pixels that have source data; an object touching the rest is outside the shared field of
    view and counts as truncated."""
    counts = np.bincount(instance.ravel(), minlength=n_objects + 1)[1 : n_objects + 1]
    b = config.border_px
    edge = np.zeros_like(instance, dtype=bool)
    edge[: b + 1, :] = edge[-(b + 1) :, :] = True
    edge[:, : b + 1] = edge[:, -(b + 1) :] = True
    if valid_px is not None and not valid_px.all():
        edge |= cv2.dilate((~valid_px).astype(np.uint8), np.ones((2 * b + 3, 2 * b + 3), np.uint8)) > 0
    edge_counts = np.bincount(instance[edge].ravel(), minlength=n_objects + 1)[1 : n_objects + 1]
    ok = np.zeros(n_objects, dtype=bool)
    reasons = []
    for i in range(n_objects):
        if counts[i] < config.min_pixels:
            reasons.append(f"only {counts[i]} mask pixels (< {config.min_pixels})")
        elif edge_counts[i] > 0:
            reasons.append("mask truncated by the image border or outside the shared field of view")
        else:
            ok[i] = True
            reasons.append("")
    return ok, reasons
