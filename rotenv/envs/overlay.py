"""Draw reconstructed layouts over the wrist view: the reference layout carried into the current view
(green), the current layout (red) and the GAR-refined one (blue). Outlines are the canonical meshes'
bounding boxes placed by each layout; for a consistent reconstruction green and red coincide. The frame of
``render()`` (:func:`overlay_frame`) carries a legend in its bottom-left corner."""
from __future__ import annotations

import itertools

import cv2
import numpy as np

from rotenv.camera import project
from rotenv.viz import layers as L
from rotenv.viz.legend import draw_legend

_EDGES = [(a, b) for a, b in itertools.combinations(range(8), 2) if bin(a ^ b).count("1") == 1]
GREEN, RED, BLUE = L.REFERENCE.rgb, L.CURRENT.rgb, L.GAR.rgb
GREY = L.INVALID.rgb


def _corners(obj, R=None) -> np.ndarray:
    lo, hi = obj.recon.canonical_mesh.bounds
    c = np.array([[hi[0] if k & 1 else lo[0], hi[1] if k & 2 else lo[1], hi[2] if k & 4 else lo[2]] for k in range(8)])
    R = obj.recon.R if R is None else R
    return obj.recon.s * c @ R.T + obj.recon.t


def _draw_box(img: np.ndarray, pts_cam: np.ndarray, K: np.ndarray, colour, thickness: int) -> None:
    if np.any(pts_cam[:, 2] <= 1e-3):
        return
    uv = project(pts_cam, K)
    for a, b in _EDGES:
        p, q = tuple(np.round(uv[a]).astype(int)), tuple(np.round(uv[b]).astype(int))
        cv2.line(img, p, q, colour, thickness, cv2.LINE_AA)


def draw_layouts(rgb: np.ndarray, K: np.ndarray, ref, cur, R_cur_ref: np.ndarray, t_cur_ref: np.ndarray,
                 valid: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 copy of ``rgb`` with outlines; ``ref``/``cur`` are pipeline ViewResults (ref may be None)."""
    img = np.ascontiguousarray(rgb.copy())
    th = max(1, round(img.shape[0] / 240))
    for i, o in enumerate(cur.objects):
        if not o.ok:
            continue
        if ref is not None and ref.objects[i].ok:
            _draw_box(img, _corners(ref.objects[i]) @ R_cur_ref.T + t_cur_ref, K, GREEN, th)
        if o.gar_R is not None:
            _draw_box(img, _corners(o, o.gar_R), K, BLUE, th)
        _draw_box(img, _corners(o), K, RED if (i < len(valid) and valid[i]) else GREY, th)
    return img


def overlay_frame(rgb: np.ndarray | None, K: np.ndarray, ref_view, last_pair: dict | None,
                  ref_visible: np.ndarray) -> np.ndarray | None:
    """``render()``'s frame: the reference layouts on the reference view after ``reset``, then the current
    view's layouts next to the reference ones carried by the known camera motion (``last_pair``: ``ref``,
    ``cur``, ``R_cur_ref``, ``t_cur_ref``, ``valid``)."""
    if rgb is None:
        return None
    if last_pair is None:
        img = draw_layouts(rgb, K, None, ref_view, np.eye(3), np.zeros(3), ref_visible)
        return draw_legend(img, legend_entries(ref_view, None, ref_visible), corner="bottom-left")
    o = last_pair
    img = draw_layouts(rgb, K, o["ref"], o["cur"], o["R_cur_ref"], o["t_cur_ref"], o["valid"])
    return draw_legend(img, legend_entries(o["cur"], o["ref"], o["valid"]), corner="bottom-left")


def legend_entries(cur, ref, valid: np.ndarray) -> list[tuple[str, tuple[int, int, int]]]:
    """The legend of :func:`draw_layouts`' colours that the frame shows (the reference entry only with ``ref``,
    the GAR entry only where GAR ran, the grey one only where an object is not valid)."""
    ok = [i for i, o in enumerate(cur.objects) if o.ok]
    entries = []
    if ref is not None and any(ref.objects[i].ok for i in ok):
        entries.append((L.REFERENCE.label, L.REFERENCE.rgb))
    entries.append((L.CURRENT.label, L.CURRENT.rgb))
    if any(cur.objects[i].gar_R is not None for i in ok):
        entries.append((L.GAR.label, L.GAR.rgb))
    if any(not (i < len(valid) and valid[i]) for i in ok):
        entries.append((L.INVALID.label, L.INVALID.rgb))
    return entries


__all__ = ["draw_layouts", "legend_entries", "overlay_frame"]
