"""Instance ids in reading order: the one numbering every segmenter's masks use (``rotenv frames masks``), so that
ids 1..k read the same way whichever segmenter made them. Frames: image pixels (row, column)."""
from __future__ import annotations

import numpy as np


def renumber_reading_order(lab: np.ndarray) -> np.ndarray:
    """Ids 1..k in reading order of the components' centroids (row, then column, in 8-pixel rows)."""
    ids = np.unique(lab[lab > 0])
    if not len(ids):
        return lab
    rows, cols = np.indices(lab.shape)
    cen = [(int(rows[lab == i].mean()) // 8, float(cols[lab == i].mean()), i) for i in ids]
    out = np.zeros_like(lab)
    for new, (_, _, i) in enumerate(sorted(cen), start=1):
        out[lab == i] = new
    return out


__all__ = ["renumber_reading_order"]
