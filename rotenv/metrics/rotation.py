"""Rotation primitives for metrics: geodesic angles, SO(3) log/exp, projection onto SO(3).

All rotations are (3, 3) float64 matrices acting on column vectors. Angles: radians in ``so3_log`` /
``so3_exp`` (axis-angle vectors), degrees in the ``*_deg`` functions (metric values, DESIGN section 2).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def _as_matrix(R: np.ndarray, name: str = "R") -> np.ndarray:
    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3):
        raise ValueError(f"{name} must be a (3, 3) matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be finite, got {M.tolist()}")
    return M


def geodesic_angle_deg(R: np.ndarray) -> float:
    """Geodesic angle of a rotation R (3, 3) in degrees, ``arccos((trace(R) - 1) / 2)`` clipped to [0, 180].

    The clip makes tiny numerical excursions of the trace (e.g. 3 + 1e-16 for the identity) give 0, not NaN.
    """
    M = _as_matrix(R)
    c = np.clip((np.trace(M) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def relative_angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Geodesic angle (degrees) between rotations R1 and R2 (3, 3): the angle of ``R1^T R2``."""
    return geodesic_angle_deg(_as_matrix(R1, "R1").T @ _as_matrix(R2, "R2"))


def so3_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) in radians of a rotation R (3, 3): ``|w|`` is the angle, ``w/|w|`` the axis.

    R is projected onto SO(3) first, so slightly non-orthogonal input (accumulated float error) is accepted.
    """
    return Rotation.from_matrix(project_to_so3(R)).as_rotvec()


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of an axis-angle vector w (3,) in radians (Rodrigues)."""
    v = np.asarray(w, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"so3_exp needs a finite (3,) axis-angle vector, got {v!r}")
    return Rotation.from_rotvec(v).as_matrix()


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to a (3, 3) matrix M: ``U diag(1, 1, det(U V^T)) V^T`` from its SVD.

    The determinant correction guarantees ``det = +1`` (a proper rotation, never a reflection).
    """
    A = _as_matrix(M, "M")
    U, _, Vt = np.linalg.svd(A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt
