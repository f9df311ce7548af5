"""One step's ``info`` from a (reference view, current view) pair: what every rotation env returns, whether
its views come from the simulator (:class:`rotenv.env.FrankaWristRotationEnv`) or from recorded frames
(:class:`rotenv.frames_env.FrameRotationEnv`). Contract in ``docs/env.md``.

Object slots: arrays have ``n_slots`` entries (the most objects an episode of the env can have) so that
vector envs can stack them; slots past the episode's objects have an empty name, ``valid = False`` and NaN
metrics. Frames: ``x_cur = R_cur_ref x_ref + t_cur_ref`` (metres, OpenCV camera frames).
"""
from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from rotenv.camera import AXES
from rotenv.errors import InvalidActionError, as_finite_vector
from rotenv.evaluation import MDE_OBJECT_METRICS, OBJECT_METRICS, SCENE_METRICS, compare_views, scene_depth_errors
from rotenv.observation import ObjectTruth
from rotenv.overlay import draw_layouts
from rotenv.pipeline import ViewResult


def pad(x: np.ndarray, n_slots: int, fill) -> np.ndarray:
    """``x`` (n, ...) padded with ``fill`` to (n_slots, ...)."""
    out = np.full((n_slots,) + x.shape[1:], fill, dtype=x.dtype)
    out[: len(x)] = x
    return out


def view_rng(noise_seed: int, action_rad: np.ndarray) -> np.random.Generator:
    """The view's generator (sensor noise): a function of the episode's seed and the action's bits, so a
    resumed or parallel sweep draws the same noise; -0.0 and +0.0 give the same view."""
    bits = np.frombuffer((np.asarray(action_rad, dtype=np.float64) + 0.0).tobytes(), dtype=np.uint32)
    return np.random.default_rng([int(noise_seed), *bits.tolist()])


def reward_from_info(info: dict, name: str = "icp_c_deg") -> float:
    """The documented reward: mean of ``info[name]`` over valid objects, 0 when none is valid."""
    v = np.asarray(info[name], dtype=np.float64)[np.asarray(info["valid"], dtype=bool)]
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else 0.0


def check_rotation_action(action, max_rotation_rad: np.ndarray) -> np.ndarray:
    """A camera action (roll, pitch, yaw) in radians as a float64 (3,) array within +-``max_rotation_rad``;
    :class:`InvalidActionError` naming what was given and the bounds otherwise."""
    a = as_finite_vector(action, 3, "action", "(roll, pitch, yaw) in radians")
    lim = np.asarray(max_rotation_rad, dtype=np.float64)
    if np.any(np.abs(a) > lim + 1e-6):
        raise InvalidActionError(
            f"action {np.degrees(a).round(3).tolist()} deg is outside the bounds +-{np.degrees(lim).round(3).tolist()} "
            f"deg for {AXES}; widen max_rotation_deg to allow it")
    return a


def layout_info(view: ViewResult, n_slots: int, names: Sequence[str], kinds: Sequence[str],
                symmetry: Sequence[str]) -> dict:
    """The per-slot object labels and the view's layouts: ``layout_R`` (n_slots, 3, 3), ``layout_t``
    (n_slots, 3) metres, ``layout_s`` (n_slots,) metres and ``gar_R``, NaN where an object has none."""
    R, t, s, G = (np.full((n_slots, 3, 3), np.nan), np.full((n_slots, 3), np.nan), np.full(n_slots, np.nan),
                  np.full((n_slots, 3, 3), np.nan))
    for i, o in enumerate(view.objects):
        if o.ok:
            R[i], t[i], s[i] = o.recon.R, o.recon.t, o.recon.s
            if o.gar_R is not None:
                G[i] = o.gar_R

    def labels(values: Sequence[str]) -> np.ndarray:
        out = np.array([""] * n_slots, dtype=object)
        out[: len(values)] = list(values)
        return out

    return {"object_names": labels(names), "object_kinds": labels(kinds), "object_symmetry": labels(symmetry),
            "layout_R": R, "layout_t": t, "layout_s": s, "gar_R": G}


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
    if depth_aligned_to_truth:
        info["depth_aligned_to_truth"] = depth_aligned_to_truth
    return info


def pair_metrics(ref_view: ViewResult, view: ViewResult, pair_visible: np.ndarray, R_cur_ref: np.ndarray,
                 t_cur_ref: np.ndarray, n_slots: int, truth_cur: tuple[ObjectTruth, ...], ref_pen_cache: dict,
                 mde: bool, depth_gt_m: np.ndarray, K: np.ndarray,
                 ref_scene_err: tuple[float, float]) -> tuple[np.ndarray, dict, dict]:
    """``(valid (n_slots,) bool, metrics, timings_ms)`` of a view pair: every per-object and scene metric of
    :func:`rotenv.evaluation.compare_views` (the MDE channels only when ``mde``), and with ``mde`` the scene
    AbsRel / normal errors of the current view against ``depth_gt_m`` (H, W) next to the reference view's
    ``ref_scene_err``."""
    m = compare_views(ref_view, view, pair_visible, R_cur_ref, t_cur_ref, n_slots, truth_cur=truth_cur,
                      ref_pen_cache=ref_pen_cache, mde=mde)
    timings = m.pop("_timings_ms")
    valid = m.pop("valid")
    info = {k: m[k] for k in OBJECT_METRICS + SCENE_METRICS if mde or k not in MDE_OBJECT_METRICS}
    if mde:
        t0 = time.perf_counter()
        err = scene_depth_errors(view.point_map, depth_gt_m, K)
        ref = ref_scene_err
        info.update(abs_rel=err[0], abs_rel_ref=ref[0], abs_rel_delta=err[0] - ref[0], normal_err_deg=err[1],
                    normal_err_ref_deg=ref[1], normal_err_delta_deg=err[1] - ref[1])
        timings["mde_scene"] = 1e3 * (time.perf_counter() - t0)
    return valid, info, timings


def overlay_frame(rgb: np.ndarray | None, K: np.ndarray, ref_view: ViewResult, last_pair: dict | None,
                  ref_visible: np.ndarray) -> np.ndarray | None:
    """``render()``'s frame: the reference layouts on the reference view after ``reset``, then the current
    view's layouts next to the reference ones carried by the known camera motion (``last_pair``: ``ref``,
    ``cur``, ``R_cur_ref``, ``t_cur_ref``, ``valid``)."""
    if rgb is None:
        return None
    if last_pair is None:
        return draw_layouts(rgb, K, None, ref_view, np.eye(3), np.zeros(3), ref_visible)
    o = last_pair
    return draw_layouts(rgb, K, o["ref"], o["cur"], o["R_cur_ref"], o["t_cur_ref"], o["valid"])


__all__ = ["check_rotation_action", "layout_info", "object_errors", "overlay_frame", "pad", "pair_metrics",
           "pair_reasons", "reward_from_info", "view_info", "view_rng"]
