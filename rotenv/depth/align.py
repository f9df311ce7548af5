"""Per-frame least-squares alignment of a relative depth prediction to a reference depth.

Monocular depth models that are not metric predict depth up to a scale (MoGe v1's point maps after its
shift recovery), up to a scale and a shift, or an affine-invariant *disparity* (MiDaS, DPT, Depth Anything's
relative checkpoints). Depth evaluations align each prediction to the ground truth before measuring it:
MiDaS (Ranftl et al., "Towards Robust Monocular Depth Estimation", TPAMI 2022, Sec. 5 / Eq. 4) fits a scale
and a shift by least squares in disparity space, on the valid ground-truth pixels; Depth Anything (Yang et
al., CVPR 2024) evaluates its relative model with the same affine-invariant disparity protocol. The modes:

* ``"scale"``: ``depth = s * d`` with ``s = argmin sum (s d - z)^2`` (``d`` the predicted relative depth);
* ``"scale_shift"``: ``depth = s * d + b``, least squares over ``(s, b)`` in depth space;
* ``"disparity_affine"``: ``1 / depth = s * q + b``, least squares over ``(s, b)`` in disparity space
  (``q`` the predicted disparity, ``1 / z`` the target), MiDaS's alignment;
* ``"none"``: no alignment.

A prediction can be depth-like (``pred_kind="depth"``) or disparity-like (``"disparity"``); the other
quantity is its reciprocal. ``z`` is the reference (true) depth in metres, used where it is finite and > 0
and the prediction is finite (and > 0 where it is inverted). The result is in metres wherever the
aligned value is finite and > 0; elsewhere it is invalid. These are pure functions: the depth sources that
call them read the true depth, and so declare that they read privileged truth.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rotenv.errors import InvalidConfigError, RotenvInputError

ALIGN_MODES = ("none", "scale", "scale_shift", "disparity_affine")
PRED_KINDS = ("depth", "disparity")


@dataclass(frozen=True)
class Alignment:
    """A fitted alignment: ``mode``, ``scale``, ``shift`` (0 for ``"scale"``; in disparity units, 1/m, for
    ``"disparity_affine"``, else metres) and ``n_pixels``, the pixels it was fitted on."""

    mode: str
    scale: float = 1.0
    shift: float = 0.0
    n_pixels: int = 0


def check_mode(mode: str, allowed: tuple[str, ...] = ALIGN_MODES) -> str:
    if mode not in allowed:
        raise InvalidConfigError(f"align={mode!r}: expected one of {', '.join(map(repr, allowed))}")
    return mode


def _as_kind(pred: np.ndarray, pred_kind: str, want: str) -> np.ndarray:
    """The prediction as ``want`` ("depth" or "disparity"): itself, or its reciprocal (NaN where it is <= 0)."""
    if pred_kind not in PRED_KINDS:
        raise InvalidConfigError(f"pred_kind={pred_kind!r}: expected 'depth' or 'disparity'")
    p = np.asarray(pred, dtype=np.float64)
    if pred_kind == want:
        return p
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(p) & (p > 0), 1.0 / p, np.nan)


def fit_alignment(pred: np.ndarray, depth_ref_m: np.ndarray, mode: str, pred_kind: str = "depth",
                  valid: np.ndarray | None = None) -> Alignment:
    """Least-squares fit of ``mode`` (:data:`ALIGN_MODES`) mapping ``pred`` (H, W) onto ``depth_ref_m`` (H, W,
    metres) over the pixels where both are usable (and ``valid`` (H, W) bool, if given). Raises ``ValueError``
    with fewer pixels than the mode has unknowns, or a degenerate (constant) prediction."""
    check_mode(mode)
    if mode == "none":
        return Alignment("none")
    pred = np.asarray(pred)
    z = np.asarray(depth_ref_m, dtype=np.float64)
    if pred.shape != z.shape:
        raise RotenvInputError(f"alignment: prediction {pred.shape} and reference depth {z.shape} differ in shape")
    space = "disparity" if mode == "disparity_affine" else "depth"
    x = _as_kind(pred, pred_kind, space)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = z if space == "depth" else np.where(z > 0, 1.0 / z, np.nan)
    use = np.isfinite(x) & np.isfinite(y) & np.isfinite(z) & (z > 0)
    if valid is not None:
        use &= np.asarray(valid, dtype=bool)
    xv, yv = x[use], y[use]
    n_unknowns = 1 if mode == "scale" else 2
    if len(xv) < max(n_unknowns, 2):
        raise RotenvInputError(f"alignment {mode!r}: {len(xv)} pixels with both a prediction and a true depth; at least "
                         f"{max(n_unknowns, 2)} needed")
    if mode == "scale":
        den = float(xv @ xv)
        if not den > 0:
            raise RotenvInputError(f"alignment 'scale': the prediction is 0 on all {len(xv)} usable pixels")
        return Alignment(mode, float(xv @ yv) / den, 0.0, int(len(xv)))
    A = np.stack([xv, np.ones_like(xv)], axis=1)
    (s, b), _, rank, _ = np.linalg.lstsq(A, yv, rcond=None)
    if rank < 2:
        raise RotenvInputError(f"alignment {mode!r}: the prediction is constant on all {len(xv)} usable pixels (no "
                         "scale and shift can be told apart)")
    return Alignment(mode, float(s), float(b), int(len(xv)))


def apply_alignment(pred: np.ndarray, alignment: Alignment, pred_kind: str = "depth") -> np.ndarray:
    """(H, W) float64 depth from ``pred`` under ``alignment``: metres for a fitted mode, the prediction as
    depth for ``"none"``. NaN where the result is not finite or not > 0."""
    a = alignment
    if a.mode == "none":
        d = _as_kind(pred, pred_kind, "depth")
    elif a.mode == "disparity_affine":
        q = a.scale * _as_kind(pred, pred_kind, "disparity") + a.shift
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(q > 0, 1.0 / q, np.nan)
    else:
        d = a.scale * _as_kind(pred, pred_kind, "depth") + a.shift
    return np.where(np.isfinite(d) & (d > 0), d, np.nan)


def align_depth(pred: np.ndarray, depth_ref_m: np.ndarray, mode: str, pred_kind: str = "depth",
                valid: np.ndarray | None = None) -> tuple[np.ndarray, Alignment]:
    """:func:`fit_alignment` then :func:`apply_alignment`: (aligned depth (H, W) float64, NaN = invalid;
    the fitted :class:`Alignment`)."""
    a = fit_alignment(pred, depth_ref_m, mode, pred_kind, valid)
    return apply_alignment(pred, a, pred_kind), a


__all__ = ["ALIGN_MODES", "Alignment", "PRED_KINDS", "align_depth", "apply_alignment", "check_mode",
           "fit_alignment"]
