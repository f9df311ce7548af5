"""Accuracy against the truth for a benchmark's records: BOP's symmetry-aware pose errors (MSSD, MSPD) of every
object of a view, in process (the env knows the true poses and meshes).

The estimate is the layout ``(layout_R, layout_t)`` (and ``(gar_R, layout_t)`` after GAR) in the current
camera frame; the truth is :attr:`env.last_truth` (``R_cam_obj``, ``t_cam_obj``) and the model is the canonical
mesh at its true size in mm, with the symmetries its object declares (``none``, ``z2``, ``axial_z``; as
:func:`rotenv.io.bop.model_info` writes them for a BOP export). The model points are the mesh's vertices:
MSSD's point distance ``|(R_e - R_g) x + t_e - t_g|`` is convex in ``x``, so its largest value over the
surface lies on a vertex and the vertices give the exact surface MSSD (MSPD, a projection, is close to it).
A scale error is not a pose error (BOP has none): it is the records' ``scale_drift``.
"""
from __future__ import annotations

import numpy as np

from rotenv.io import bop
from rotenv.metrics import pose_error as pe

#: the record columns this adds (per object; NaN where the object has no estimate)
POSE_COLUMNS = ("mssd_mm", "mspd_px", "gar_mssd_mm", "gar_mspd_px", "diameter_mm")

_MODELS: dict = {}  # per process: (object name, scale, vertex count) -> (points mm, symmetries, diameter mm)


def _model(o) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], float]:
    v = np.asarray(o.canonical_mesh.vertices, dtype=np.float64)
    key = (o.name, float(o.scale_m), len(v), float(v.sum()))
    if key not in _MODELS:
        pts = v * float(o.scale_m) * bop.MM_PER_M
        info = bop.model_info(pts, o.symmetry)
        _MODELS[key] = (pts, pe.symmetry_transformations(info), float(info["diameter"]))
    return _MODELS[key]


def pose_error_columns(env, info: dict) -> dict[str, np.ndarray]:
    """Per object slot of the view just stepped (``info`` of ``env.step``): :data:`POSE_COLUMNS` as (n_slots,)
    arrays, NaN where the object is not valid or has no layout (a failed reconstruction)."""
    n = len(info["object_names"])
    out = {k: np.full(n, np.nan) for k in POSE_COLUMNS}
    K = np.asarray(env.intrinsics.K, dtype=np.float64)
    truth = env.last_truth
    for i, o in enumerate(truth):
        pts, syms, diameter = _model(o)
        out["diameter_mm"][i] = diameter
        if not bool(info["valid"][i]):
            continue
        t_gt = np.asarray(o.t_cam_obj, dtype=np.float64) * bop.MM_PER_M
        t_est = np.asarray(info["layout_t"][i], dtype=np.float64) * bop.MM_PER_M
        for prefix, R in (("", info["layout_R"][i]), ("gar_", info["gar_R"][i])):
            R = np.asarray(R, dtype=np.float64)
            if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t_est))):
                continue
            out[f"{prefix}mssd_mm"][i] = pe.mssd(R, t_est, o.R_cam_obj, t_gt, pts, syms)
            out[f"{prefix}mspd_px"][i] = pe.mspd(R, t_est, o.R_cam_obj, t_gt, K, pts, syms)
    return out


__all__ = ["POSE_COLUMNS", "pose_error_columns"]
