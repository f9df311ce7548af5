"""The images of a frame folder (``docs/frames.md``): reading its colour, depth and mask PNGs (or ``.npy``
depth), and whether a frame's depth is plausible for a tabletop, so that a wrong ``depth_unit_m`` is an error
naming the unit rather than a sweep that runs as if nothing were wrong.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from rotenv.errors import RotenvInputError

#: the median valid depth (m) a tabletop view can have; outside it the depth unit is almost surely wrong
PLAUSIBLE_MEDIAN_DEPTH_M = (0.05, 6.0)
#: depth units (metres per 16-bit count) recorders use: 1 mm (RealSense, ADT, BOP), 1/5000 m (TUM RGB-D),
#: 0.1 mm, 0.25 mm
KNOWN_DEPTH_UNITS_M = (0.001, 0.0002, 0.0001, 0.00025)


class FrameFolderError(RotenvInputError):
    """A frame folder (or a source being converted into one) that cannot be read: names the file and field."""


def _palette_indices(path: Path) -> np.ndarray | None:
    """A palette-indexed PNG's pixel indices (what a mask means), or None when ``path`` is not one."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - matplotlib brings Pillow
        return None
    with Image.open(path) as im:
        return np.asarray(im) if im.mode == "P" else None


def read_png(path: Path, where: str, color: bool) -> np.ndarray:
    """An RGB image (H, W, 3) uint8, or a single-channel 8- or 16-bit one (a palette PNG: its indices)."""
    if not path.is_file():
        raise FrameFolderError(f"{where}: file {path} not found")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR if color else cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameFolderError(f"{where}: {path} is not a readable image")
    if color:
        return np.ascontiguousarray(img[..., ::-1])
    if img.ndim == 3:  # OpenCV expands a palette PNG to its colours; a mask means the indices
        idx = _palette_indices(path)
        if idx is not None:
            return np.ascontiguousarray(idx.astype(np.uint8))
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise FrameFolderError(f"{where}: {path} must be a single-channel 8- or 16-bit PNG (or a palette PNG), got "
                               f"shape {img.shape} {img.dtype}")
    return img


def read_depth(path: Path, where: str, unit_m: float) -> np.ndarray:
    """(H, W) float32 metres (0 = no reading) from a 16-bit PNG of ``unit_m`` counts or a float ``.npy``."""
    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise FrameFolderError(f"{where}: file {path} not found")
        try:
            d = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise FrameFolderError(f"{where}: {path} is not a readable .npy array ({e})") from None
        if d.ndim != 2 or d.dtype.kind != "f":
            raise FrameFolderError(f"{where}: {path} must hold an (H, W) float array of metres, got {d.shape} {d.dtype}")
        d = d.astype(np.float32)
        return np.where(np.isfinite(d) & (d > 0), d, np.float32(0.0)).astype(np.float32)
    raw = read_png(path, where, color=False)
    if raw.dtype != np.uint16:
        raise FrameFolderError(f"{where}: depth PNG {path} must be 16-bit (counts of {unit_m} m), got {raw.dtype}")
    return (raw.astype(np.float64) * unit_m).astype(np.float32)


def check_depth_plausible(depth_m: np.ndarray, where: str, unit_m: float | None) -> None:
    """:class:`FrameFolderError` when the median valid depth is outside :data:`PLAUSIBLE_MEDIAN_DEPTH_M`,
    naming the folder's unit (``unit_m`` of a PNG depth; None for metres in ``.npy``) and the known units that
    would make it plausible."""
    d = np.asarray(depth_m)
    valid = d[d > 0]
    if not valid.size:
        return
    med = float(np.median(valid))
    lo, hi = PLAUSIBLE_MEDIAN_DEPTH_M
    if lo <= med <= hi:
        return
    text = f"{where}: median depth {med:.3g} m is implausible for a tabletop view (expected {lo:g}..{hi:g} m)"
    if unit_m is None:
        raise FrameFolderError(text + "; a .npy depth holds metres: check the scale it was written with")
    fits = [u for u in KNOWN_DEPTH_UNITS_M if u != unit_m and lo <= med * u / unit_m <= hi]
    hint = ("; with " + " or ".join(f"depth_unit_m = {u:g} (median {med * u / unit_m:.3g} m)" for u in fits)
            if fits else "")
    raise FrameFolderError(f"{text}: the folder's depth_unit_m is {unit_m:g} m per count of its 16-bit PNGs; is "
                           f"that the recorder's unit?{hint} (set depth_unit_m in frames.json, or pass it when "
                           "importing)")


__all__ = ["FrameFolderError", "KNOWN_DEPTH_UNITS_M", "PLAUSIBLE_MEDIAN_DEPTH_M", "check_depth_plausible",
           "read_depth", "read_png"]
