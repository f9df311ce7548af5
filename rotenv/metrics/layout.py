"""Layout metrics between the reference view and a rotated view (DESIGN section 5, paper Sec. "Layout").

Frames and conventions (DESIGN section 2, ``rotenv.camera``):

* ``R_rot_ref`` (the paper's ``R_a``) maps reference-camera coordinates to rotated-camera coordinates,
  ``x_rot = R_rot_ref @ x_ref + t_rot_ref``; a pure camera rotation has ``t_rot_ref = 0``. Undoing the known
  camera motion: ``x_ref = R_rot_ref^T @ (x_rot - t_rot_ref)``.
* A layout ``(R, t, s)`` places canonical points in a camera frame: ``X = s * R @ C + t``. ``R_ref_pred`` is
  the layout predicted in the reference view, ``R_rot_pred`` the one predicted in the rotated view.
* Points are (N, 3) rows in metres; angles in degrees (``_deg`` names).
"""
from __future__ import annotations

import numpy as np

from rotenv.errors import import_open3d
from rotenv.metrics.pointcloud import as_cloud, bbox_diagonal
from rotenv import so3

#: ICP-C correspondence radius as a fraction of the reference cloud's bounding-box diagonal. After centring,
#: a rotation by theta moves a point at radius r by 2 r sin(theta / 2) <= 0.26 * diag for theta = 30 deg
#: (r <= diag / 2), so 0.5 * diag keeps the true correspondences inside the radius for the paper's range
#: (|theta| <= 30 deg) while still rejecting the far side of the object.
ICP_C_MAX_CORR_FRAC = 0.5

#: ICP iteration cap for ICP-C. Point-to-point ICP converges linearly; 30 deg needs ~60-100 iterations on
#: elongated shapes, so the cap is set well above that. It stops earlier on convergence (1e-6 relative change
#: of fitness and RMSE: on exact correspondences that leaves < 1e-4 deg, at ~30 % less time than 1e-8).
ICP_C_MAX_ITER = 200


def icp_rotation(
    source: np.ndarray, target: np.ndarray, max_corr_m: float, max_iter: int = 50
) -> np.ndarray:
    """Rotation (3, 3) of point-to-point ICP aligning ``source`` (N, 3) onto ``target`` (M, 3), from identity.

    Uses open3d's ``registration_icp`` with ``TransformationEstimationPointToPoint``; ``max_corr_m`` is the
    correspondence radius in metres. The returned R satisfies ``R @ s + t ~ target`` for the estimated t,
    which is dropped. Both clouds must be in the same frame.
    """
    src = as_cloud(source, "source")
    tgt = as_cloud(target, "target")
    if not (np.isfinite(max_corr_m) and max_corr_m > 0):
        raise ValueError(f"max_corr_m must be a positive distance in metres, got {max_corr_m}")
    o3d = import_open3d("icp_rotation")
    reg = o3d.pipelines.registration
    pcd_src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pcd_tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt))
    result = reg.registration_icp(
        pcd_src,
        pcd_tgt,
        float(max_corr_m),
        np.eye(4),
        reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=int(max_iter)),
    )
    return np.array(result.transformation[:3, :3], dtype=np.float64)


def icp_c_deg(
    X_ref: np.ndarray,
    X_rot_in_ref: np.ndarray,
    max_corr_frac: float = ICP_C_MAX_CORR_FRAC,
    max_iter: int = ICP_C_MAX_ITER,
) -> float:
    """The paper's ICP-C (degrees): angle of the ICP rotation between the two centred clouds.

    ``X_ref`` (N, 3) is the object's reconstructed camera-space cloud of the reference view, ``X_rot_in_ref``
    (M, 3) that of the rotated view after undoing the known camera motion (:func:`to_reference_frame`), both
    in the reference camera frame, metres. Each cloud is centred at its own mean, ICP runs from the identity
    aligning ``X_rot_in_ref`` onto ``X_ref`` with correspondence radius ``max_corr_frac * L_diag(X_ref)``
    (:data:`ICP_C_MAX_CORR_FRAC`), and the geodesic angle of its rotation is returned. 0 means the rotated
    view's reconstruction followed the camera exactly (up to translation). Symmetric shapes can hide
    rotations about their symmetry axes, as in the paper.
    """
    a = as_cloud(X_ref, "X_ref")
    b = as_cloud(X_rot_in_ref, "X_rot_in_ref")
    diag = bbox_diagonal(a)
    if not diag > 0:
        raise ValueError("X_ref has a zero bounding-box diagonal (all points coincide)")
    R = icp_rotation(b - b.mean(axis=0), a - a.mean(axis=0), max_corr_frac * diag, max_iter=max_iter)
    return so3.angle_deg(R)


def to_reference_frame(
    points_rot: np.ndarray, R_rot_ref: np.ndarray, t_rot_ref: np.ndarray | None = None
) -> np.ndarray:
    """Rotated-camera points (N, 3) expressed in the reference camera frame: ``R_rot_ref^T (x - t_rot_ref)``.

    ``R_rot_ref`` (3, 3) and ``t_rot_ref`` (3,) (default 0, a pure rotation) map reference to rotated camera
    coordinates; in row form this is ``(points_rot - t) @ R_rot_ref``.
    """
    p = np.asarray(points_rot, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_rot must be (N, 3), got shape {p.shape}")
    t = np.zeros(3) if t_rot_ref is None else np.asarray(t_rot_ref, dtype=np.float64).reshape(3)
    return (p - t) @ np.asarray(R_rot_ref, dtype=np.float64)


def rot_err_deg(R_ref_pred: np.ndarray, R_rot_pred: np.ndarray, R_rot_ref: np.ndarray) -> float:
    """Layout rotation error (degrees): geodesic angle between ``R_rot_ref^T R_rot_pred`` and ``R_ref_pred``.

    ``R_ref_pred`` and ``R_rot_pred`` (3, 3) are the predicted object rotations (canonical -> camera) in the
    reference and rotated views; compensating the known camera rotation ``R_rot_ref`` makes a prediction
    that follows the camera (``R_rot_pred = R_rot_ref @ R_ref_pred``) score 0, and one stuck to the image
    (``R_rot_pred = R_ref_pred``) score the camera's rotation angle. Does not see object symmetries.
    """
    R0 = np.asarray(R_ref_pred, dtype=np.float64)
    Ra = np.asarray(R_rot_pred, dtype=np.float64)
    Rc = np.asarray(R_rot_ref, dtype=np.float64)
    return so3.angle_deg(R0.T @ (Rc.T @ Ra))


def trans_drift(
    t_ref: np.ndarray,
    t_rot: np.ndarray,
    R_rot_ref: np.ndarray,
    L_diag: float,
    t_rot_ref: np.ndarray | None = None,
) -> float:
    """Normalised translation drift (unitless): ``|t_ref - R_rot_ref^T (t_rot - t_rot_ref)| / L_diag``.

    ``t_ref``, ``t_rot`` (3,) are the predicted object translations (metres) in the reference and rotated
    camera frames; ``L_diag`` (metres, > 0) is the bounding-box diagonal of the reference object cloud.
    """
    if not (np.isfinite(L_diag) and L_diag > 0):
        raise ValueError(f"L_diag must be a positive length in metres, got {L_diag}")
    t0 = np.asarray(t_ref, dtype=np.float64).reshape(3)
    ta = np.asarray(t_rot, dtype=np.float64).reshape(3)
    tc = np.zeros(3) if t_rot_ref is None else np.asarray(t_rot_ref, dtype=np.float64).reshape(3)
    back = np.asarray(R_rot_ref, dtype=np.float64).T @ (ta - tc)
    return float(np.linalg.norm(t0 - back) / L_diag)


def scale_drift(s_ref: float, s_rot: float) -> float:
    """Fractional scale drift (unitless, >= 0): ``max(s_rot / s_ref, s_ref / s_rot) - 1`` (paper's ScaleErr).

    ``s_ref``, ``s_rot`` are the object's layout scales (metres, > 0) in the reference and rotated views.
    """
    if not (np.isfinite(s_ref) and np.isfinite(s_rot) and s_ref > 0 and s_rot > 0):
        raise ValueError(f"scale_drift needs positive finite scales, got s_ref={s_ref}, s_rot={s_rot}")
    r = float(s_rot) / float(s_ref)
    return max(r, 1.0 / r) - 1.0
