"""Layout metrics between the reference view and a rotated view (docs/metrics.md; arXiv 2606.22987, Sec. "Layout").

Frames and conventions (docs/conventions.md, ``rotenv.camera``):

* ``R_rot_ref`` (the paper's ``R_a``) maps reference-camera coordinates to rotated-camera coordinates,
  ``x_rot = R_rot_ref @ x_ref + t_rot_ref``; a pure camera rotation has ``t_rot_ref = 0``. Undoing the known
  camera motion: ``x_ref = R_rot_ref^T @ (x_rot - t_rot_ref)``.
* A layout ``(R, t, s)`` places canonical points in a camera frame: ``X = s * R @ C + t``. ``R_ref_pred`` is
  the layout predicted in the reference view, ``R_rot_pred`` the one predicted in the rotated view.
* Points are (N, 3) rows in metres; angles in degrees (``_deg`` names).
"""
from __future__ import annotations

import numpy as np

from rotenv.errors import RotenvInputError, import_open3d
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

#: Turns (deg) about the reference shape's axis of revolution from which the symmetry-aware ICP starts
#: (:func:`icp_angle_deg`). Every such start is the identity modulo the symmetry, so none is preferred. Measured
#: on the shipped faceted solids (can, bowl, bottle, cup; 4 draws, turns 0..45 deg, tilt 0 or 5 deg, 300
#: paired samples): one start from the identity finds the exact alignment only up to ~10-15 deg (163 of 320
#: cases off by up to 5 deg); these five find it in all 320 (error < 1e-13 deg), 2.3 starts on average.
REVOLUTION_SPIN_STARTS_DEG = (0.0, 20.0, -20.0, 40.0, -40.0)

#: An ICP fit is exact (no other start can beat it) when every source point has a correspondence and the
#: inlier RMSE is below this fraction of the correspondence radius.
EXACT_FIT_RMSE_FRAC = 1e-9


def _icp(source: np.ndarray, target: np.ndarray, max_corr_m: float, max_iter: int,
         init_R: np.ndarray | None = None) -> tuple[np.ndarray, float, float]:
    """(R (3, 3), fitness, inlier RMSE in metres) of open3d's point-to-point ICP from rotation ``init_R``."""
    src = as_cloud(source, "source")
    tgt = as_cloud(target, "target")
    if not (np.isfinite(max_corr_m) and max_corr_m > 0):
        raise RotenvInputError(f"max_corr_m must be a positive distance in metres, got {max_corr_m}")
    o3d = import_open3d("ICP-C / Rot_can")
    reg = o3d.pipelines.registration
    init = np.eye(4)
    if init_R is not None:
        init[:3, :3] = init_R
    result = reg.registration_icp(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)),
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt)),
        float(max_corr_m),
        init,
        reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=int(max_iter)),
    )
    R = np.array(result.transformation[:3, :3], dtype=np.float64)
    return R, float(result.fitness), float(result.inlier_rmse)


def as_axes(axes: np.ndarray | None, name: str = "symmetry_axes") -> np.ndarray:
    """``axes`` as unit rows (K, 3), K >= 0 (None: no axis); ValueError for zero, non-finite or parallel axes."""
    if axes is None:
        return np.zeros((0, 3))
    a = np.asarray(axes, dtype=np.float64)
    if a.ndim == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 3:
        raise RotenvInputError(f"{name} must be (K, 3) direction vectors, got shape {a.shape}")
    n = np.linalg.norm(a, axis=1)
    if not (np.all(np.isfinite(a)) and np.all(n > 1e-12)):
        raise RotenvInputError(f"{name} must be finite non-zero vectors, got {a.tolist()}")
    a = a / n[:, None]
    for i in range(len(a)):
        for j in range(i):
            if np.linalg.norm(np.cross(a[i], a[j])) < 1e-9:
                raise RotenvInputError(f"{name} must be distinct (non-parallel) axes, got {a.tolist()}")
    return a


def angle_modulo_revolution_deg(R: np.ndarray, axes: np.ndarray | None = None) -> float:
    """Smallest geodesic angle (degrees) of ``Rot(u, phi) @ R`` over turns ``phi`` about the axes ``u``.

    ``axes`` (K, 3) are the directions (any length) about which the shape that R moves is a solid of
    revolution, in R's frame. K = 0: the geodesic angle of R. K = 1: the swing of R, the angle between u and
    ``R u`` (the twist about u, which such a shape cannot show, is removed; turning before or after R gives
    the same value). K >= 2: 0, since two axes of revolution make the shape a sphere. Computed with atan2,
    accurate near 0 and 180 deg.
    """
    M = np.asarray(R, dtype=np.float64)
    if M.shape != (3, 3) or not np.all(np.isfinite(M)):
        raise RotenvInputError(f"R must be a finite (3, 3) rotation, got shape {M.shape}")
    a = as_axes(axes)
    if len(a) == 0:
        return so3.angle_deg(M)
    if len(a) >= 2:
        return 0.0
    return so3.vector_angle_deg(a[0], M @ a[0])


def icp_angle_deg(
    source: np.ndarray,
    target: np.ndarray,
    max_corr_m: float,
    max_iter: int = ICP_C_MAX_ITER,
    symmetry_axes: np.ndarray | None = None,
) -> float:
    """Angle (degrees) of the ICP rotation aligning ``source`` (N, 3) onto ``target`` (M, 3), modulo the
    target's continuous symmetry.

    ``symmetry_axes`` (K, 3): directions, in the clouds' frame, of the axes through the target's centre about
    which the target shape is a solid of revolution (None or K = 0: none). Without axes, point-to-point ICP
    runs from the identity and the geodesic angle of its rotation is returned. With one axis u, any turn about
    u aligns the target with itself, so ICP cannot (and should not) tell such a turn: it runs from the turns
    :data:`REVOLUTION_SPIN_STARTS_DEG` about u, keeps the best fit (most inliers, then lowest RMSE; an exact
    fit stops the search) and returns :func:`angle_modulo_revolution_deg` of its rotation, the tilt of the
    axis. With two or more axes (a sphere) nothing is visible and 0 is returned.
    """
    src = as_cloud(source, "source")
    tgt = as_cloud(target, "target")
    axes = as_axes(symmetry_axes)
    if len(axes) >= 2:
        return 0.0
    if len(axes) == 0:
        return so3.angle_deg(_icp(src, tgt, max_corr_m, max_iter)[0])
    best_key, best_R = None, None
    for phi in REVOLUTION_SPIN_STARTS_DEG:
        start = so3.exp(np.radians(phi) * axes[0])
        R, fitness, rmse = _icp(src, tgt, max_corr_m, max_iter, start)
        key = (-fitness, rmse)
        if best_key is None or key < best_key:
            best_key, best_R = key, R
        if fitness >= 1.0 and rmse <= EXACT_FIT_RMSE_FRAC * max_corr_m:
            break
    return angle_modulo_revolution_deg(best_R, axes)


def icp_c_deg(
    X_ref: np.ndarray,
    X_rot_in_ref: np.ndarray,
    max_corr_frac: float = ICP_C_MAX_CORR_FRAC,
    max_iter: int = ICP_C_MAX_ITER,
    symmetry_axes: np.ndarray | None = None,
) -> float:
    """The paper's ICP-C (degrees): angle of the ICP rotation between the two centred clouds.

    ``X_ref`` (N, 3) is the object's reconstructed camera-space cloud of the reference view, ``X_rot_in_ref``
    (M, 3) that of the rotated view after undoing the known camera motion (:func:`to_reference_frame`), both
    in the reference camera frame, metres. Each cloud is centred at its own mean, ICP runs from the identity
    aligning ``X_rot_in_ref`` onto ``X_ref`` with correspondence radius ``max_corr_frac * L_diag(X_ref)``
    (:data:`ICP_C_MAX_CORR_FRAC`), and the geodesic angle of its rotation is returned. 0 means the rotated
    view's reconstruction followed the camera exactly (up to translation).

    ``symmetry_axes`` (K, 3): directions, in the reference camera frame, of the axes about which the
    reference object's shape is a solid of revolution (its layout rotation applied to the canonical axes
    that :func:`rotenv.metrics.canonical.revolution_axes` finds). A turn about such an axis is then not
    counted (:func:`icp_angle_deg`): ICP-C is the tilt of the axis. Why: the study (arXiv 2606.22987) runs
    ICP between two independently predicted meshes, where such a turn is invisible up to sampling noise;
    when both views carry the same canonical samples (a reconstructor returning one mesh for both views),
    point-to-point ICP can undo the turn exactly and would count it. Without axes every rotation counts.
    """
    a = as_cloud(X_ref, "X_ref")
    b = as_cloud(X_rot_in_ref, "X_rot_in_ref")
    diag = bbox_diagonal(a)
    if not diag > 0:
        raise RotenvInputError("X_ref has a zero bounding-box diagonal (all points coincide)")
    return icp_angle_deg(b - b.mean(axis=0), a - a.mean(axis=0), max_corr_frac * diag, max_iter=max_iter,
                         symmetry_axes=symmetry_axes)


def to_reference_frame(
    points_rot: np.ndarray, R_rot_ref: np.ndarray, t_rot_ref: np.ndarray | None = None
) -> np.ndarray:
    """Rotated-camera points (N, 3) expressed in the reference camera frame: ``R_rot_ref^T (x - t_rot_ref)``.

    ``R_rot_ref`` (3, 3) and ``t_rot_ref`` (3,) (default 0, a pure rotation) map reference to rotated camera
    coordinates; in row form this is ``(points_rot - t) @ R_rot_ref``.
    """
    p = np.asarray(points_rot, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise RotenvInputError(f"points_rot must be (N, 3), got shape {p.shape}")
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
        raise RotenvInputError(f"L_diag must be a positive length in metres, got {L_diag}")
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
        raise RotenvInputError(f"scale_drift needs positive finite scales, got s_ref={s_ref}, s_rot={s_rot}")
    r = float(s_rot) / float(s_ref)
    return max(r, 1.0 / r) - 1.0
