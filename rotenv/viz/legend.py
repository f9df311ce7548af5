"""A legend drawn into a picture: one colour swatch and one line of text per entry, on a dark box."""
from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

_FONT = cv2.FONT_HERSHEY_SIMPLEX


def draw_legend(img: np.ndarray, entries: Sequence[tuple[str, tuple[int, int, int]]],
                corner: str = "top-left") -> np.ndarray:
    """Draw ``entries`` ((text, rgb 0..255), ...) into ``img`` (H, W, 3) uint8 in place and return it; the
    box is scaled to the image height (readable at 160x120 and at 640x480) and clipped to the image."""
    if not entries:
        return img
    h, w = img.shape[:2]
    th = 1
    widest = max(cv2.getTextSize(t, _FONT, 1.0, th)[0][0] for t, _ in entries)
    scale = max(0.25, min(h / 1300, 0.7 * w / widest))  # readable, and no wider than 0.7 of the picture
    (_, text_h), base = cv2.getTextSize("Ag", _FONT, scale, th)
    line = text_h + base + max(2, h // 160)
    sw = text_h  # swatch size, pixels
    pad = max(2, h // 120)
    widths = [cv2.getTextSize(t, _FONT, scale, th)[0][0] for t, _ in entries]
    box_w = min(w, pad * 3 + sw + max(widths))
    box_h = min(h, pad * 2 + line * len(entries))
    x0 = 0 if "left" in corner else w - box_w
    y0 = 0 if "top" in corner else h - box_h
    roi = img[y0:y0 + box_h, x0:x0 + box_w]
    roi[:] = (0.35 * roi.astype(np.float32)).astype(np.uint8)  # darken under the text
    for k, (text, rgb) in enumerate(entries):
        y = y0 + pad + k * line
        cv2.rectangle(img, (x0 + pad, y + 1), (x0 + pad + sw, y + 1 + sw), tuple(int(c) for c in rgb), -1)
        cv2.putText(img, text, (x0 + 2 * pad + sw, y + text_h + 1), _FONT, scale, (255, 255, 255), th, cv2.LINE_AA)
    return img


__all__ = ["draw_legend"]
