"""MDE-side metrics (docs/metrics.md; arXiv 2606.22987, Sec. "Object Point Cloud"): SC-nIoD, AbsRel, normal-angle error.

Frames and conventions (docs/conventions.md, ``rotenv.camera``, ``rotenv.metrics.layout``):

* Point clouds are (N, 3) float rows in a camera frame (OpenCV: x right, y down, z forward), metres (or the
  MDE model's units: every metric here is unitless or scale-invariant).
* ``P_ref`` is an object's cloud from the reference view's point map, ``P_rot_in_ref`` the same
  object's cloud from the rotated view's point map with the known camera motion already undone
  (:func:`rotenv.metrics.layout.to_reference_frame`), so both are in the reference camera frame.
* A similarity :class:`Sim3` ``(R, t, s)`` acts as ``x -> s R x + t`` on column vectors
  (on rows: ``s x R^T + t``).
* Point maps are (H, W, 3) camera-frame points per pixel; a pixel is valid when all three coordinates are
  finite and ``z > 0`` (``rotenv.camera.backproject`` writes 0 for missing depth).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rotenv.errors import RotenvInputError, import_open3d
from rotenv.metrics.pointcloud import as_cloud, bbox_diagonal, chamfer_distance, subsample
from rotenv import so3

#: Correspondence radius of the first Sim(3)-ICP stage, as a fraction of the target cloud's bounding-box
#: diagonal. After the centred init, a residual rotation by theta moves a point at radius r <= diag / 2 by
#: at most 2 r sin(theta / 2) <= 0.26 diag for theta = 30 deg, so 0.5 diag keeps the true correspondences
#: for the paper's sweep range (the camera rotation itself is undone before alignment) and all points of a
#: moderately distorted copy, while rejecting the far side of the object.
SIM3_MAX_CORR_FRAC = 0.5

#: Radius of the second (refinement) stage, fraction of the target diagonal: once aligned, points farther
#: than this from the other cloud are treated as non-overlap (e.g. parts visible in one view only) and do
#: not pull the fit. ``None`` skips the stage.
SIM3_REFINE_CORR_FRAC = 0.1

#: Iteration cap per stage. Point-to-point ICP converges linearly; ~20 deg needs ~50-150 iterations on
#: elongated shapes. Each stage stops earlier when fitness and inlier RMSE change by < 1e-8 (relative).
SIM3_MAX_ITER = 200
SIM3_RELATIVE_TOL = 1e-8
#: scaled point-to-point ICP can shrink the source onto a dense part of the target (its nearest-neighbour cost
#: falls with the scale): a fitted scale more than this factor away from the RMS-radius ratio is taken as that
#: collapse, and the fit is redone rigidly at the RMS-radius ratio (measured on learned-depth clouds of one
#: object in two views: the scale fell from 0.97 to 0.11 in 50 iterations, then to NaN)
SIM3_SCALE_BAND = 2.0

#: Default cap on the points used by :func:`sc_niod` (per cloud, deterministic subsample).
SC_NIOD_MAX_POINTS = 20000


class Sim3(NamedTuple):
    """A similarity ``x -> s R x + t``: ``R`` (3, 3) rotation, ``t`` (3,) translation (metres), ``s`` > 0."""

    R: np.ndarray
    t: np.ndarray
    s: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        """The transformed points (N, 3): ``s * points @ R^T + t``."""
        p = np.asarray(points, dtype=np.float64)
        return self.s * p @ self.R.T + self.t

    def inverse(self) -> "Sim3":
        """The inverse similarity ``y -> (1/s) R^T (y - t)``."""
        Rt = self.R.T
        return Sim3(Rt, -(Rt @ self.t) / self.s, 1.0 / self.s)

    @property
    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous matrix ``[[s R, t], [0, 1]]``."""
        M = np.eye(4)
        M[:3, :3] = self.s * self.R
        M[:3, 3] = self.t
        return M

    @classmethod
    def from_matrix(cls, M: np.ndarray) -> "Sim3":
        """Split a (4, 4) ``[[s R, t], [0, 1]]`` into ``(R, t, s)``.

        ``s = det(s R)^(1/3)``; ``R`` is projected onto SO(3)."""
        M = np.asarray(M, dtype=np.float64)
        A = M[:3, :3]
        s = float(np.cbrt(np.linalg.det(A)))
        if not s > 0:
            raise RotenvInputError(f"not a similarity with positive scale: det = {np.linalg.det(A)}")
        return cls(so3.project(A / s), M[:3, 3].copy(), s)


def _rms_radius(p: np.ndarray) -> float:
    return float(np.sqrt(((p - p.mean(axis=0)) ** 2).sum(axis=1).mean()))


def sim3_align(
    source: np.ndarray,
    target: np.ndarray,
    init_R: np.ndarray | None = None,
    max_corr_frac: float = SIM3_MAX_CORR_FRAC,
    refine_corr_frac: float | None = SIM3_REFINE_CORR_FRAC,
    max_iter: int = SIM3_MAX_ITER,
    init_scale: bool = True,
) -> Sim3:
    """Best similarity ``A`` with ``A(source) ~ target`` for clouds without known correspondences.

    ``source`` (N, 3) and ``target`` (M, 3) are in the same frame (metres). Method (open3d point-to-point ICP
    with ``TransformationEstimationPointToPoint(with_scaling=True)``, i.e. Umeyama on nearest-neighbour
    correspondences from source to target):

    1. Init: rotation ``init_R`` (default identity) about the source centroid, the source centroid moved onto
       the target centroid, and (``init_scale``) the scale ``rms_radius(target) / rms_radius(source)``
       (radii about the centroids), otherwise 1.
    2. Stage 1: ICP with correspondence radius ``max_corr_frac * L_diag(target)``
       (:data:`SIM3_MAX_CORR_FRAC`).
    3. Stage 2 (unless ``refine_corr_frac`` is None): ICP from stage 1's result with the tighter radius
       ``refine_corr_frac * L_diag(target)`` (:data:`SIM3_REFINE_CORR_FRAC`), which drops non-overlapping
       parts. If stage 2 matches fewer than half of the source points it is discarded (stage 1 kept).
    4. Collapse guard: scaled ICP can shrink the source onto a dense part of the target. A stage whose scale
       is not finite or leaves ``[s0 / SIM3_SCALE_BAND, s0 * SIM3_SCALE_BAND]`` (``s0`` the RMS-radius ratio)
       is discarded; when stage 1 is, both stages are redone rigidly with the scale fixed at ``s0``.

    Each stage runs at most ``max_iter`` iterations and stops when fitness and inlier RMSE change by less than
    :data:`SIM3_RELATIVE_TOL` (relative). "Best" is therefore ICP's criterion (least squares on the directed
    source->target nearest neighbours, inliers only), a local optimum near the init, not a global minimiser of
    the symmetric Chamfer distance; for clouds that are similar copies of each other both agree.
    """
    src = as_cloud(source, "source")
    tgt = as_cloud(target, "target")
    diag = bbox_diagonal(tgt)
    if not diag > 0:
        raise RotenvInputError("target has a zero bounding-box diagonal (all points coincide)")
    for name, frac in (("max_corr_frac", max_corr_frac), ("refine_corr_frac", refine_corr_frac)):
        if frac is not None and not (np.isfinite(frac) and frac > 0):
            raise RotenvInputError(f"{name} must be a positive fraction, got {frac}")
    o3d = import_open3d("sim3_align")

    R0 = np.eye(3) if init_R is None else so3.project(np.asarray(init_R, dtype=np.float64))
    mu_s, mu_t = src.mean(axis=0), tgt.mean(axis=0)
    r_src = _rms_radius(src)
    s0 = _rms_radius(tgt) / r_src if (init_scale and r_src > 0) else 1.0
    init = Sim3(R0, mu_t - s0 * R0 @ mu_s, float(s0)).matrix

    reg = o3d.pipelines.registration
    pcd_src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pcd_tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt))
    criteria = reg.ICPConvergenceCriteria(
        relative_fitness=SIM3_RELATIVE_TOL, relative_rmse=SIM3_RELATIVE_TOL, max_iteration=int(max_iter)
    )
    estimation = reg.TransformationEstimationPointToPoint(with_scaling=True)

    def run(radius: float, T: np.ndarray, scaled: bool = True, cloud=pcd_src):
        est = estimation if scaled else reg.TransformationEstimationPointToPoint(with_scaling=False)
        return reg.registration_icp(cloud, pcd_tgt, float(radius), T, est, criteria)

    def sane(T: np.ndarray) -> bool:
        """Finite, and a scale within SIM3_SCALE_BAND of the RMS-radius ratio (not the shrinking collapse)."""
        if not np.isfinite(T).all():
            return False
        s = float(np.cbrt(np.linalg.det(T[:3, :3])))
        return bool(s > 0 and s0 / SIM3_SCALE_BAND <= s <= s0 * SIM3_SCALE_BAND)

    scaled, cloud, S = True, pcd_src, np.eye(4)
    T = np.asarray(run(max_corr_frac * diag, init).transformation, dtype=np.float64)
    if not sane(T):  # collapsed: register the source scaled by s0 (about the origin) rigidly; T = T_rigid @ S
        scaled, S = False, np.diag([s0, s0, s0, 1.0])
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(s0 * src))
        T = np.asarray(run(max_corr_frac * diag, Sim3(R0, mu_t - s0 * R0 @ mu_s, 1.0).matrix, False, cloud)
                       .transformation) @ S
    if refine_corr_frac is not None:
        res2 = run(refine_corr_frac * diag, T @ np.linalg.inv(S), scaled, cloud)
        T2 = np.asarray(res2.transformation, dtype=np.float64) @ S
        if res2.fitness >= 0.5 and sane(T2):
            T = T2
    return Sim3.from_matrix(T)


def sc_niod(
    P_ref: np.ndarray,
    P_rot_in_ref: np.ndarray,
    max_points: int | None = SC_NIOD_MAX_POINTS,
    seed: int = 0,
    align_points: int | None = None,
) -> tuple[float, Sim3]:
    """The paper's SC-nIoD (Eq. 5, unitless): ``CD(A(P_rot), P_ref) / L_diag(P_ref)``, and ``A``.

    ``P_ref`` (N, 3): the object's cloud from the reference view's point map; ``P_rot_in_ref`` (M, 3): the
    same object's cloud from the rotated view's point map, already expressed in the reference camera frame
    via the known camera motion. ``A`` is :func:`sim3_align` of ``P_rot_in_ref`` onto ``P_ref`` from the
    identity rotation (centred, RMS-scale init); CD is the symmetric Chamfer distance of
    :func:`rotenv.metrics.pointcloud.chamfer_distance` and ``L_diag`` the bounding-box diagonal of ``P_ref``.

    Clouds with more than ``max_points`` points are subsampled (deterministically, ``seed``) for the Chamfer
    distance, and to ``align_points`` (default: the same) for the alignment, which costs far more per point;
    ``L_diag`` uses the full reference cloud. ``None`` keeps everything. The Chamfer distance of two discrete
    samplings of one surface is not 0: fewer points raise that floor (ground-truth depth in the env reads
    ~0.003 at 640x480 and ~0.005 at 320x240), so keep ``max_points`` high and subsample the alignment instead.

    Returns ``(value, A)``. ``A`` maps the rotated view's cloud onto the reference one; the MDE-side error of
    the rotated view relative to the reference (the direction of
    :func:`rotenv.metrics.propagation.layout_relative`) is ``A.inverse()``.
    """
    ref = as_cloud(P_ref, "P_ref")
    rot = as_cloud(P_rot_in_ref, "P_rot_in_ref")
    diag = bbox_diagonal(ref)
    if not diag > 0:
        raise RotenvInputError("P_ref has a zero bounding-box diagonal (all points coincide)")
    if max_points is not None:
        # one seed for both: equal-size clouds get the same indices, so identical clouds stay identical
        ref_s, rot_s = subsample(ref, int(max_points), seed), subsample(rot, int(max_points), seed)
    else:
        ref_s, rot_s = ref, rot
    if align_points is not None and align_points < max(len(ref_s), len(rot_s)):
        A = sim3_align(subsample(rot_s, int(align_points), seed + 2), subsample(ref_s, int(align_points), seed + 2))
    else:
        A = sim3_align(rot_s, ref_s)
    return chamfer_distance(A.apply(rot_s), ref_s) / diag, A


def _valid_depth(d: np.ndarray) -> np.ndarray:
    return np.isfinite(d) & (d > 0)


def abs_rel(depth_pred: np.ndarray, depth_gt: np.ndarray, align: str = "none") -> float:
    """Scene AbsRel (unitless): ``mean(|d_pred - d_gt| / d_gt)`` over pixels valid in both maps.

    ``depth_pred``, ``depth_gt`` (H, W) planar depth in metres; valid means finite and > 0. ``align``:
    ``"none"`` (default: metric depth as predicted; the paper does not say it aligns) or ``"median"``
    (``d_pred`` scaled by ``median(d_gt) / median(d_pred)`` over the valid pixels first, the usual choice for
    relative-depth models). Returns NaN when no pixel is valid in both.
    """
    p = np.asarray(depth_pred, dtype=np.float64)
    g = np.asarray(depth_gt, dtype=np.float64)
    if p.shape != g.shape:
        raise RotenvInputError(f"depth maps differ in shape: {p.shape} vs {g.shape}")
    if align not in ("none", "median"):
        raise RotenvInputError(f"align must be 'none' or 'median', got {align!r}")
    valid = _valid_depth(p) & _valid_depth(g)
    if not valid.any():
        return float("nan")
    pv, gv = p[valid], g[valid]
    if align == "median":
        pv = pv * (np.median(gv) / np.median(pv))
    return float(np.mean(np.abs(pv - gv) / gv))


def normals_from_point_map(points: np.ndarray) -> np.ndarray:
    """Unit surface normals (H, W, 3) of a camera-frame point map (H, W, 3), oriented towards the camera.

    Central differences: ``n = (P[v, u+1] - P[v, u-1]) x (P[v+1, u] - P[v-1, u])``, normalised, flipped so
    that ``n . P[v, u] <= 0`` (pointing to the camera centre at the origin). NaN where undefined: the image
    border, pixels where the centre or any of the four neighbours is invalid (non-finite or ``z <= 0``), and
    degenerate (zero-length) cross products. No depth-discontinuity test is made: a pixel on an occlusion
    edge with valid neighbours gets the normal of the bridging surface.
    """
    P = np.asarray(points)
    if P.ndim != 3 or P.shape[2] != 3:
        raise RotenvInputError(f"points must be an (H, W, 3) point map, got shape {P.shape}")
    P = P.astype(np.float64, copy=False)  # component-wise maths: np.cross on (H, W, 3) is several times slower
    H, W, _ = P.shape
    out = np.full((H, W, 3), np.nan)
    if H < 3 or W < 3:
        return out
    valid = np.all(np.isfinite(P), axis=2) & (np.nan_to_num(P[..., 2], nan=0.0) > 0)
    ok = valid[1:-1, 1:-1] & valid[1:-1, 2:] & valid[1:-1, :-2] & valid[2:, 1:-1] & valid[:-2, 1:-1]
    du = [P[1:-1, 2:, k] - P[1:-1, :-2, k] for k in range(3)]
    dv = [P[2:, 1:-1, k] - P[:-2, 1:-1, k] for k in range(3)]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        nx = du[1] * dv[2] - du[2] * dv[1]
        ny = du[2] * dv[0] - du[0] * dv[2]
        nz = du[0] * dv[1] - du[1] * dv[0]
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        facing = nx * P[1:-1, 1:-1, 0] + ny * P[1:-1, 1:-1, 1] + nz * P[1:-1, 1:-1, 2]
        scale = np.where(facing > 0, -1.0, 1.0) / norm
    ok &= np.isfinite(norm) & (norm > 0)
    scale[~ok] = np.nan
    out[1:-1, 1:-1, 0] = nx * scale
    out[1:-1, 1:-1, 1] = ny * scale
    out[1:-1, 1:-1, 2] = nz * scale
    return out


def normal_angle_error_deg(
    points_pred: np.ndarray, points_gt: np.ndarray, mask: np.ndarray | None = None
) -> float:
    """Mean angle (degrees) between the normals of two point maps (H, W, 3) over pixels valid in both.

    Normals come from :func:`normals_from_point_map` (both oriented towards the camera; the angle, in
    [0, 180], is :func:`rotenv.so3.vector_angle_deg`, accurate near 0); pixels where either normal is undefined, or outside the optional
    boolean ``mask`` (H, W), are skipped. Scale-invariant in the predicted map. This is our reading of the
    paper's "normal-based depth error". Returns NaN when no pixel is valid.
    """
    a = np.asarray(points_pred)
    b = np.asarray(points_gt)
    if a.shape != b.shape:
        raise RotenvInputError(f"point maps differ in shape: {a.shape} vs {b.shape}")
    na, nb = normals_from_point_map(a), normals_from_point_map(b)
    valid = np.all(np.isfinite(na), axis=2) & np.all(np.isfinite(nb), axis=2)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != valid.shape:
            raise RotenvInputError(f"mask must be (H, W) = {valid.shape}, got {m.shape}")
        valid &= m
    if not valid.any():
        return float("nan")
    return float(np.mean(so3.vector_angle_deg(na[valid].astype(np.float64), nb[valid].astype(np.float64))))
