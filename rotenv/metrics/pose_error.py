"""BOP pose errors and the BOP 2019 recalls (pure functions).

The errors of the BOP toolkit (github thodan/bop_toolkit, ``bop_toolkit_lib/pose_error.py``; Hodan, Michel et
al., "BOP: Benchmark for 6D Object Pose Estimation", ECCV'18) and its symmetry transformations
(``bop_toolkit_lib/misc.py`` ``get_symmetry_transformations``), written here from their definitions (the
toolkit is not on the package index).

Conventions, as in BOP: a pose ``(R, t)`` maps model points to the camera, ``x_cam = R @ x_model + t``;
``R`` (3, 3), ``t`` (3,); model points ``pts`` (N, 3) in the model frame. Lengths come out in the unit of
``t`` and ``pts`` (BOP: mm; keep the two in one unit); ``K`` (3, 3) maps the OpenCV camera frame to pixels.
A symmetry ``(R_s, t_s)`` is a model -> model map under which the object looks the same: the pose
``(R_gt R_s, R_gt t_s + t_gt)`` is as true as ``(R_gt, t_gt)``.

BOP 2019 (``scripts/eval_bop19_pose.py``, ``scripts/eval_calc_scores.py``, ``bop_toolkit_lib/pose_matching.py``):
an estimate is correct under threshold ``th`` when ``error < th`` (strictly); MSSD thresholds are
0.05..0.50 of the object diameter, MSPD thresholds 5..50 px scaled by ``image width / 640``, VSD
thresholds 0.05..0.50 for each ``tau`` in 0.05..0.50 of the diameter (``delta`` 15 mm). A recall is the
fraction of targets with a correct estimate (a target without an estimate is not correct), an average recall
the mean over the thresholds, and ``AR_BOP19 = mean(AR_VSD, AR_MSSD, AR_MSPD)``.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: BOP 2019 correctness thresholds: MSSD as fractions of the diameter, MSPD in px at an image width of 640
MSSD_THRESHOLDS = np.arange(0.05, 0.51, 0.05)
MSPD_THRESHOLDS_PX = np.arange(5.0, 51.0, 5.0)
#: VSD: misalignment tolerances tau (fractions of the diameter) and correctness thresholds; delta in mm
VSD_TAUS = np.arange(0.05, 0.51, 0.05)
VSD_THRESHOLDS = np.arange(0.05, 0.51, 0.05)
VSD_DELTA_MM = 15.0
#: BOP's discretisation of continuous symmetries: the farthest vertex moves at most this fraction of the diameter
MAX_SYM_DISC_STEP = 0.01


def axis_angle_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``angle_rad`` about ``axis`` (3,), right-handed (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    S = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * S + (1.0 - np.cos(angle_rad)) * (S @ S)


def symmetry_transformations(model_info: dict, max_sym_disc_step: float = MAX_SYM_DISC_STEP
                             ) -> tuple[np.ndarray, np.ndarray]:
    """The symmetries of a ``models_info.json`` entry, as BOP's ``get_symmetry_transformations``:
    ``(R (S, 3, 3), t (S, 3))`` in the entry's unit (mm), the identity first.

    ``symmetries_discrete``: 4x4 row-wise model -> model transforms; ``symmetries_continuous``: ``{axis,
    offset}``, discretised into ``ceil(pi / max_sym_disc_step)`` rotations about the axis through ``offset``
    (``t = offset - R offset``). Every discrete one (and the identity) is combined with every continuous step:
    ``R = R_c R_d``, ``t = R_c t_d + t_c``."""
    disc = [(np.eye(3), np.zeros(3))]
    for s in model_info.get("symmetries_discrete", []):
        T = np.asarray(s, dtype=np.float64).reshape(4, 4)
        disc.append((T[:3, :3], T[:3, 3]))
    cont = []
    for s in model_info.get("symmetries_continuous", []):
        offset = np.asarray(s["offset"], dtype=np.float64).reshape(3)
        n = int(np.ceil(np.pi / max_sym_disc_step))
        for i in range(n):
            R = axis_angle_matrix(s["axis"], i * 2.0 * np.pi / n)
            cont.append((R, offset - R @ offset))
    pairs = [(Rc @ Rd, Rc @ td + tc) for Rd, td in disc for Rc, tc in cont] if cont else disc
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


def _transform(pts: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.asarray(pts, dtype=np.float64) @ np.asarray(R, dtype=np.float64).T + np.asarray(t, np.float64).reshape(3)


def _project(x_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    p = x_cam @ np.asarray(K, dtype=np.float64).T
    return p[..., :2] / p[..., 2:3]


def re_deg(R_est: np.ndarray, R_gt: np.ndarray) -> float:
    """Rotation error (deg): the angle of ``R_est R_gt^T``, in [0, 180]; symmetry-blind, as BOP's ``re``."""
    c = 0.5 * (np.trace(np.asarray(R_est, np.float64) @ np.asarray(R_gt, np.float64).T) - 1.0)
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def te(t_est: np.ndarray, t_gt: np.ndarray) -> float:
    """Translation error ``|t_est - t_gt|`` in the unit of ``t`` (BOP: mm), as BOP's ``te``."""
    return float(np.linalg.norm(np.asarray(t_est, np.float64).reshape(3) - np.asarray(t_gt, np.float64).reshape(3)))


def add(R_est, t_est, R_gt, t_gt, pts: np.ndarray) -> float:
    """ADD (Hinterstoisser et al. ACCV'12): mean distance of corresponding model points, unit of ``pts``."""
    return float(np.linalg.norm(_transform(pts, R_est, t_est) - _transform(pts, R_gt, t_gt), axis=1).mean())


def adi(R_est, t_est, R_gt, t_gt, pts: np.ndarray) -> float:
    """ADD-S / ADI: mean distance from each model point at the true pose to the nearest model point at the
    estimated pose, unit of ``pts``."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(_transform(pts, R_est, t_est)).query(_transform(pts, R_gt, t_gt), k=1)
    return float(np.mean(d))


def _sym_poses(R_gt, t_gt, syms):
    R_s, t_s = syms
    R_gt, t_gt = np.asarray(R_gt, np.float64), np.asarray(t_gt, np.float64).reshape(3)
    return R_gt @ R_s, t_s @ R_gt.T + t_gt  # (S, 3, 3), (S, 3)


def _max_over_syms(a: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray, project=None) -> np.ndarray:
    """Per symmetry, the largest distance of ``a`` (N, 2|3) to the points at the symmetric true pose."""
    out = np.empty(len(R_g))
    n = len(pts)
    for i0 in range(0, len(R_g), 32):  # bounded memory: N x 32 x 3 at a time, one matrix product (BLAS)
        R = R_g[i0:i0 + 32]
        x = (pts @ R.reshape(-1, 3).T).reshape(n, len(R), 3) + t_g[None, i0:i0 + 32]
        if project is not None:
            x = project(x)
        d2 = np.square(x - a[:, None, :]).sum(axis=2)  # (N, s)
        out[i0:i0 + 32] = np.sqrt(d2.max(axis=0))
    return out


def _extreme_points(pts: np.ndarray) -> np.ndarray:
    """Indices of the convex hull's vertices of ``pts`` (all points when there are few, or they are flat)."""
    if len(pts) <= 64:
        return np.arange(len(pts))
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(pts).vertices
    except (QhullError, ValueError):
        return np.arange(len(pts))


def _min_of_max(a: np.ndarray, R_g: np.ndarray, t_g: np.ndarray, pts: np.ndarray, project=None) -> float:
    """``min_s max_n |a_n - x_s(pts_n)|``, exactly, by branch and bound: the largest distance over the hull's
    vertices bounds each symmetry's from below (for MSSD it is its value: the distance between two rigid
    motions of a point is convex in the point), so only the symmetries whose bound is below the best value
    found so far are evaluated on all points."""
    idx = _extreme_points(pts)
    lower = _max_over_syms(a[idx], R_g, t_g, pts[idx], project)
    best = np.inf
    for s in np.argsort(lower, kind="stable"):
        if lower[s] >= best:
            break
        best = min(best, float(_max_over_syms(a, R_g[s:s + 1], t_g[s:s + 1], pts, project)[0]))
    return best


def mssd(R_est, t_est, R_gt, t_gt, pts: np.ndarray, syms: tuple[np.ndarray, np.ndarray]) -> float:
    """MSSD: over the symmetries ``syms`` (from :func:`symmetry_transformations`), the least of the largest
    model-point distance between the estimated and the symmetric true pose; unit of ``pts``."""
    pts = np.asarray(pts, dtype=np.float64)
    R_g, t_g = _sym_poses(R_gt, t_gt, syms)
    return _min_of_max(_transform(pts, R_est, t_est), R_g, t_g, pts)


def mspd(R_est, t_est, R_gt, t_gt, K: np.ndarray, pts: np.ndarray, syms: tuple[np.ndarray, np.ndarray]) -> float:
    """MSPD (px): as :func:`mssd` with the distances between the points' projections by ``K``."""
    pts = np.asarray(pts, dtype=np.float64)
    R_g, t_g = _sym_poses(R_gt, t_gt, syms)
    a = _project(_transform(pts, R_est, t_est), K)
    return _min_of_max(a, R_g, t_g, pts, project=lambda x: _project(x, K))


def distance_image(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) distance from the camera centre of each pixel's point, from a depth image (0 = none stays 0);
    pixel ``(u, v)`` at integer coordinates, as BOP's ``misc.depth_im_to_dist_im_fast``."""
    d = np.asarray(depth, dtype=np.float64)
    v, u = np.mgrid[0:d.shape[0], 0:d.shape[1]]
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return d * np.sqrt(x * x + y * y + 1.0)


def vsd(depth_est: np.ndarray, depth_gt: np.ndarray, depth_test: np.ndarray, K: np.ndarray, delta: float,
        taus: Sequence[float], diameter: float | None = None) -> np.ndarray:
    """VSD (Hodan et al. ECCVW'16, BOP's ``vsd`` with the 'step' cost and 'bop19' visibility), one error per
    ``tau``, each in [0, 1].

    ``depth_est``, ``depth_gt``: (H, W) depth renders of the model alone at the estimated and the true pose
    (0 = background); ``depth_test``: the image's depth (0 = no reading, which counts as visible). All depths,
    ``delta`` and ``taus`` in one unit (mm); with ``diameter`` the distances are divided by it (BOP 2019:
    ``taus`` are then fractions of the diameter)."""
    dist_test, dist_gt, dist_est = (distance_image(d, K) for d in (depth_test, depth_gt, depth_est))
    visib_gt = ((dist_gt - dist_test <= delta) | (dist_test == 0)) & (dist_gt > 0)
    visib_est = ((dist_est - dist_test <= delta) | (dist_test == 0)) & (dist_est > 0)
    visib_est |= visib_gt & (dist_est > 0)
    inter, union = visib_gt & visib_est, visib_gt | visib_est
    n_union = int(union.sum())
    if n_union == 0:
        return np.ones(len(taus))
    dists = np.abs(dist_gt[inter] - dist_est[inter])
    if diameter is not None:
        dists = dists / diameter
    n_comp = n_union - int(inter.sum())
    return np.array([(np.sum(dists >= tau) + n_comp) / n_union for tau in taus], dtype=np.float64)


def recalls(errors: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """(T,) fraction of the targets whose error is below each threshold (strictly, as BOP). ``errors`` (N,)
    or (N, T) per-target thresholds; NaN (no estimate) is never correct. An empty set gives NaN."""
    e = np.asarray(errors, dtype=np.float64)
    th = np.asarray(thresholds, dtype=np.float64)
    if e.shape[0] == 0:
        return np.full(th.shape[-1], np.nan)
    e = e[:, None] if e.ndim == 1 else e
    with np.errstate(invalid="ignore"):
        ok = np.nan_to_num(e, nan=np.inf) < th
    return ok.mean(axis=0)


def mssd_recalls(mssd_errors: np.ndarray, diameters: np.ndarray) -> np.ndarray:
    """(10,) BOP 2019 MSSD recalls: error < 0.05..0.50 x each target's diameter (both in one unit, mm)."""
    d = np.asarray(diameters, dtype=np.float64).reshape(-1, 1)
    return recalls(np.asarray(mssd_errors, np.float64).reshape(-1, 1), d * MSSD_THRESHOLDS[None])


def mspd_recalls(mspd_errors_px: np.ndarray, image_widths_px: np.ndarray | float) -> np.ndarray:
    """(10,) BOP 2019 MSPD recalls: error < 5..50 px x image width / 640 (per target or one width)."""
    e = np.asarray(mspd_errors_px, np.float64).reshape(-1, 1)
    w = np.broadcast_to(np.asarray(image_widths_px, np.float64).reshape(-1, 1), e.shape)
    return recalls(e, w / 640.0 * MSPD_THRESHOLDS_PX[None])


def vsd_recalls(vsd_errors: np.ndarray) -> np.ndarray:
    """(T_tau * T_th,) BOP 2019 VSD recalls: ``vsd_errors`` (N, T_tau), one per tau of :data:`VSD_TAUS`;
    correct below each of :data:`VSD_THRESHOLDS`, every (tau, threshold) pair a recall of its own."""
    e = np.asarray(vsd_errors, np.float64)
    return np.concatenate([recalls(e[:, k], VSD_THRESHOLDS) for k in range(e.shape[1])])


def average_recall(r: np.ndarray) -> float:
    """The mean of the recalls (NaN when there were no targets)."""
    r = np.asarray(r, dtype=np.float64)
    return float(r.mean()) if r.size and not np.isnan(r).any() else float("nan")


def ar_bop19(ar_vsd: float | None, ar_mssd: float, ar_mspd: float) -> float | None:
    """``AR_BOP19 = mean(AR_VSD, AR_MSSD, AR_MSPD)``; None without VSD (BOP defines no two-term mean)."""
    if ar_vsd is None:
        return None
    return float(np.mean([ar_vsd, ar_mssd, ar_mspd]))


__all__ = ["MAX_SYM_DISC_STEP", "MSPD_THRESHOLDS_PX", "MSSD_THRESHOLDS", "VSD_DELTA_MM", "VSD_TAUS", "VSD_THRESHOLDS",
           "add", "adi", "ar_bop19", "average_recall", "axis_angle_matrix", "distance_image", "mspd", "mspd_recalls",
           "mssd", "mssd_recalls", "re_deg", "recalls", "symmetry_transformations", "te", "vsd", "vsd_recalls"]
