"""Segmenter ``hf_mask``: class-agnostic instance masks from a transformers mask-classification model
(Mask2Former, MaskFormer: ``AutoModelForUniversalSegmentation``).

``model`` is a hub id in the local Hugging Face cache or a ``save_pretrained`` folder (model and image
processor). Per frame the processor prepares ``rgb``, the model predicts per query a class distribution
(``class_queries_logits`` (Q, C + 1), the last column "no object") and mask logits (``masks_queries_logits``
(Q, h, w)); :func:`instances_from_queries` turns them into one instance map, ignoring which class a query
names:

* a query's objectness is the probability of any class that is not dropped (``1 - p(no object) - p(dropped
  labels)``; ``drop_labels`` names classes such as ``"dining table"`` that are the support, not an object);
* its mask is where the sigmoid of its logits, resized to the image, exceeds ``mask_threshold``; its score is
  objectness x the mean mask probability inside the mask (Mask2Former's own instance score);
* queries with a score of at least ``threshold`` paint their mask in descending score order onto pixels not
  taken yet; a query keeps its instance only when at least ``overlap_fraction`` of its mask and
  ``min_area_px`` pixels are its own (so near-duplicate queries of one object give one mask);
* the instances are numbered 1..k in reading order of their centroids (:mod:`rotenv.segment.numbering`, as
  the geometric segmenter's).

The depth is not used. Frames: image pixels; the masks are (H, W) int32.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rotenv.errors import InvalidConfigError, MissingWeightsError
from rotenv.segment.numbering import renumber_reading_order

INSTALL = "pip install 'rotenv[hf]'"
#: model types whose output is per-query classes and masks (``class_queries_logits``, ``masks_queries_logits``)
MODEL_TYPES = ("mask2former", "maskformer")


@dataclass(frozen=True)
class HFMaskConfig:
    """Options of segmenter ``hf_mask``.

    Attributes:
        model: hub id (local cache) or ``save_pretrained`` folder of a Mask2Former / MaskFormer and its processor.
        device: torch device.
        threshold: least instance score (objectness x mean mask probability) of a kept query, in [0, 1].
        mask_threshold: mask probability above which a pixel is in a query's mask, in (0, 1).
        overlap_fraction: least fraction of a query's mask left to it after higher-scored queries, in (0, 1].
        min_area_px: least pixels of a kept instance.
        drop_labels: class names (the model's ``id2label``) that are not objects, e.g. ``("dining table",)``.
        local_files_only: never reach the network.
    """

    model: str = ""
    device: str = "cpu"
    threshold: float = 0.5
    mask_threshold: float = 0.5
    overlap_fraction: float = 0.8
    min_area_px: int = 50
    drop_labels: tuple[str, ...] = ()
    local_files_only: bool = False

    def __post_init__(self) -> None:
        if not (0 <= self.threshold <= 1 and 0 < self.mask_threshold < 1 and 0 < self.overlap_fraction <= 1
                and self.min_area_px >= 1):
            raise InvalidConfigError(f"HFMaskConfig: need 0 <= threshold <= 1, 0 < mask_threshold < 1, "
                                     f"0 < overlap_fraction <= 1, min_area_px >= 1; got {self}")
        if not self.model:
            raise InvalidConfigError("segmenter 'hf_mask' needs model= (a hub id in the local cache or a "
                                     "save_pretrained folder), e.g. facebook/mask2former-swin-tiny-coco-instance")


def instances_from_queries(objectness: np.ndarray, mask_prob: np.ndarray, config: HFMaskConfig) -> np.ndarray:
    """(H, W) int32 instance ids (0 none, 1..k in reading order of centroids) from per-query ``objectness`` (Q,)
    and mask probabilities ``mask_prob`` (Q, H, W), both in [0, 1]; see the module docstring."""
    masks = mask_prob > config.mask_threshold
    area = masks.reshape(len(masks), -1).sum(1)
    mean_p = np.where(area > 0, (mask_prob * masks).reshape(len(masks), -1).sum(1) / np.maximum(area, 1), 0.0)
    score = objectness * mean_p
    out = np.zeros(mask_prob.shape[1:], np.int32)
    kept = 0
    for q in np.argsort(-score, kind="stable"):
        if score[q] < config.threshold or area[q] == 0:
            continue
        own = masks[q] & (out == 0)
        n = int(own.sum())
        if n < config.min_area_px or n < config.overlap_fraction * area[q]:
            continue
        kept += 1
        out[own] = kept
    return renumber_reading_order(out)


class HFMaskSegmenter:
    """Class-agnostic instance masks from a transformers Mask2Former / MaskFormer (the colour image alone)."""

    options = HFMaskConfig
    requires = ("transformers", "torch")
    install = INSTALL

    def __init__(self, **options) -> None:
        import torch
        from transformers import AutoConfig, AutoImageProcessor, AutoModelForUniversalSegmentation

        self.config = c = HFMaskConfig(**options)
        try:
            mc = AutoConfig.from_pretrained(c.model, local_files_only=c.local_files_only)
            self.processor = AutoImageProcessor.from_pretrained(c.model, local_files_only=c.local_files_only)
            self.model = AutoModelForUniversalSegmentation.from_pretrained(
                c.model, local_files_only=c.local_files_only).eval().to(c.device)
        except OSError as err:
            raise MissingWeightsError(f"segmenter 'hf_mask': no model at {c.model!r} (a hub id in the local "
                                      f"Hugging Face cache or a save_pretrained folder): {err}") from None
        if mc.model_type not in MODEL_TYPES:
            raise InvalidConfigError(f"segmenter 'hf_mask': model {c.model!r} is a {mc.model_type!r}; supported: "
                                     f"{list(MODEL_TYPES)}")
        names = {str(v): int(k) for k, v in mc.id2label.items()}
        unknown = sorted(set(c.drop_labels) - set(names))
        if unknown:
            raise InvalidConfigError(f"segmenter 'hf_mask': drop_labels {unknown} are not classes of {c.model!r} "
                                     f"(its classes: {sorted(names)[:12]}...)")
        self._drop = [names[n] for n in c.drop_labels]
        self._torch = torch

    def query_outputs(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per query (objectness (Q,), mask probability (Q, H, W)) on ``rgb`` (H, W, 3) uint8: the mask logits
        cut to the processed image's valid region (``pixel_mask``) and resized to (H, W) bilinearly."""
        torch = self._torch
        H, W = rgb.shape[:2]
        x = self.processor(images=rgb, return_tensors="pt")
        with torch.inference_mode():
            out = self.model(pixel_values=x["pixel_values"].to(self.config.device))
        cls = torch.softmax(out.class_queries_logits[0].float(), dim=-1).cpu().numpy()
        objectness = 1.0 - cls[:, -1] - cls[:, self._drop].sum(1)
        logits = out.masks_queries_logits[0:1].float()
        hp, wp = x["pixel_values"].shape[-2:]
        logits = torch.nn.functional.interpolate(logits, size=(hp, wp), mode="bilinear", align_corners=False)
        if "pixel_mask" in x:
            rows, cols = np.nonzero(x["pixel_mask"][0].numpy().any(1))[0], np.nonzero(x["pixel_mask"][0].numpy().any(0))[0]
            logits = logits[..., : rows.max() + 1, : cols.max() + 1]
        logits = torch.nn.functional.interpolate(logits, size=(H, W), mode="bilinear", align_corners=False)
        return np.clip(objectness, 0.0, 1.0), torch.sigmoid(logits[0]).cpu().numpy()

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
        return instances_from_queries(*self.query_outputs(rgb), self.config)


__all__ = ["HFMaskConfig", "HFMaskSegmenter", "INSTALL", "MODEL_TYPES", "instances_from_queries"]
