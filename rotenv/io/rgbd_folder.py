"""Plain RGB-D folders (TUM RGB-D, Open3D / Redwood, GraspNet-style exports) -> frame folders
(``rotenv frames import SRC DIR --kind folder``).

A source folder holds colour images and 16-bit depth images registered to them (same size, same camera)::

    SRC/rgb/ | color/ | colour/ | image/ | images/   colour PNG / JPG
    SRC/depth/                                      16-bit depth PNG, one per colour image
    SRC/<intrinsics file>                           see below

Pairs: colour and depth files with the same stem; else, where every stem is a timestamp in seconds (TUM
names files so), each colour image with the nearest depth image within 0.02 s (TUM's ``associate.py``
default); else, with as many depth as colour files, in sorted order.

Intrinsics (the first of :data:`INTRINSICS_FILES` found, or ``intrinsics=FILE``):

* JSON: ``{"fx", "fy", "cx", "cy"}``, or ``{"K": 3x3 (or 9 numbers, row-major)}``, or Open3D's
  ``PinholeCameraIntrinsic`` (``{"width", "height", "intrinsic_matrix": 9 numbers, column-major}``);
  optionally ``"distortion"`` (OpenCV order ``k1 k2 p1 p2 [k3 ...]``) and the depth unit as
  ``"depth_unit_m"`` (metres per count) or ``"depth_scale"`` (counts per metre: Open3D's ``depth_scale``,
  GraspNet's ``factor_depth``);
* text: nine numbers (a 3x3 K, row-major), or one line ``fx fy cx cy [k1 k2 p1 p2 k3]`` (TUM's calibration
  table); ``#`` starts a comment.

Lens distortion is undone with OpenCV onto the same pinhole ``K`` (:mod:`rotenv.io.rectify`:
``cv2.initUndistortRectifyMap``; colour resampled linearly, depth by nearest neighbour so that no depth is
mixed across an edge). Depth unit: the
one given (``depth_unit_m``), else the intrinsics file's, else 1 mm, assumed and said so; the first frame's
median depth must be plausible for a table-top view (the error names the unit and the common ones that
would fit: TUM writes 1/5000 m, a D405 0.1 mm). Frames get no masks: ``rotenv frames masks DIR`` makes them.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.io.frame_images import FrameFolderError, check_depth_plausible, read_depth, read_png
from rotenv.io.frame_stream import write_frame_stream
from rotenv.io.frames import DEFAULT_DEPTH_UNIT_M, FrameData
from rotenv.io.rectify import opencv_rectifier

COLOUR_DIRS = ("rgb", "color", "colour", "image", "images")
DEPTH_DIR = "depth"
INTRINSICS_FILES = ("intrinsics.json", "camera.json", "camera_intrinsic.json", "K.txt", "cam_K.txt", "camera.txt")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: TUM's associate.py: colour and depth stamps at most this far apart (s) are a pair
MAX_STAMP_GAP_S = 0.02


@dataclass(frozen=True)
class FolderImportConfig:
    """``stride``: keep every n-th pair; ``max_frames``: at most this many; ``depth_unit_m``: metres per depth
    count (overrides the intrinsics file's); ``intrinsics``: the intrinsics file (default: found in the folder)."""

    stride: int = 1
    max_frames: int | None = None
    depth_unit_m: float | None = None
    intrinsics: str | None = None

    def __post_init__(self) -> None:
        if self.stride < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise RotenvInputError(f"stride and max_frames must be >= 1, got {self.stride}, {self.max_frames}")
        if self.depth_unit_m is not None and not self.depth_unit_m > 0:
            raise RotenvInputError(f"depth_unit_m must be a positive number of metres per count, got {self.depth_unit_m}")


@dataclass(frozen=True)
class Camera:
    """What an intrinsics file says: ``K`` (3, 3), ``distortion`` (OpenCV order, None when none), the image
    size where given, the depth unit where given (metres per count), and the file."""

    K: np.ndarray
    distortion: np.ndarray | None
    size: tuple[int, int] | None
    depth_unit_m: float | None
    path: Path


def is_rgbd_folder(p: Path) -> bool:
    """Whether ``p`` looks like a plain RGB-D folder: a ``depth/`` and a colour folder in it."""
    return (p / DEPTH_DIR).is_dir() and any((p / d).is_dir() for d in COLOUR_DIRS)


def _numbers(x, where: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise FrameFolderError(f"{where}: expected numbers, got {x!r:.80}") from None
    if not np.isfinite(a).all():
        raise FrameFolderError(f"{where}: expected finite numbers, got {a.tolist()}")
    return a


def _K(fx, fy, cx, cy) -> np.ndarray:
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def read_camera_file(path: str | Path) -> Camera:
    """Read an intrinsics file (JSON or text, the module docstring's conventions)."""
    path = Path(path)
    if not path.is_file():
        raise FrameFolderError(f"{path}: intrinsics file not found")
    text = path.read_text()
    dist = size = unit = None
    if path.suffix.lower() == ".json":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise FrameFolderError(f"{path}: not valid JSON ({e})") from None
        if not isinstance(d, dict):
            raise FrameFolderError(f"{path}: expected a JSON object, got {type(d).__name__}")
        if "intrinsic_matrix" in d:  # Open3D PinholeCameraIntrinsic: column-major
            m = _numbers(d["intrinsic_matrix"], f"{path}.intrinsic_matrix")
            if m.size != 9:
                raise FrameFolderError(f"{path}.intrinsic_matrix: expected 9 numbers (column-major), got {m.size}")
            K = m.reshape(3, 3).T
        elif "K" in d:
            m = _numbers(d["K"], f"{path}.K")
            if m.size != 9:
                raise FrameFolderError(f"{path}.K: expected a 3x3 matrix (9 numbers, row-major), got {m.size}")
            K = m.reshape(3, 3)
        elif all(k in d for k in ("fx", "fy", "cx", "cy")):
            K = _K(*(_numbers(d[k], f"{path}.{k}") for k in ("fx", "fy", "cx", "cy")))
        else:
            raise FrameFolderError(f"{path}: no intrinsics: expected 'K', 'intrinsic_matrix' (Open3D) or fx, fy, cx, "
                                   f"cy (keys present: {sorted(d)})")
        for k in ("distortion", "dist_coeffs", "coeffs"):
            if k in d:
                dist = _numbers(d[k], f"{path}.{k}").ravel()
        if "width" in d and "height" in d:
            size = (int(d["width"]), int(d["height"]))
        if "depth_unit_m" in d and "depth_scale" in d:
            raise FrameFolderError(f"{path}: give depth_unit_m (metres per count) or depth_scale (counts per metre), "
                                   "not both")
        if "depth_unit_m" in d:
            unit = float(_numbers(d["depth_unit_m"], f"{path}.depth_unit_m"))
        elif "depth_scale" in d:
            scale = float(_numbers(d["depth_scale"], f"{path}.depth_scale"))
            if not scale > 0:
                raise FrameFolderError(f"{path}.depth_scale: expected counts per metre > 0, got {scale}")
            unit = 1.0 / scale
        if unit is not None and not unit > 0:
            raise FrameFolderError(f"{path}.depth_unit_m: expected metres per count > 0, got {unit}")
    else:
        rows = [r for r in (ln.split("#")[0].split() for ln in text.splitlines()) if r]
        if not rows or not all(_is_float(v) for r in rows for v in r):
            raise FrameFolderError(f"{path}: expected numbers (and # comments): a 3x3 K or 'fx fy cx cy [k1 k2 p1 p2 k3]'")
        vals = _numbers([float(v) for r in rows for v in r], str(path))
        looks_like_K = vals.size == 9 and vals[8] == 1 and not np.any(vals[[1, 3, 6, 7]])
        if looks_like_K and len(rows) in (1, 3):
            K = vals.reshape(3, 3)
        elif len(rows) == 1 and vals.size in (4, 5, 8, 9):  # TUM's table: fx fy cx cy [d0 .. d4]
            K = _K(*vals[:4])
            dist = vals[4:] if vals.size > 4 else None
        else:
            raise FrameFolderError(f"{path}: expected nine numbers (a 3x3 K) or one line 'fx fy cx cy [k1 k2 p1 p2 k3]', "
                                   f"got {len(rows)} line(s) with {vals.size} numbers")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9 or np.any(K[2, :2] != 0):
        raise FrameFolderError(f"{path}: not a pinhole matrix (fx, fy > 0, last row 0 0 1): {K.tolist()}")
    if dist is not None and not np.any(dist):
        dist = None
    return Camera(K, dist, size, unit, path)


def _is_float(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def _pairs(src: Path) -> list[tuple[Path, Path]]:
    cdir = next((src / d for d in COLOUR_DIRS if (src / d).is_dir()), None)
    if cdir is None or not (src / DEPTH_DIR).is_dir():
        raise FrameFolderError(f"{src}: a plain RGB-D folder needs a colour folder ({'/, '.join(COLOUR_DIRS)}/) and "
                               f"{DEPTH_DIR}/ in it")
    colour = sorted(p for p in cdir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    depth = sorted(p for p in (src / DEPTH_DIR).iterdir() if p.suffix.lower() == ".png")
    if not colour or not depth:
        raise FrameFolderError(f"{src}: {len(colour)} colour images in {cdir.name}/ and {len(depth)} depth PNGs in "
                               f"{DEPTH_DIR}/; need both")
    by_stem = {p.stem: p for p in depth}
    if all(p.stem in by_stem for p in colour):
        return [(p, by_stem[p.stem]) for p in colour]
    if all(_is_float(p.stem) for p in colour + depth):  # TUM: timestamps; the nearest within 0.02 s
        t = np.array([float(p.stem) for p in depth])
        out = []
        for p in colour:
            j = int(np.argmin(np.abs(t - float(p.stem))))
            if abs(t[j] - float(p.stem)) <= MAX_STAMP_GAP_S:
                out.append((p, depth[j]))
        if not out:
            raise FrameFolderError(f"{src}: no colour and depth timestamps within {MAX_STAMP_GAP_S} s of each other")
        return out
    if len(colour) == len(depth):
        return list(zip(colour, depth))
    raise FrameFolderError(f"{src}: cannot pair {len(colour)} colour with {len(depth)} depth images (no common file "
                           "names, no timestamps, different counts)")


def rgbd_folder_frames(src: str | Path, config: FolderImportConfig = FolderImportConfig()):
    """``(camera, unit_m, unit_from, frames)``: the camera read, the depth unit used and where it came from
    (``given`` / the intrinsics file / ``assumed``), and a generator of :class:`FrameData` (undistorted,
    depth in metres, no masks)."""
    src = Path(src)
    if not src.is_dir():
        raise FrameFolderError(f"{src}: RGB-D source folder not found")
    if config.intrinsics is not None:
        cam = read_camera_file(config.intrinsics)
    else:
        found = next((src / n for n in INTRINSICS_FILES if (src / n).is_file()), None)
        if found is None:
            raise FrameFolderError(f"{src}: no intrinsics file ({', '.join(INTRINSICS_FILES)}); give one with "
                                   "--intrinsics FILE")
        cam = read_camera_file(found)
    if config.depth_unit_m is not None:
        unit, unit_from = float(config.depth_unit_m), "given"
    elif cam.depth_unit_m is not None:
        unit, unit_from = cam.depth_unit_m, f"{cam.path.name}"
    else:
        unit, unit_from = DEFAULT_DEPTH_UNIT_M, "assumed (1 mm: no depth unit given or in the intrinsics file)"
    pairs = _pairs(src)[::config.stride][:config.max_frames]

    def frames():
        rectifier = None
        for k, (cp, dp) in enumerate(pairs):
            rgb = read_png(cp, f"{cp}", color=True)
            z = read_depth(dp, f"{dp}", unit)
            if z.shape != rgb.shape[:2]:
                raise FrameFolderError(f"{dp}: depth is {z.shape[1]}x{z.shape[0]} px, colour {cp.name} "
                                       f"{rgb.shape[1]}x{rgb.shape[0]} px; register the depth to the colour camera first")
            if cam.size is not None and cam.size != (rgb.shape[1], rgb.shape[0]):
                raise FrameFolderError(f"{cp}: image is {rgb.shape[1]}x{rgb.shape[0]} px, {cam.path.name} says "
                                       f"{cam.size[0]}x{cam.size[1]}")
            if k == 0:
                check_depth_plausible(z, f"{dp} (depth unit {unit:g} m, {unit_from})", unit)
            if cam.distortion is not None:
                if rectifier is None:
                    rectifier = opencv_rectifier(cam.K, cam.distortion, (z.shape[1], z.shape[0]))
                rgb, z = rectifier.colour(rgb), rectifier.nearest(z)
            yield FrameData(rgb=np.ascontiguousarray(rgb), depth_m=z, instance=np.zeros(z.shape, np.int32), K=cam.K,
                            frame_id=cp.stem, depth_unit_m=unit)

    return cam, unit, unit_from, frames()


def import_rgbd_folder(src: str | Path, out_dir: str | Path,
                       config: FolderImportConfig = FolderImportConfig()) -> tuple[Path, int]:
    """Convert the plain RGB-D folder ``src`` into the frame folder ``out_dir`` (no masks yet)."""
    cam, unit, unit_from, frames = rgbd_folder_frames(src, config)
    return write_frame_stream(out_dir, frames, f"{src}: no frames to import (stride {config.stride})",
                              depth_format="png", depth_unit_m=unit, source={
        "kind": "folder", "source": str(src), "intrinsics": str(cam.path), "depth_unit_m": unit,
        "depth_unit_from": unit_from, "undistorted": cam.distortion is not None,
        "distortion": None if cam.distortion is None else cam.distortion.tolist()})


__all__ = ["Camera", "FolderImportConfig", "INTRINSICS_FILES", "import_rgbd_folder", "is_rgbd_folder",
           "read_camera_file", "rgbd_folder_frames"]
