"""What the monocular depth adapters (``hf``, ``moge``) share: the torch device, the choice of alignment, and
turning a prediction into a :class:`~rotenv.observation.PointMap`.

A prediction is one of three kinds (:data:`OUTPUT_KINDS`): ``"metric_depth"`` (metres), ``"relative_depth"``
(depth up to an affine map, or up to a scale for ``"scale"``) or ``"relative_disparity"`` (an affine-invariant
inverse depth, as MiDaS, DPT and Depth Anything's relative checkpoints predict). ``align="auto"`` picks the
alignment each kind needs to become metric: none for metric depth, ``"disparity_affine"`` for disparity,
``"scale_shift"`` for relative depth (an adapter whose model is scale-only, MoGe v1, passes ``"scale"``).
Aligning reads the view's true depth (:mod:`rotenv.depth.align`), so a source that aligns declares
``uses_privileged = True`` and marks its point maps ``aligned_to_truth``; the env reports it in
``info["depth_aligned_to_truth"]`` and the sweep's records carry it.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from rotenv.depth.base import true_depth
from rotenv.errors import InvalidConfigError, RotenvInputError
from rotenv.depth.align import ALIGN_MODES, Alignment, align_depth, apply_alignment, check_mode
from rotenv.observation import Observation, PointMap, Privileged

OUTPUT_KINDS = ("metric_depth", "relative_depth", "relative_disparity")


def resolve_align(align: str, output_kind: str, relative_default: str = "scale_shift") -> str:
    """The alignment mode for ``align`` (``"auto"`` or one of :data:`ALIGN_MODES`) and a prediction kind."""
    check_mode(align, ALIGN_MODES + ("auto",))
    if align != "auto":
        return align
    return {"metric_depth": "none", "relative_depth": relative_default,
            "relative_disparity": "disparity_affine"}[output_kind]


def torch_device(device: str, who: str):
    """``torch.device(device)``, refusing a CUDA device that this torch cannot use (with what to do)."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise InvalidConfigError(f"{who}: device={device!r} is not a torch device ('cpu', 'cuda', 'cuda:1', ...): {e}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InvalidConfigError(f"{who}: device={device!r}, but torch.cuda.is_available() is False here (torch "
                                 f"{torch.__version__}); use device='cpu', or run on a machine with a CUDA build of torch")
    return dev


def point_map_from_prediction(pred: np.ndarray, output_kind: str, align: str, observation: Observation,
                              privileged: Privileged | None, K_used: np.ndarray, who: str) -> PointMap:
    """The :class:`PointMap` of a prediction (H, W) at the image's size: aligned to the true depth with ``align``
    (already resolved, not ``"auto"``), back-projected with ``K_used`` (3, 3). Metric when the prediction is
    metric depth or was aligned; ``aligned_to_truth`` names the alignment."""
    if output_kind not in OUTPUT_KINDS:
        raise InvalidConfigError(f"{who}: output={output_kind!r}: expected one of {', '.join(OUTPUT_KINDS)}")
    pred = np.asarray(pred, dtype=np.float64)
    if pred.shape != observation.instance.shape:
        raise RotenvInputError(f"{who}: prediction is {pred.shape[1]}x{pred.shape[0]} px, the image "
                         f"{observation.instance.shape[1]}x{observation.instance.shape[0]} px")
    kind = "disparity" if output_kind == "relative_disparity" else "depth"
    if align == "none":
        depth = apply_alignment(pred, Alignment("none"), kind)
    else:
        depth, _ = align_depth(pred, true_depth(privileged, who, "aligns its prediction to", "use align='none'"), align, kind)
    pm = PointMap.from_depth(np.nan_to_num(depth, nan=0.0), K_used,
                             is_metric=(align != "none") or output_kind == "metric_depth")
    return replace(pm, aligned_to_truth="" if align == "none" else align)


__all__ = ["OUTPUT_KINDS", "point_map_from_prediction", "resolve_align", "torch_device"]
