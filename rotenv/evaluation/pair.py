"""Compare a view's reconstruction with the reference view's, after undoing the known camera motion.

Per object (definitions in ``docs/metrics.md``), with ``x_cur = R_a x_ref + t_a`` the known camera motion:
``icp_c_deg``, ``rot_err_deg``, ``trans_drift``, ``scale_drift`` for the layout and the same four for the
GAR-refined layout (``gar_*``; GAR keeps t and s, so its translation/scale drifts equal the layout's).
Scene level: ``pen_rate`` of the current reconstruction, ``pen_rate_ref`` of the reference one, over the
same set of pair-valid objects, and their difference ``pen_rate_delta`` (and ``gar_*`` versions).
"""
from __future__ import annotations

import time

import numpy as np

from rotenv import so3
from rotenv.camera import backproject
from rotenv.metrics import layout as lm
from rotenv.metrics.canonical import rot_can_deg
from rotenv.metrics.mde import abs_rel, normal_angle_error_deg, sc_niod
from rotenv.metrics.propagation import CHANNELS, layout_relative, mde_relative, relative_channels
from rotenv.metrics.physics import DEFAULT_PEN_THRESHOLD, pen_rate
from rotenv.metrics.pointcloud import bbox_diagonal, subsample
from rotenv.observation import ObjectTruth, PointMap
from rotenv.pipeline.pipeline import ViewResult

PER_OBJECT_METRICS = ("icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift")
GAR_METRICS = tuple(f"gar_{k}" for k in PER_OBJECT_METRICS)
#: accuracy against the simulator's ground truth in the current view (not a cross-view quantity): the angle
#: between the predicted and the true upright axis (R e_z), which symmetric objects do not make ambiguous
ACCURACY_METRICS = ("tilt_err_deg", "gar_tilt_err_deg")
#: canonical-mesh stability (paper Eq. 6)
CANONICAL_METRICS = ("rot_can_deg",)
#: MDE side (object point clouds), computed when the depth source is not ground truth (or on request):
#: SC-nIoD and the matched propagation channels of the MDE (``mde_*``) and layout (``lay_*``) sides
MDE_OBJECT_METRICS = ("sc_niod",) + tuple(f"mde_{c}" for c in CHANNELS) + tuple(f"lay_{c}" for c in CHANNELS)
#: MDE scene level: AbsRel and normal-angle error of the point map against the rendered ground truth
MDE_SCENE_METRICS = ("abs_rel", "abs_rel_ref", "abs_rel_delta", "normal_err_deg", "normal_err_ref_deg",
                     "normal_err_delta_deg")
#: SC-nIoD: the Sim(3) alignment runs on 2000 points per cloud, the Chamfer distance on all (<= 20000):
#: its ground-truth-depth floor (two discrete samplings of one surface) grows as the clouds thin out
SC_NIOD_ALIGN_POINTS = 2000
OBJECT_METRICS = PER_OBJECT_METRICS + GAR_METRICS + ACCURACY_METRICS + CANONICAL_METRICS + MDE_OBJECT_METRICS
#: per view: the angle (deg) between the gravity cue GAR used and the true gravity (0 for gravity="gt"; NaN
#: when the truth is unknown or the estimate failed)
VIEW_METRICS = ("gravity_err_deg",)
SCENE_METRICS = ("pen_rate", "pen_rate_ref", "pen_rate_delta", "gar_pen_rate", "gar_pen_rate_ref", "gar_pen_rate_delta")


#: points per cloud for the ICP-based metrics (ICP-C, Rot_can). The same indices are drawn from both views'
#: clouds (equal lengths, same seed), so corresponding canonical samples stay paired.
ICP_POINTS = 300


def _icp_sub(points: np.ndarray) -> np.ndarray:
    return subsample(points, ICP_POINTS, seed=0)


def _mde_pair(out: dict, i: int, a, b, R_cur_ref, t_cur_ref, L_layout: float) -> None:
    """SC-nIoD of the object's observed point clouds and the matched MDE / layout channels (Eq. 8)."""
    P0 = a.segment_points
    Pa0 = lm.to_reference_frame(b.segment_points, R_cur_ref, t_cur_ref)
    out["sc_niod"][i], A = sc_niod(P0, Pa0, align_points=SC_NIOD_ALIGN_POINTS)
    mde_ch = relative_channels(*mde_relative(A), bbox_diagonal(P0), center=P0.mean(axis=0))
    R_a_in_ref = R_cur_ref.T @ b.recon.R
    t_a_in_ref = lm.to_reference_frame(b.recon.t[None], R_cur_ref, t_cur_ref)[0]
    lay_ch = relative_channels(*layout_relative(a.recon.R, a.recon.t, a.recon.s, R_a_in_ref, t_a_in_ref, b.recon.s),
                               L_layout, center=a.recon.t)
    for c in CHANNELS:
        out[f"mde_{c}"][i] = mde_ch[c]
        out[f"lay_{c}"][i] = lay_ch[c]


def gravity_error_deg(g_used: np.ndarray | None, g_true: np.ndarray | None) -> float:
    """Angle (deg) between the gravity cue GAR used and the true gravity; NaN when either is unknown."""
    if g_used is None or g_true is None or not (np.isfinite(g_used).all() and np.isfinite(g_true).all()):
        return float("nan")
    return float(so3.vector_angle_deg(g_used, g_true))


def tilt_error_deg(R_pred: np.ndarray, R_true: np.ndarray) -> float:
    """Angle (deg) between the predicted and the true upright axis, both ``R @ e_z`` in one camera frame."""
    return so3.vector_angle_deg(R_pred[:, 2], R_true[:, 2])


def scene_depth_errors(point_map: PointMap, depth_gt_m: np.ndarray, K: np.ndarray) -> tuple[float, float]:
    """Scene-level MDE metrics of one view against ground truth: AbsRel of the point map's depth (aligned by
    the median ratio first when the point map is not metric) and the mean normal-angle error (deg) between
    the point map's own points (made with its ``K_used``) and the true depth back-projected with the camera's
    ``K`` (3, 3)."""
    return (abs_rel(point_map.depth_m, depth_gt_m, align="none" if point_map.is_metric else "median"),
            normal_angle_error_deg(point_map.points_cam, backproject(depth_gt_m, K)))


def compare_views(ref: ViewResult, cur: ViewResult, pair_visible: np.ndarray, R_cur_ref: np.ndarray,
                  t_cur_ref: np.ndarray, n_slots: int, truth_cur: tuple[ObjectTruth, ...] = (),
                  pen_threshold: float = DEFAULT_PEN_THRESHOLD, ref_pen_cache: dict | None = None,
                  mde: bool = False) -> dict:
    """Metrics over ``n_slots`` object slots (arrays padded with NaN / False beyond the scene's objects).

    ``pair_visible`` (N,) bool: the visibility filter's verdict for each of the scene's N objects.
    ``truth_cur``: the simulator's truth per object in the current view (from the env, never through the
    pipeline), for the accuracy metrics (``tilt_err_deg``); empty when there is none (real recordings).
    ``ref_pen_cache``: a dict kept for one episode; the reference view's PenRate over a given object subset
    is computed once."""
    cache = {} if ref_pen_cache is None else ref_pen_cache
    t0 = time.perf_counter()
    n = len(cur.objects)
    out = {k: np.full(n_slots, np.nan) for k in OBJECT_METRICS}
    valid = np.zeros(n_slots, dtype=bool)
    for i in range(n):
        a, b = ref.objects[i], cur.objects[i]
        if not (pair_visible[i] and a.ok and b.ok):
            continue
        valid[i] = True
        X0 = a.camera_points()
        L = bbox_diagonal(X0)
        Xa0 = lm.to_reference_frame(b.camera_points(), R_cur_ref, t_cur_ref)
        # turns about the reference shape's axes of revolution are not counted (invisible to the study's ICP
        # between independently predicted meshes; see docs/metrics.md)
        axes = list(a.revolution_axes)
        out["icp_c_deg"][i] = lm.icp_c_deg(_icp_sub(X0), _icp_sub(Xa0), symmetry_axes=a.recon.R[:, axes].T)
        out["rot_err_deg"][i] = lm.rot_err_deg(a.recon.R, b.recon.R, R_cur_ref)
        out["trans_drift"][i] = lm.trans_drift(a.recon.t, b.recon.t, R_cur_ref, L, t_cur_ref)
        out["scale_drift"][i] = lm.scale_drift(a.recon.s, b.recon.s)
        # identical canonical samples (oracle, prior_bias: one mesh in both views): ICP from identity is exact
        out["rot_can_deg"][i] = (0.0 if a.canonical_points is b.canonical_points else
                                 rot_can_deg(_icp_sub(a.canonical_points), _icp_sub(b.canonical_points),
                                             symmetry_axes=np.eye(3)[axes]))
        if mde and len(a.observed_points) >= 10 and len(b.observed_points) >= 10:
            _mde_pair(out, i, a, b, R_cur_ref, t_cur_ref, L)
        if truth_cur:
            out["tilt_err_deg"][i] = tilt_error_deg(b.recon.R, truth_cur[i].R_cam_obj)
            if b.gar_R is not None:
                out["gar_tilt_err_deg"][i] = tilt_error_deg(b.gar_R, truth_cur[i].R_cam_obj)
        if a.gar_R is not None and b.gar_R is not None:
            G0 = a.camera_points(a.gar_R)
            Ga0 = lm.to_reference_frame(b.camera_points(b.gar_R), R_cur_ref, t_cur_ref)
            out["gar_icp_c_deg"][i] = lm.icp_c_deg(_icp_sub(G0), _icp_sub(Ga0), symmetry_axes=a.gar_R[:, axes].T)
            out["gar_rot_err_deg"][i] = lm.rot_err_deg(a.gar_R, b.gar_R, R_cur_ref)
            out["gar_trans_drift"][i] = out["trans_drift"][i]
            out["gar_scale_drift"][i] = out["scale_drift"][i]
    t1 = time.perf_counter()

    idx = np.flatnonzero(valid[:n])
    scene = {k: np.nan for k in SCENE_METRICS}
    if len(idx) >= 2:
        scene["pen_rate"] = pen_rate([cur.objects[i].hull_in_camera() for i in idx], pen_threshold)
        key = (tuple(idx), pen_threshold)
        if key not in cache:
            cache[key] = (pen_rate([ref.objects[i].hull_in_camera() for i in idx], pen_threshold),
                          pen_rate([ref.objects[i].hull_in_camera(ref.objects[i].gar_R) for i in idx], pen_threshold)
                          if all(ref.objects[i].gar_R is not None for i in idx) else np.nan)
        scene["pen_rate_ref"] = cache[key][0]
        scene["pen_rate_delta"] = scene["pen_rate"] - scene["pen_rate_ref"]
        if all(cur.objects[i].gar_R is not None for i in idx):
            scene["gar_pen_rate"] = pen_rate([cur.objects[i].hull_in_camera(cur.objects[i].gar_R) for i in idx],
                                             pen_threshold)
            scene["gar_pen_rate_ref"] = cache[key][1]
            scene["gar_pen_rate_delta"] = scene["gar_pen_rate"] - scene["gar_pen_rate_ref"]
    t2 = time.perf_counter()
    return {"valid": valid, **out, **{k: float(v) for k, v in scene.items()},
            "_timings_ms": {"layout_metrics": 1e3 * (t1 - t0), "penetration": 1e3 * (t2 - t1)}}
