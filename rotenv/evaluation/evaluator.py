"""The reference view of an episode and the ``info`` of each (reference, current) view pair.

:class:`ViewPairEvaluator` is what every rotation env holds for its episode: the reference view's
reconstruction, which objects were visible in it and why not, its scene-level MDE errors and the PenRate
cache; :meth:`~ViewPairEvaluator.reference_info` and :meth:`~ViewPairEvaluator.pair_info` turn a view into the
``info`` keys of ``docs/env.md``.

Object slots: arrays have ``n_slots`` entries (the most objects an episode of the env can have) so that
vector envs can stack them; slots past the episode's objects have an empty name, ``valid = False`` and NaN
metrics. Frames: ``x_cur = R_cur_ref x_ref + t_cur_ref`` (metres, OpenCV camera frames).
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rotenv.evaluation.pair import MDE_OBJECT_METRICS, OBJECT_METRICS, SCENE_METRICS, compare_views, scene_depth_errors
from rotenv.observation import ObjectTruth
from rotenv.pipeline.results import ViewResult
from rotenv.protocols.base import CameraMotion


@dataclass(frozen=True)
class ObjectLabels:
    """Per object of the episode: name, kind of its object-set entry, symmetry class."""

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    symmetry: tuple[str, ...]


def pad(x: np.ndarray, n_slots: int, fill) -> np.ndarray:
    """``x`` (n, ...) padded with ``fill`` to (n_slots, ...)."""
    out = np.full((n_slots,) + x.shape[1:], fill, dtype=x.dtype)
    out[: len(x)] = x
    return out


def reward_from_info(info: dict, name: str = "icp_c_deg") -> float:
    """The documented reward: mean of ``info[name]`` over valid objects, 0 when none is valid."""
    v = np.asarray(info[name], dtype=np.float64)[np.asarray(info["valid"], dtype=bool)]
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else 0.0


def layout_info(view: ViewResult, n_slots: int, labels: ObjectLabels) -> dict:
    """The per-slot object labels and the view's layouts: ``layout_R`` (n_slots, 3, 3), ``layout_t``
    (n_slots, 3) metres, ``layout_s`` (n_slots,) metres and ``gar_R``, NaN where an object has none."""
    R, t, s, G = (np.full((n_slots, 3, 3), np.nan), np.full((n_slots, 3), np.nan), np.full(n_slots, np.nan),
                  np.full((n_slots, 3, 3), np.nan))
    for i, o in enumerate(view.objects):
        if o.ok:
            R[i], t[i], s[i] = o.recon.R, o.recon.t, o.recon.s
            if o.gar_R is not None:
                G[i] = o.gar_R

    def slots(values: Sequence[str]) -> np.ndarray:
        out = np.array([""] * n_slots, dtype=object)
        out[: len(values)] = list(values)
        return out

    return {"object_names": slots(labels.names), "object_kinds": slots(labels.kinds),
            "object_symmetry": slots(labels.symmetry), "layout_R": R, "layout_t": t, "layout_s": s, "gar_R": G}


def pair_reasons(ref_reasons: Sequence[str], cur_reasons: Sequence[str]) -> list[str]:
    """Per object, why the visibility filter drops it from the pair (the reference view's reason first)."""
    return [r0 or (f"rotated view: {r1}" if r1 else "") for r0, r1 in zip(ref_reasons, cur_reasons)]


def object_errors(view: ViewResult, ref_view: ViewResult, vis_reasons: Sequence[str], visible: np.ndarray,
                  n_slots: int) -> list[str]:
    """``info["errors"]``: per slot, why the object is not valid ("" when it is)."""
    errs = []
    for i in range(n_slots):
        if i >= len(view.objects):
            errs.append("no object in this slot")
            continue
        o = view.objects[i]
        if not visible[i]:
            errs.append(f"not visible: {vis_reasons[i]}")
        elif not o.ok:
            errs.append(f"reconstruction failed: {o.error}")
        elif not ref_view.objects[i].ok:
            errs.append(f"reference reconstruction failed: {ref_view.objects[i].error}")
        else:
            errs.append("")
    return errs


def view_info(view: ViewResult, layout: dict, valid: np.ndarray, errors: list[str], gravity_err_deg: float,
              depth_aligned_to_truth: str = "") -> dict:
    """The ``info`` keys every view has, reference or rotated: the layouts (``layout``, from
    :func:`layout_info`), ``valid``, ``errors``, the gravity cue's error (deg) and why it is missing, and
    ``depth_aligned_to_truth`` when the depth source fits the true depth per frame."""
    info = dict(layout)
    info.update(valid=valid, gravity_err_deg=gravity_err_deg, gravity_error=view.gravity_error, errors=errors)
    if view.gravity_note:  # what the cue did (e.g. fell back to the reference view's estimate)
        info["gravity_note"] = view.gravity_note
    info.update(view.gravity_details)
    if depth_aligned_to_truth:
        info["depth_aligned_to_truth"] = depth_aligned_to_truth
    return info


class ViewPairEvaluator:
    """The reference view of one episode, and the metrics of every view against it.

    ``n_slots``: object slots of ``info`` arrays; ``mde``: compute the MDE-side metrics (SC-nIoD, propagation
    channels, scene AbsRel / normal errors); ``depth_aligned_to_truth``: the alignment with which the depth
    source fits the true depth per frame ("" for none), reported in every ``info``.
    """

    def __init__(self, n_slots: int, mde: bool, depth_aligned_to_truth: str = "") -> None:
        self.n_slots = int(n_slots)
        self.mde = bool(mde)
        self.depth_aligned_to_truth = depth_aligned_to_truth
        self.view: ViewResult | None = None
        self.visible = np.zeros(0, dtype=bool)
        self.reasons: list[str] = []

    def reference_info(self, view: ViewResult, visible: np.ndarray, reasons: Sequence[str], labels: ObjectLabels,
                       gravity_err_deg: float, depth_gt_m: np.ndarray, K: np.ndarray) -> dict:
        """Keep ``view`` as the episode's reference and return its ``info`` (at reset, ``valid[i]`` means
        visible and reconstructed). ``visible`` (N,) bool and ``reasons``: the visibility filter's verdict;
        ``labels``: the episode's objects; ``depth_gt_m`` (H, W): the view's true depth and ``K`` (3, 3) the
        episode's intrinsics, for the MDE scene errors."""
        self.view, self.visible, self.reasons = view, np.asarray(visible, dtype=bool), list(reasons)
        self.labels, self.K = labels, K
        self.scene_err = scene_depth_errors(view.point_map, depth_gt_m, K) if self.mde else (np.nan, np.nan)
        self.pen_cache: dict = {}
        ok = np.array([o.ok for o in view.objects], dtype=bool)
        valid = pad(self.visible & ok, self.n_slots, False)
        errors = object_errors(view, view, self.reasons, self.visible, self.n_slots)
        return view_info(view, layout_info(view, self.n_slots, labels), valid, errors, gravity_err_deg,
                         self.depth_aligned_to_truth)

    def pair_info(self, view: ViewResult, visible: np.ndarray, reasons: Sequence[str], gravity_err_deg: float,
                  motion: CameraMotion, truth: tuple[ObjectTruth, ...], depth_gt_m: np.ndarray) -> tuple[dict, dict]:
        """``(info, timings_ms)`` of ``view`` against the reference: ``visible`` / ``reasons`` of this view's
        visibility filter, the known camera ``motion`` (``R_cur_ref``, ``t_cur_ref``), the truth of this view
        (``()`` where there is none) and its true depth (H, W) for the MDE scene errors."""
        R_cur_ref, t_cur_ref, K, labels = motion.R_cur_ref, motion.t_cur_ref, self.K, self.labels
        ref = self.view
        pair_visible = self.visible & np.asarray(visible, dtype=bool)
        m = compare_views(ref, view, pair_visible, R_cur_ref, t_cur_ref, self.n_slots, truth_cur=truth,
                          ref_pen_cache=self.pen_cache, mde=self.mde)
        timings = m.pop("_timings_ms")
        valid = m.pop("valid")
        metrics = {k: m[k] for k in OBJECT_METRICS + SCENE_METRICS if self.mde or k not in MDE_OBJECT_METRICS}
        if self.mde:
            t0 = time.perf_counter()
            err = scene_depth_errors(view.point_map, depth_gt_m, K)
            r = self.scene_err
            metrics.update(abs_rel=err[0], abs_rel_ref=r[0], abs_rel_delta=err[0] - r[0], normal_err_deg=err[1],
                           normal_err_ref_deg=r[1], normal_err_delta_deg=err[1] - r[1])
            timings["mde_scene"] = 1e3 * (time.perf_counter() - t0)
        errors = object_errors(view, ref, pair_reasons(self.reasons, reasons), pair_visible, self.n_slots)
        info = view_info(view, layout_info(view, self.n_slots, labels), valid, errors, gravity_err_deg,
                         self.depth_aligned_to_truth)
        info.update(metrics)
        return info, timings


__all__ = ["ObjectLabels", "ViewPairEvaluator", "layout_info", "object_errors", "pad", "pair_reasons",
           "reward_from_info", "view_info"]
