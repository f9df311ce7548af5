"""Lens distortion undone onto a pinhole camera with OpenCV's ``cv2.remap``, for the frame importers.

A :class:`Rectifier` holds, for every pixel ``(u, v)`` of the pinhole image with matrix ``K``, where its ray
lands in the recorded (distorted) image: ``map_x``, ``map_y`` (H, W) float32 px. Colour is resampled
linearly; depth and instance masks by nearest neighbour, so that no depth and no id is mixed across an edge.
A pixel whose ray lands outside the recorded image is 0 (no depth, background, black).

Where the maps come from:

* :func:`opencv_rectifier`: OpenCV's Brown-Conrady model (``k1 k2 p1 p2 [k3 ...]``,
  ``cv2.initUndistortRectifyMap``);
* :func:`projection_rectifier`: any camera's own projection of a ray ``(x, y, 1)`` to a recorded pixel, e.g.
  librealsense's ``rs2_project_point_to_pixel``, which covers its modified / inverse Brown-Conrady, F-theta
  and Kannala-Brandt models as the SDK itself projects (and ``rs.align`` aligns) with them.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Rectifier:
    """Where each pinhole pixel's ray lands in the recorded image: ``map_x``, ``map_y`` (H, W) float32 px."""

    map_x: np.ndarray
    map_y: np.ndarray

    @property
    def size_wh(self) -> tuple[int, int]:
        return self.map_x.shape[1], self.map_x.shape[0]

    def _remap(self, img: np.ndarray, interpolation: int) -> np.ndarray:
        if img.shape[:2] != self.map_x.shape:
            raise ValueError(f"image is {img.shape[1]}x{img.shape[0]} px, the rectification maps "
                             f"{self.size_wh[0]}x{self.size_wh[1]} px")
        return cv2.remap(img, self.map_x, self.map_y, interpolation=interpolation, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)

    def colour(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 resampled linearly."""
        return self._remap(rgb, cv2.INTER_LINEAR)

    def nearest(self, img: np.ndarray) -> np.ndarray:
        """(H, W) depth (float32 m) or ids (uint8 / uint16 / int32) resampled by nearest neighbour."""
        if img.dtype == np.int32:  # cv2.remap has no 32-bit integer images; ids below 2**24 are exact in float32
            return self._remap(img.astype(np.float32), cv2.INTER_NEAREST).astype(np.int32)
        return self._remap(img, cv2.INTER_NEAREST)


def opencv_rectifier(K: np.ndarray, distortion: np.ndarray, size_wh: tuple[int, int]) -> Rectifier:
    """OpenCV's Brown-Conrady ``distortion`` (k1 k2 p1 p2 [k3 ...]) undone onto the same pinhole ``K`` (3, 3)."""
    mx, my = cv2.initUndistortRectifyMap(np.asarray(K, np.float64), np.asarray(distortion, np.float64), None,
                                         np.asarray(K, np.float64), tuple(int(s) for s in size_wh), cv2.CV_32FC1)
    return Rectifier(mx, my)


def projection_rectifier(project: Callable[[float, float], tuple[float, float]], K: np.ndarray,
                         size_wh: tuple[int, int]) -> Rectifier:
    """The maps from a camera's own projection ``project(x, y) -> (u, v)``: the recorded pixel of the ray
    ``(x, y, 1)`` (camera frame, z forward); the pinhole pixel ``(u, v)`` has the ray ``K^-1 (u, v, 1)``."""
    w, h = (int(s) for s in size_wh)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    xs, ys = (np.arange(w) - cx) / fx, (np.arange(h) - cy) / fy
    mx, my = np.empty((h, w), np.float32), np.empty((h, w), np.float32)
    for r, y in enumerate(ys.tolist()):
        row = [project(x, y) for x in xs.tolist()]
        mx[r], my[r] = zip(*row)
    return Rectifier(mx, my)


__all__ = ["Rectifier", "opencv_rectifier", "projection_rectifier"]
