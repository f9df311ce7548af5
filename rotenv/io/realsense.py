"""RealSense recordings (``.bag``, or the rosbag2 ``.db3`` that librealsense 2.59's recorder writes) -> frame folders, through
``pyrealsense2`` (``pip install 'rotenv[realsense]'``), with instance masks from a mask folder.

librealsense's own playback reads the recording (``rs.config.enable_device_from_file(path,
repeat_playback=False)``, ``playback.set_real_time(False)`` so no frame is dropped); ``rs.align`` resamples
depth onto the colour camera (``align_to="color"``, the default: masks from an RGB segmenter are in colour
pixels) or colour onto the depth camera (``align_to="depth"``); the intrinsics are those of the aligned-to
stream's profile (``video_stream_profile.get_intrinsics()``: ``fx, fy, ppx, ppy``), depth is
``z16 * depth_frame.get_units()`` metres. Lens distortion of the aligned-to stream is undone onto the pinhole
camera ``fx, fy, ppx, ppy`` (:mod:`rotenv.io.rectify`): the maps are librealsense's own projection of each
pinhole pixel's ray (``rs2_project_point_to_pixel``, every model the SDK has, as ``rs.align`` uses them), the
resampling OpenCV's ``cv2.remap`` (colour linear; depth and masks nearest). Sources: librealsense ``wrappers/python/examples/align-depth2color.py``
and ``read_bag_example.py`` (github IntelRealSense/librealsense).

Masks (optional: without them the frames have none, and ``rotenv frames masks DIR`` makes them from the
imported, rectified frames): a folder of one 16-bit (or 8-bit) PNG per kept frame in the aligned-to stream's
recorded pixels (rectified with the images), 0
background and ``k`` for object ``k`` (``object_k``; the same id is the same object in every frame), named by
the colour frame number (``000123.png`` or ``123.png``) or, failing that, taken in sorted order. A recording has
no object poses and no gravity (a D435 has no IMU): sweep it with ``gravity="plane"``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.io.frame_stream import write_frame_stream
from rotenv.io.frames import FrameData, FrameFolderError, FrameObject
from rotenv.io.rectify import Rectifier, projection_rectifier

RECORDING_SUFFIXES = (".bag", ".db3")


def _import_rs():
    from rotenv.errors import MissingDependencyError

    try:
        import pyrealsense2 as rs
    except ImportError as e:
        raise MissingDependencyError(f"RealSense import needs pyrealsense2: pip install 'rotenv[realsense]' "
                                     f"(or pip install pyrealsense2) ({e})") from e
    return rs


@dataclass(frozen=True)
class RealSenseImportConfig:
    """``stride``: keep every n-th frame set; ``max_frames``: at most this many; ``align_to``: ``color`` | ``depth``;
    ``timeout_ms``: how long playback may take to deliver the next frame set before the recording is over."""

    stride: int = 1
    max_frames: int | None = None
    align_to: str = "color"
    timeout_ms: int = 2000

    def __post_init__(self) -> None:
        if self.align_to not in ("color", "depth"):
            raise RotenvInputError(f"align_to must be 'color' or 'depth', got {self.align_to!r}")
        if self.stride < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise RotenvInputError(f"stride and max_frames must be >= 1, got {self.stride}, {self.max_frames}")


class _Masks:
    def __init__(self, folder: Path) -> None:
        if not folder.is_dir():
            raise FrameFolderError(f"{folder}: mask folder not found (one instance PNG per frame; see docs/frames.md)")
        self.folder = folder
        self.files = sorted(folder.glob("*.png"))
        if not self.files:
            raise FrameFolderError(f"{folder}: no .png instance masks in the mask folder")

    def get(self, frame_number: int, order: int, shape: tuple[int, int]) -> np.ndarray:
        for name in (f"{frame_number:06d}.png", f"{frame_number}.png"):
            if (self.folder / name).is_file():
                path = self.folder / name
                break
        else:
            if order >= len(self.files):
                raise FrameFolderError(f"{self.folder}: no mask for frame number {frame_number} ({frame_number:06d}.png) "
                                       f"and only {len(self.files)} masks for frame {order} in order")
            path = self.files[order]
        m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if m is None or m.ndim != 2 or m.dtype not in (np.uint8, np.uint16):
            raise FrameFolderError(f"{path}: mask must be a single-channel 8- or 16-bit PNG, got "
                                   f"{None if m is None else (m.shape, m.dtype)}")
        if m.shape != shape:
            raise FrameFolderError(f"{path}: mask is {m.shape[1]}x{m.shape[0]} px, the aligned frame "
                                   f"{shape[1]}x{shape[0]} px")
        return m.astype(np.int32)


def _camera(profile, rs) -> tuple[np.ndarray, Rectifier | None, dict]:
    """The pinhole ``K`` (3, 3) of a stream profile, the :class:`Rectifier` that undoes its lens distortion (None
    when it has none) and what the distortion was (for the folder's provenance)."""
    intr = profile.as_video_stream_profile().get_intrinsics()
    K = np.array([[intr.fx, 0.0, intr.ppx], [0.0, intr.fy, intr.ppy], [0.0, 0.0, 1.0]])
    coeffs = [float(c) for c in intr.coeffs]
    distorted = intr.model != rs.distortion.none and any(abs(c) > 0.0 for c in coeffs)
    about = {"undistorted": distorted, "distortion_model": str(intr.model).rsplit(".", 1)[-1],
             "distortion": coeffs if distorted else None}
    if not distorted:
        return K, None, about
    rect = projection_rectifier(lambda x, y: rs.rs2_project_point_to_pixel(intr, [x, y, 1.0]), K,
                                (intr.width, intr.height))
    return K, rect, about


def realsense_frames(path: str | Path, masks: str | Path | None,
                     config: RealSenseImportConfig = RealSenseImportConfig(), about: dict | None = None):
    """Yield one :class:`FrameData` per kept frame set of the recording ``path`` (rectified; instance masks
    from the folder ``masks``, or none); ``about`` (a dict) gets the aligned-to stream's distortion."""
    rs = _import_rs()
    path = Path(path)
    if not path.is_file():
        raise FrameFolderError(f"{path}: RealSense recording not found")
    if path.suffix.lower() not in RECORDING_SUFFIXES:
        raise FrameFolderError(f"{path}: expected a RealSense recording ({', '.join(RECORDING_SUFFIXES)}), got "
                               f"{path.suffix!r}")
    mask_src = None if masks is None else _Masks(Path(masks))
    pipe, cfg = rs.pipeline(), rs.config()
    cfg.enable_device_from_file(str(path), repeat_playback=False)
    try:
        prof = pipe.start(cfg)
    except RuntimeError as e:
        raise FrameFolderError(f"{path}: librealsense cannot play this recording ({e})") from None
    try:
        prof.get_device().as_playback().set_real_time(False)
        kinds = {s.stream_type() for s in prof.get_streams()}
        for need in (rs.stream.color, rs.stream.depth):
            if need not in kinds:
                raise FrameFolderError(f"{path}: the recording has no {need} stream (streams: "
                                       f"{sorted(str(k) for k in kinds)}); rotenv needs colour and depth")
        to = rs.stream.color if config.align_to == "color" else rs.stream.depth
        align = rs.align(to)
        # the aligned-to stream's K and rectifier: its one profile serves the whole recording
        K, rect, distortion = _camera(prof.get_stream(to), rs)
        if about is not None:
            about.update(distortion)
        n_set = kept = 0
        while config.max_frames is None or kept < config.max_frames:
            ok, fs = pipe.try_wait_for_frames(config.timeout_ms)
            if not ok:
                break  # the recording is over
            n_set += 1
            if (n_set - 1) % config.stride:
                continue
            fs = align.process(fs)
            color, depth = fs.get_color_frame(), fs.get_depth_frame()
            if not color or not depth:
                continue
            rgb = np.asanyarray(color.get_data())
            fmt = color.profile.format()
            if fmt == rs.format.bgr8:
                rgb = rgb[..., ::-1]
            elif fmt != rs.format.rgb8:
                raise FrameFolderError(f"{path}: colour format {fmt} is not supported (record rgb8 or bgr8)")
            z = np.asanyarray(depth.get_data()).astype(np.float64) * float(depth.get_units())
            num = int(color.get_frame_number())
            inst = np.zeros(z.shape, np.int32) if mask_src is None else mask_src.get(num, kept, z.shape)
            z = z.astype(np.float32)
            if rect is not None:
                rgb, z = rect.colour(np.ascontiguousarray(rgb)), rect.nearest(z)
                inst = inst if mask_src is None else rect.nearest(inst)
            top = int(inst.max(initial=0))
            objs = tuple(FrameObject(f"object_{k}") for k in range(1, top + 1))
            kept += 1
            # the frame keeps the recording's unit: a D405's 0.1 mm counts are not rounded to the folder's 1 mm
            yield FrameData(rgb=np.ascontiguousarray(rgb, dtype=np.uint8), depth_m=z, instance=inst,
                            K=K, objects=objs, frame_id=f"{num:06d}", depth_unit_m=float(depth.get_units()),
                            timestamp_ns=int(round(color.get_timestamp() * 1e6)))
    finally:
        pipe.stop()


def import_realsense(path: str | Path, out_dir: str | Path, masks: str | Path | None,
                     config: RealSenseImportConfig = RealSenseImportConfig()) -> tuple[Path, int]:
    """Convert a RealSense recording (and its mask folder, if any) into the frame folder ``out_dir``."""
    source = {"kind": "realsense", "recording": str(path), "masks": None if masks is None else str(masks),
              "align_to": config.align_to}
    # the first frame set adds the distortion to ``source``; write_frame_folder reads it after the last frame
    frames = realsense_frames(path, masks, config, about=source)
    return write_frame_stream(out_dir, frames, f"{path}: the recording holds no colour + depth frame set",
                              depth_format="png", source=source)


__all__ = ["RECORDING_SUFFIXES", "RealSenseImportConfig", "import_realsense", "realsense_frames"]
