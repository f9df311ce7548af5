"""``rotenv frames import SOURCE DIR``: convert a recording into a frame folder, its kind detected or given.

Kinds (each a lazy ``module:function``, imported only when used):

* ``adt`` -- an Aria Digital Twin sequence folder (:mod:`rotenv.io.adt`, needs projectaria-tools);
* ``realsense`` -- a RealSense ``.bag`` / ``.db3`` recording plus a mask folder (:mod:`rotenv.io.realsense`,
  needs pyrealsense2);
* ``bop`` -- a BOP scene folder (``scene_camera.json``, ``scene_gt.json``, ``rgb/``, ``depth/``, ``mask_visib/``;
  :mod:`rotenv.io.bop_frames` over :func:`rotenv.io.bop.read_scene`);
* ``folder`` -- a plain RGB-D folder (colour + 16-bit depth images and an intrinsics file: TUM, Open3D /
  Redwood, GraspNet-style; :mod:`rotenv.io.rgbd_folder`), without masks (``rotenv frames masks`` makes them).

Any other source plugs in the same way: produce :class:`rotenv.io.frames.FrameData` per image (rgb, depth in
metres, instance mask, K, object poses) and pass them to :func:`rotenv.io.frames.write_frame_folder`
(:func:`import_frame_data` does exactly that).
"""
from __future__ import annotations

import importlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from rotenv.config import config_from_kwargs
from rotenv.errors import UnknownNameError
from rotenv.io.frames import FrameData, FrameFolderError, write_frame_folder

#: files whose presence marks an ADT sequence folder (projectaria_tools AriaDigitalTwinDataFileNames.h)
_ADT_MARKERS = ("metadata.json", "gt-metadata.json", "video.vrs", "aria_trajectory.csv", "3d_bounding_box.csv",
                "scene_objects.csv", "depth_images.vrs", "segmentations.vrs")


def detect_kind(source: str | Path) -> str:
    """``realsense`` for a ``.bag`` / ``.db3`` file, ``bop`` for a BOP scene folder, ``adt`` for a folder with
    ADT's files, ``folder`` for one with a colour and a ``depth/`` folder; else an error."""
    p = Path(source)
    if p.is_file() and p.suffix.lower() in (".bag", ".db3"):
        return "realsense"
    if p.is_dir():
        names = {q.name for q in p.iterdir()}
        if {"scene_camera.json", "scene_gt.json"} <= names:
            return "bop"
        if len(names & set(_ADT_MARKERS)) >= 2:
            return "adt"
        from rotenv.io.rgbd_folder import COLOUR_DIRS, is_rgbd_folder

        if is_rgbd_folder(p):
            return "folder"
        raise FrameFolderError(f"{p}: a folder, but not a BOP scene (scene_camera.json + scene_gt.json), an ADT sequence "
                               f"(two of {list(_ADT_MARKERS)}) or a plain RGB-D folder (depth/ and one of "
                               f"{'/, '.join(COLOUR_DIRS)}/); give --kind ({', '.join(IMPORT_KINDS)})")
    if not p.exists():
        raise FrameFolderError(f"{p}: source not found")
    raise FrameFolderError(f"{p}: cannot tell the source kind from {p.suffix!r}; give --kind ({', '.join(IMPORT_KINDS)})")


@dataclass(frozen=True)
class FrameImporter:
    """One source kind: its converter (``"module:function"``, imported when used), the converter's options
    dataclass, its name in messages and where its instance masks come from (``own_masks``: the source's own,
    or "" when a mask folder must be given and is passed to the converter after ``out_dir``)."""

    target: str
    config: str
    what: str
    own_masks: str = ""


IMPORTERS = {
    "adt": FrameImporter("rotenv.io.adt:import_adt", "rotenv.io.adt:AdtImportConfig", "ADT",
                         "ADT has its own instance segmentation"),
    "realsense": FrameImporter("rotenv.io.realsense:import_realsense", "rotenv.io.realsense:RealSenseImportConfig",
                               "RealSense"),
    "bop": FrameImporter("rotenv.io.bop_frames:import_bop", "rotenv.io.bop_frames:BopImportConfig", "BOP",
                         "a BOP scene has its mask_visib/ masks"),
    "folder": FrameImporter("rotenv.io.rgbd_folder:import_rgbd_folder", "rotenv.io.rgbd_folder:FolderImportConfig",
                            "RGB-D folder", "a plain RGB-D folder is imported without masks: run `rotenv frames masks "
                            "DIR` on the result"),
}


def _resolve(target: str):
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def import_frames(source: str | Path, out_dir: str | Path, kind: str | None = None, masks: str | Path | None = None,
                  stride: int = 1, max_frames: int | None = None, options: Mapping | None = None) -> tuple[Path, str, int]:
    """Convert ``source`` into the frame folder ``out_dir``; returns (index path, kind, number of frames).
    ``options``: further fields of the kind's import config (:class:`rotenv.io.adt.AdtImportConfig`,
    :class:`rotenv.io.realsense.RealSenseImportConfig`, :class:`rotenv.io.bop_frames.BopImportConfig`,
    :class:`rotenv.io.rgbd_folder.FolderImportConfig`)."""
    kind = detect_kind(source) if kind is None else kind
    if kind not in IMPORTERS:
        raise UnknownNameError("frame source kind", kind, IMPORT_KINDS)
    spec = IMPORTERS[kind]
    if spec.own_masks and masks is not None:
        raise FrameFolderError(f"--masks is for sources without instance masks; {spec.own_masks}")
    config = config_from_kwargs(_resolve(spec.config), {"stride": int(stride), "max_frames": max_frames,
                                                        **dict(options or {})}, f"{spec.what} import options")
    convert = _resolve(spec.target)
    path, n = convert(source, out_dir, config) if spec.own_masks else convert(source, out_dir, masks, config)
    return path, kind, n


def import_frame_data(frames: Iterable[FrameData], out_dir: str | Path, *, source: Mapping | None = None,
                      gravity_world=None, depth_format: str = "png") -> Path:
    """The interface for other readers (e.g. BOP scenes): per-image :class:`FrameData` -> a frame folder."""
    return write_frame_folder(out_dir, frames, depth_format=depth_format, gravity_world=gravity_world, source=source)


IMPORT_KINDS = tuple(IMPORTERS)

__all__ = ["FrameImporter", "IMPORTERS", "IMPORT_KINDS", "detect_kind", "import_frame_data", "import_frames"]
