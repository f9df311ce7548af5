"""The visibility filter: which objects can count in a (reference, rotated) view pair (docs/protocol.md)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rotenv.errors import InvalidConfigError


@dataclass(frozen=True)
class VisibilityConfig:
    """An object counts in a (reference, rotated) pair only if, in both views, it has at least
    ``min_pixels`` mask pixels and no mask pixel within ``border_px`` of the image border (not truncated).
    Under a pure rotation the two conditions together put the whole object in the field of view the two
    views share."""

    min_pixels: int = 150
    border_px: int = 2

    def __post_init__(self) -> None:
        if self.min_pixels < 1 or self.border_px < 0:
            raise InvalidConfigError(f"visibility needs min_pixels >= 1 and border_px >= 0, got {self}")


def mask_visibility(instance: np.ndarray, n_objects: int, config: VisibilityConfig,
                    valid_px: np.ndarray | None = None) -> tuple[np.ndarray, list[str]]:
    """Per object (N,) bool "fully visible in this view" and a reason string ('' when visible).

    ``instance`` (H, W) int32 with ids 1..N for objects. ``valid_px`` (H, W) bool, for synthesised views
    (homography): pixels that have source data; an object touching the rest is outside the shared field of
    view and counts as truncated."""
    counts = np.bincount(instance.ravel(), minlength=n_objects + 1)[1 : n_objects + 1]
    b = config.border_px
    edge = np.zeros_like(instance, dtype=bool)
    edge[: b + 1, :] = edge[-(b + 1) :, :] = True
    edge[:, : b + 1] = edge[:, -(b + 1) :] = True
    if valid_px is not None and not valid_px.all():
        edge |= cv2.dilate((~valid_px).astype(np.uint8), np.ones((2 * b + 3, 2 * b + 3), np.uint8)) > 0
    edge_counts = np.bincount(instance[edge].ravel(), minlength=n_objects + 1)[1 : n_objects + 1]
    ok = np.zeros(n_objects, dtype=bool)
    reasons = []
    for i in range(n_objects):
        if counts[i] < config.min_pixels:
            reasons.append(f"only {counts[i]} mask pixels (< {config.min_pixels})")
        elif edge_counts[i] > 0:
            reasons.append("mask truncated by the image border or outside the shared field of view")
        else:
            ok[i] = True
            reasons.append("")
    return ok, reasons
