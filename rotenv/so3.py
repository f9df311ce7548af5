"""SO(3) in one place: the rotation check, geodesic angles, exp / log, skew, projection onto SO(3), angles between
vectors.

Rotations are (3, 3) float64 matrices acting on column vectors; functions marked *batched* also take
(..., 3, 3) / (..., 3) stacks. Radians in the API, degrees only in the ``*_deg`` functions (metric values).

Angles use ``atan2(|sin|, cos)`` with ``sin`` from the skew part ``(R - R^T) / 2`` and ``cos`` from the trace,
not ``arccos((trace(R) - 1) / 2)``: arccos loses half the digits near 0 and 180 deg (at 180 deg a 1e-16 error
in the trace is a 1e-6 deg error in the angle); atan2 stays accurate over the whole range.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from rotenv.errors import RotenvInputError


def _as_matrix(R: np.ndarray, name: str = "R") -> np.ndarray:
    M = np.asarray(R, dtype=np.float64)
    if M.shape[-2:] != (3, 3):
        raise RotenvInputError(f"{name} must be a (3, 3) matrix (or a stack of them), got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise RotenvInputError(f"{name} must be finite, got {M.tolist() if M.size <= 9 else 'non-finite entries'}")
    return M


#: How far ``R^T R`` may be from the identity (max abs entry) for ``R`` to count as a rotation: one policy for
#: every check. Rotations computed in float64 sit near 1e-15; ones that went through float32 (files, PLY,
#: HTTP, a network's output) near 1e-7; 1e-4 admits both and refuses a scaled, sheared or mirrored matrix.
ROTATION_TOL = 1e-4


def orthonormality_error(R: np.ndarray) -> float:
    """``max |R^T R - I|`` of a (3, 3) matrix; ``inf`` when it is not (3, 3) and finite."""
    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3) or not np.isfinite(M).all():
        return math.inf
    return float(np.abs(M.T @ M - np.eye(3)).max())


def is_rotation(R: np.ndarray, tol: float = ROTATION_TOL) -> bool:
    """Whether ``R`` is a (3, 3) rotation: finite, orthonormal within ``tol`` (:data:`ROTATION_TOL`), det +1."""
    return orthonormality_error(R) <= tol and float(np.linalg.det(np.asarray(R, dtype=np.float64))) > 0


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[w]_x`` (..., 3, 3) of vectors w (..., 3), so that ``[w]_x v = w x v``. Batched."""
    v = np.asarray(w, dtype=np.float64)
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) of axis-angle vectors w (..., 3) in radians, by Rodrigues' formula
    ``I + sin(t)/t K + (1 - cos t)/t^2 K^2`` with ``(1 - cos t) = 2 sin^2(t/2)`` (no cancellation at small t)
    and the Taylor terms below 1e-8 rad. Batched; a few microseconds for one vector."""
    v = np.asarray(w, dtype=np.float64)
    if v.shape[-1:] != (3,) or not np.all(np.isfinite(v)):
        raise RotenvInputError(f"so3.exp needs finite axis-angle vectors of shape (..., 3), got shape {v.shape}")
    if v.shape == (3,):  # one vector (GAR's and IK's inner loops): scalar math, ~3x faster than the batch path
        t = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
        if t < 1e-8:
            a, b = 1.0 - t * t / 6.0, 0.5 - t * t / 24.0
        else:
            h = math.sin(t / 2.0) / t
            a, b = math.sin(t) / t, 2.0 * h * h
        return np.eye(3) + a * K + b * (K @ K)
    th = np.sqrt(np.sum(v * v, axis=-1))[..., None, None]
    K = skew(v)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th**2 / 6.0, np.sin(ths) / ths)
    half = np.sin(ths / 2.0) / ths
    b = np.where(small, 0.5 - th**2 / 24.0, 2.0 * half * half)
    return np.eye(3) + a * K + b * (K @ K)


def log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) in radians of a rotation R (3, 3): ``|w|`` is the angle in [0, pi], ``w/|w|`` the
    axis. R is projected onto SO(3) first, so slightly non-orthogonal input (accumulated float error) is
    accepted. Uses scipy's quaternion route, accurate near 0 and pi."""
    return Rotation.from_matrix(project(R)).as_rotvec()


def project(M: np.ndarray) -> np.ndarray:
    """Nearest rotation (Frobenius norm) to M (..., 3, 3): ``U diag(1, 1, det(U V^T)) V^T`` from its SVD, so
    ``det = +1`` (never a reflection). Batched."""
    A = _as_matrix(M, "M")
    U, _, Vt = np.linalg.svd(A)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros(A.shape)
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


def angle_rad(R: np.ndarray) -> np.ndarray | float:
    """Geodesic angle in [0, pi] (radians) of rotations R (..., 3, 3): ``atan2(|vee(R - R^T)| / 2,
    (trace R - 1) / 2)``, accurate near 0 and pi (module docstring). Batched; a float for one matrix."""
    M = _as_matrix(R)
    s = 0.5 * np.sqrt((M[..., 2, 1] - M[..., 1, 2]) ** 2 + (M[..., 0, 2] - M[..., 2, 0]) ** 2
                      + (M[..., 1, 0] - M[..., 0, 1]) ** 2)
    c = 0.5 * (M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1.0)
    out = np.arctan2(s, c)
    return float(out) if np.ndim(out) == 0 else out


def angle_deg(R: np.ndarray) -> np.ndarray | float:
    """Geodesic angle of R (..., 3, 3) in degrees, [0, 180] (:func:`angle_rad`). Batched."""
    a = np.degrees(angle_rad(R))
    return float(a) if np.ndim(a) == 0 else a


def relative_angle_deg(R1: np.ndarray, R2: np.ndarray) -> np.ndarray | float:
    """Geodesic angle (degrees) between rotations R1 and R2: the angle of ``R1^T R2``. Batched."""
    A = _as_matrix(R1, "R1")
    B = _as_matrix(R2, "R2")
    return angle_deg(np.swapaxes(A, -1, -2) @ B)


def vector_angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray | float:
    """Angle (degrees, [0, 180]) between vectors u and v (..., 3), ``atan2(|u x v|, u . v)``: accurate near 0
    and 180 deg, independent of the vectors' lengths (which must be > 0). Batched."""
    a = np.asarray(u, dtype=np.float64)
    b = np.asarray(v, dtype=np.float64)
    if a.shape == b.shape == (3,):  # one pair (per-object metrics): no np.cross overhead
        c = (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
        return math.degrees(math.atan2(math.sqrt(c[0] ** 2 + c[1] ** 2 + c[2] ** 2), float(a @ b)))
    out = np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))
    return float(out) if np.ndim(out) == 0 else out


def rotation_vector_between(R_target: np.ndarray, R_current: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) rad, in the frame both are expressed in, that takes ``R_current`` onto
    ``R_target``: ``log(R_target R_current^T)`` (the shorter way round)."""
    return log(_as_matrix(R_target, "R_target") @ _as_matrix(R_current, "R_current").T)


__all__ = ["ROTATION_TOL", "angle_deg", "angle_rad", "exp", "is_rotation", "log", "orthonormality_error", "project",
           "relative_angle_deg", "rotation_vector_between", "skew", "vector_angle_deg"]
