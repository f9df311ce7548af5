"""BOP's own pose errors of a results table on an export, and the BOP 2019 average recalls (``docs/bop.md``).

Per annotated instance of every image (``scene_gt.json``): ``re`` (deg), ``te`` (mm), ADD and ADD-S (mm),
MSSD (mm), MSPD (px) and VSD (one per tau; the depth renders of the model at the estimated and the true pose
come from :func:`rotenv.sim.raster.rasterize_depth`, the test depth is the exported ``depth/``), from
:mod:`rotenv.metrics.pose_error` with the models' symmetries (``models_info.json``, continuous ones
discretised with BOP's ``max_sym_disc_step`` 0.01) and the points of ``models_eval/`` (``models/`` where an
export has none), as ``scripts/eval_calc_errors.py`` does. The targets are ``test_targets_bop19.json``
(instances with ``visib_fract >= 0.1``; computed from ``scene_gt_info.json`` where the file is missing); a
target without an estimate counts as not correct. Of several estimates for one object and image the highest
``score`` counts (the reader keeps it), which is BOP 2019's ``n_top = inst_count`` for one instance per object.

A reconstruction result's pose is ``(R, 1000 t_m)`` for the model (the model is the canonical mesh at the
object's true size, so a perfect result is the true pose); its scale ``s_m`` is rotenv's metrics' business.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from rotenv.io import bop
from rotenv.metrics import pose_error as pe

#: the per-instance columns of ``bop_errors.csv`` (vsd_* per tau of pose_error.VSD_TAUS)
COLUMNS = ("scene_id", "im_id", "obj_id", "gt_idx", "visib_fract", "target", "estimated", "score", "re_deg",
           "te_mm", "add_mm", "adi_mm", "mssd_mm", "mspd_px", *(f"vsd_{t:.2f}" for t in pe.VSD_TAUS))


def _load_pts(views: Path, obj_id: int):
    import trimesh

    for sub in ("models_eval", "models"):
        p = views / sub / f"obj_{obj_id:06d}.ply"
        if p.is_file():
            m = trimesh.load(p, process=False, force="mesh")
            return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces)
    raise bop.BopFormatError(f"{views / 'models'}: no model file for obj_id {obj_id}")


def _targets(views: Path, scenes: list[dict]) -> set[tuple[int, int, int]]:
    p = views / "test_targets_bop19.json"
    if p.is_file():
        return {(int(t["scene_id"]), int(t["im_id"]), int(t["obj_id"])) for t in json.loads(p.read_text())}
    out = set()
    for s in scenes:
        d = views / s["path"]
        gts = bop._load_json(d / "scene_gt.json", "per-image object poses")
        infos = bop._load_json(d / "scene_gt_info.json", "per-image visible fractions")
        for im, objs in gts.items():
            out |= {(int(s["scene_id"]), int(im), int(g["obj_id"])) for g, gi in zip(objs, infos[im])
                    if gi["visib_fract"] >= 0.1}
    return out


def bop_errors(table: dict, views_dir: str | Path, scenes: list[dict], vsd: bool = True) -> list[dict]:
    """One row per annotated instance (columns :data:`COLUMNS`; errors NaN without an estimate) for the
    results ``table`` (``(scene_id, im_id, obj_id) -> ImportedResult``, ``t_m`` metres) on the export's
    ``scenes`` (``rotenv_export.json``'s list)."""
    views = Path(views_dir)
    models = bop.read_models(views / "models")
    targets = _targets(views, scenes)
    pts, syms, meshes = {}, {}, {}
    rows = []
    for s in scenes:
        sid, d = int(s["scene_id"]), views / s["path"]
        cams = bop._load_json(d / "scene_camera.json", "per-image cam_K, depth_scale")
        gts = bop._load_json(d / "scene_gt.json", "per-image object poses")
        infos = bop._load_json(d / "scene_gt_info.json", "per-image visible fractions")
        for im in sorted(gts, key=int):
            K = np.asarray(cams[im]["cam_K"], dtype=np.float64).reshape(3, 3)
            depth_mm = None
            for j, g in enumerate(gts[im]):
                oid = int(g["obj_id"])
                key = (sid, int(im), oid)
                if oid not in pts:
                    pts[oid] = _load_pts(views, oid)[0]
                    syms[oid] = pe.symmetry_transformations(models[oid].info, pe.MAX_SYM_DISC_STEP)
                row = {"scene_id": sid, "im_id": int(im), "obj_id": oid, "gt_idx": j,
                       "visib_fract": float(infos[im][j]["visib_fract"]), "target": key in targets}
                r = table.get(key)
                row["estimated"] = r is not None
                nan = dict.fromkeys(COLUMNS[7:], math.nan)
                if r is None:
                    rows.append({**row, **nan})
                    continue
                R_g = np.asarray(g["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
                t_g = np.asarray(g["cam_t_m2c"], dtype=np.float64)
                R_e, t_e = np.asarray(r.R, np.float64), np.asarray(r.t_m, np.float64) * bop.MM_PER_M
                P = pts[oid]
                row.update(score=float(r.score), re_deg=pe.re_deg(R_e, R_g), te_mm=pe.te(t_e, t_g),
                           add_mm=pe.add(R_e, t_e, R_g, t_g, P), adi_mm=pe.adi(R_e, t_e, R_g, t_g, P),
                           mssd_mm=pe.mssd(R_e, t_e, R_g, t_g, P, syms[oid]),
                           mspd_px=pe.mspd(R_e, t_e, R_g, t_g, K, P, syms[oid]))
                if vsd:
                    if depth_mm is None:
                        depth_mm = _depth_mm(d, int(im), float(cams[im].get("depth_scale", 1.0)))
                    row.update(zip(COLUMNS[14:], _vsd(views, oid, meshes, R_e, t_e, R_g, t_g, K, depth_mm,
                                                      models[oid].info["diameter"])))
                else:
                    row.update({c: math.nan for c in COLUMNS[14:]})
                rows.append(row)
    return rows


def _depth_mm(d: Path, im_id: int, scale: float) -> np.ndarray:
    import cv2

    return bop._read_png(d / "depth" / f"{im_id:06d}.png", cv2.IMREAD_UNCHANGED).astype(np.float64) * scale


def _vsd(views, oid, meshes, R_e, t_e, R_g, t_g, K, depth_mm, diameter) -> np.ndarray:
    from rotenv.sim.raster import rasterize_depth

    if oid not in meshes:
        import trimesh

        m = trimesh.load(views / "models" / f"obj_{oid:06d}.ply", process=False, force="mesh")
        meshes[oid] = (np.asarray(m.vertices, np.float64), np.asarray(m.faces))
    V, F = meshes[oid]
    shape = depth_mm.shape
    d_e = rasterize_depth(V @ R_e.T + t_e, F, K, shape)
    d_g = rasterize_depth(V @ R_g.T + t_g, F, K, shape)
    return pe.vsd(d_e, d_g, depth_mm, K, pe.VSD_DELTA_MM, pe.VSD_TAUS, diameter)


def bop19_scores(rows: list[dict], models: dict, image_width_px: int) -> dict:
    """The BOP 2019 recalls over the target rows: per threshold and averaged (``ar_mssd``, ``ar_mspd``,
    ``ar_vsd`` (None without VSD), ``ar`` = their mean, None without VSD), and the older ADD(-S) recall at
    0.1 of the diameter (ADD-S for objects with a declared symmetry)."""
    t = [r for r in rows if r["target"]]
    diam = np.array([models[r["obj_id"]].info["diameter"] for r in t], dtype=np.float64)
    col = lambda c: np.array([r[c] for r in t], dtype=np.float64)  # noqa: E731
    r_mssd = pe.mssd_recalls(col("mssd_mm"), diam)
    r_mspd = pe.mspd_recalls(col("mspd_px"), float(image_width_px))
    est = [r for r in t if r["estimated"]]
    has_vsd = bool(est) and not any(math.isnan(r["vsd_0.05"]) for r in est)
    r_vsd = pe.vsd_recalls(np.array([[r[c] for c in COLUMNS[14:]] for r in t], dtype=np.float64).reshape(len(t), -1)) \
        if has_vsd else None
    sym = np.array([bool(models[r["obj_id"]].info.get("symmetries_discrete")
                         or models[r["obj_id"]].info.get("symmetries_continuous")) for r in t], dtype=bool)
    add_s = np.where(sym, col("adi_mm"), col("add_mm")) if t else np.zeros(0)
    ar_mssd, ar_mspd = pe.average_recall(r_mssd), pe.average_recall(r_mspd)
    ar_vsd = pe.average_recall(r_vsd) if r_vsd is not None else None
    return {"n_targets": len(t), "n_estimated": len(est), "image_width_px": int(image_width_px),
            "ar": pe.ar_bop19(ar_vsd, ar_mssd, ar_mspd), "ar_vsd": ar_vsd, "ar_mssd": ar_mssd, "ar_mspd": ar_mspd,
            "recalls_mssd": r_mssd.tolist(), "recalls_mspd": r_mspd.tolist(),
            "recalls_vsd": r_vsd.tolist() if r_vsd is not None else None,
            "add_s_recall_0.1d": float(pe.recalls(add_s / np.maximum(diam, 1e-12), [0.1])[0]) if t else math.nan,
            "median_re_deg": _median(col("re_deg")), "median_te_mm": _median(col("te_mm")),
            "median_mssd_mm": _median(col("mssd_mm")), "median_mspd_px": _median(col("mspd_px"))}


def _median(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else None


def write_errors_csv(rows: list[dict], path: Path) -> Path:
    """``bop_errors.csv``: :data:`COLUMNS`, one row per annotated instance."""
    with Path(path).open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(COLUMNS))
        w.writeheader()
        w.writerows(rows)
    return Path(path)


def _fmt(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def markdown(scores: dict) -> str:
    """The BOP 2019 table for ``summary.md``."""
    s = scores
    lines = ["", "## BOP 2019 pose errors (bop_toolkit's definitions; `bop_errors.csv` per instance)", "",
             f"{s['n_targets']} targets (visib_fract >= 0.1), {s['n_estimated']} with an estimate; MSSD thresholds "
             f"0.05..0.50 x diameter, MSPD 5..50 px x {s['image_width_px']}/640, VSD delta 15 mm, tau 0.05..0.50.", "",
             "| AR_BOP19 | AR_VSD | AR_MSSD | AR_MSPD | ADD(-S) 0.1d | median re (deg) | median te (mm) | "
             "median MSSD (mm) | median MSPD (px) |",
             "|---|---|---|---|---|---|---|---|---|",
             "| " + " | ".join(_fmt(s[k]) for k in ("ar", "ar_vsd", "ar_mssd", "ar_mspd", "add_s_recall_0.1d",
                                                    "median_re_deg", "median_te_mm", "median_mssd_mm",
                                                    "median_mspd_px")) + " |", ""]
    return "\n".join(lines)


__all__ = ["COLUMNS", "bop19_scores", "bop_errors", "markdown", "write_errors_csv"]
