"""Camera conventions of rotenv, stated once.

Units: metres and radians. Frames:

* Camera frame ``cam`` is OpenCV: x right, y down, z forward (optical axis).
* MuJoCo cameras look along their -z with y up: ``R_world_cam_cv = R_world_cam_mj @ diag(1, -1, -1)``.
* An action ``a = (roll, pitch, yaw)`` rotates the camera about its own optical centre: roll about the
  camera z (optical axis), pitch about x, yaw about y, right-handed, in the camera's own frame:
  ``R_world_cam(a) = R_world_cam(0) @ Rot(a)``. Several axes at once compose as
  ``Rot(a) = Rz(roll) @ Rx(pitch) @ Ry(yaw)`` (scipy ``from_euler("ZXY", [roll, pitch, yaw])``, intrinsic);
  single-axis sweeps do not depend on the order.
* A point's coordinates then map as ``x_a = R_a x_0`` with ``R_a = Rot(a)^T`` (the paper's R_a: reference
  camera frame -> rotated camera frame). Gravity: ``g_a = R_a g_0``. Undo: ``x_0 = R_a^T x_a``.
  With camera translation (robot motion) the full relative pose is ``x_a = R_a x_0 + t_a``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rotenv.errors import RotenvInputError

#: OpenCV camera axes expressed in MuJoCo camera axes (and back: it is its own inverse).
R_MJ_CV = np.diag([1.0, -1.0, -1.0])

#: Order of the action components.
AXES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for a ``width`` x ``height`` image (OpenCV pixel centres at integers)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0 and self.width > 0 and self.height > 0):
            raise RotenvInputError(f"intrinsics need positive fx, fy, width, height; got {self}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) float64 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fovy_deg(self) -> float:
        return float(np.degrees(2.0 * np.arctan(self.height / (2.0 * self.fy))))

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> "Intrinsics":
        """Square pixels, principal point at the image centre, as MuJoCo renders a ``fovy`` camera."""
        f = 0.5 * height / np.tan(np.radians(fovy_deg) / 2.0)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)


def rot_from_action(action_rad: np.ndarray) -> np.ndarray:
    """``Rot(a)`` (3, 3): the camera's new axes in its reference axes, for ``a = (roll, pitch, yaw)`` rad."""
    roll, pitch, yaw = np.asarray(action_rad, dtype=np.float64).reshape(3)
    return Rotation.from_euler("ZXY", [roll, pitch, yaw]).as_matrix()


def R_rot_ref_from_action(action_rad: np.ndarray) -> np.ndarray:
    """The paper's ``R_a`` (3, 3): maps point coordinates from the reference to the rotated camera frame."""
    return rot_from_action(action_rad).T


def action_from_rot(rot: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rot_from_action`: (roll, pitch, yaw) rad from ``Rot(a)``."""
    return Rotation.from_matrix(rot).as_euler("ZXY")


def backproject(depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Point map (H, W, 3) in the camera frame (metres) from planar depth (H, W); 0-depth pixels give 0."""
    h, w = depth_m.shape
    u = np.arange(w, dtype=np.float32)
    v = np.arange(h, dtype=np.float32)
    z = depth_m.astype(np.float32)
    x = (u[None, :] - np.float32(K[0, 2])) / np.float32(K[0, 0]) * z
    y = (v[:, None] - np.float32(K[1, 2])) / np.float32(K[1, 1]) * z
    return np.stack([x, y, z], axis=-1)


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel coordinates (N, 2) of camera-frame points (N, 3) (z > 0 expected)."""
    p = np.asarray(points_cam, dtype=np.float64)
    uvw = p @ K.T
    return uvw[:, :2] / uvw[:, 2:3]
