"""BOP images -> frames: :func:`frame_from_bop_image` converts one image's arrays, :func:`import_bop` a whole
scene read with :func:`rotenv.io.bop.read_scene`.

A BOP scene reader yields per image: the RGB, the depth in metres, ``K``, and per annotated object its
``obj_id``, its visible mask (``mask_visib/``), its pose ``cam_R_m2c`` / ``cam_t_m2c`` (model -> camera; BOP
stores R row-major and t in mm: convert t to metres first) and the object model's vertices (metres); the world
-> camera pose ``cam_R_w2c`` / ``cam_t_w2c`` where the scene has it. :func:`frame_from_bop_image` turns that
into a :class:`~rotenv.io.frames.FrameData`: instance ids in annotation order, and each pose re-expressed in
rotenv's canonical frame (``docs/conventions.md``): origin at the model's bounding-box centre, axes those of the
model (BOP models have no declared upright, so the model's +Z is taken as up), ``scale_m`` its largest extent,
``X_cam = scale_m R_cam_obj C + t_cam_obj_m`` for canonical points ``C = (V - centre) / scale_m``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.io.frames import FrameData, FrameFolderError, FrameObject, write_frame_folder


@dataclass(frozen=True)
class BopImageObject:
    """One annotated object: ``obj_id``, ``mask_visib`` (H, W) bool, ``R_m2c`` (3, 3), ``t_m2c_m`` (3,) metres,
    ``model_vertices_m`` (V, 3) model vertices in metres (model frame), or None when the model is not at hand."""

    obj_id: int
    mask_visib: np.ndarray
    R_m2c: np.ndarray
    t_m2c_m: np.ndarray
    model_vertices_m: np.ndarray | None = None


def canonical_from_model(vertices_m: np.ndarray) -> tuple[np.ndarray, float]:
    """(bounding-box centre (3,) m, largest extent m) of a model's vertices: the canonical frame's origin and scale."""
    V = np.asarray(vertices_m, dtype=np.float64)
    lo, hi = V.min(axis=0), V.max(axis=0)
    return (lo + hi) / 2.0, float((hi - lo).max())


def frame_from_bop_image(rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray, objects: Sequence[BopImageObject],
                         R_w2c: np.ndarray | None = None, t_w2c_m: np.ndarray | None = None,
                         frame_id: str = "") -> FrameData:
    """One BOP image as a :class:`FrameData` (object ``i`` = mask id ``i + 1``, named ``obj_<obj_id>_<k>``; the
    world's gravity, if known, goes to :func:`rotenv.io.frames.write_frame_folder`). Where masks overlap, the
    later annotation wins (BOP's visible masks do not overlap)."""
    h, w = np.shape(depth_m)
    inst = np.zeros((h, w), dtype=np.int32)
    objs, seen = [], {}
    for i, o in enumerate(objects):
        m = np.asarray(o.mask_visib, dtype=bool)
        if m.shape != (h, w):
            raise FrameFolderError(f"BOP image {frame_id!r} object {i} (obj_id {o.obj_id}): mask_visib is "
                                   f"{m.shape[1]}x{m.shape[0]} px, the image {w}x{h} px")
        inst[m] = i + 1
        R = np.asarray(o.R_m2c, dtype=np.float64)
        t = np.asarray(o.t_m2c_m, dtype=np.float64)
        k = seen[o.obj_id] = seen.get(o.obj_id, -1) + 1
        if o.model_vertices_m is not None:
            c, s = canonical_from_model(o.model_vertices_m)
            objs.append(FrameObject(f"obj_{o.obj_id:06d}_{k}", kind=f"obj_{o.obj_id:06d}", R_cam_obj=R,
                                    t_cam_obj_m=R @ c + t, scale_m=s))
        else:  # no model: the model frame's origin stands in for the box centre, no scale
            objs.append(FrameObject(f"obj_{o.obj_id:06d}_{k}", kind=f"obj_{o.obj_id:06d}", R_cam_obj=R, t_cam_obj_m=t))
    T = None
    if R_w2c is not None and t_w2c_m is not None:
        R_wc = np.asarray(R_w2c, dtype=np.float64).T
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R_wc, -R_wc @ np.asarray(t_w2c_m, dtype=np.float64)
    return FrameData(rgb=np.asarray(rgb, dtype=np.uint8), depth_m=np.asarray(depth_m, dtype=np.float32), instance=inst,
                     K=np.asarray(K, dtype=np.float64), objects=tuple(objs), T_world_cam=T, frame_id=frame_id).check(
        f"BOP image {frame_id!r}")


@dataclass(frozen=True)
class BopImportConfig:
    """``stride`` / ``max_frames``: which images of the scene; ``models_dir``: the dataset's ``models/`` (default:
    ``<scene>/../../models`` when it exists); ``gravity_world``: the world's gravity for ``cam_R_w2c`` (default:
    ``(0, 0, -1)`` for a ``rotenv export`` dataset, whose world is the simulator's, else unknown)."""

    stride: int = 1
    max_frames: int | None = None
    models_dir: str | None = None
    gravity_world: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.stride < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise RotenvInputError(f"stride and max_frames must be >= 1, got {self.stride}, {self.max_frames}")


def import_bop(scene_dir: str | Path, out_dir: str | Path, config: BopImportConfig = BopImportConfig()) -> tuple[Path, int]:
    """Convert a BOP scene folder (read by :func:`rotenv.io.bop.read_scene`) into the frame folder ``out_dir``:
    one frame per image, objects from ``scene_gt.json`` with their ``mask_visib`` masks and the models'
    canonical frames."""
    from rotenv.io.bop import read_scene

    d = Path(scene_dir)
    models = Path(config.models_dir) if config.models_dir else d.parent.parent / "models"
    scene = read_scene(d, models if models.is_dir() else None)
    g = config.gravity_world
    if g is None and (d.parent.parent / "rotenv_export.json").is_file():
        g = (0.0, 0.0, -1.0)  # rotenv export: the simulator's world
    images = scene.images[:: config.stride][: config.max_frames]
    frames, verts = [], {}
    for im in images:
        if im.depth_m is None:
            raise FrameFolderError(f"{d / 'depth'}: image {im.im_id} has no depth image (rotenv's frames need depth)")
        objs = []
        for o in im.objects:
            if o.mask_visib is None:
                raise FrameFolderError(f"{d / 'mask_visib'}: no {im.im_id:06d}_{o.gt_idx:06d}.png (the visible mask "
                                       f"of obj_id {o.obj_id})")
            if o.obj_id not in verts:
                model = scene.models.get(o.obj_id)
                verts[o.obj_id] = None if model is None else np.asarray(model.mesh_m().vertices)
            objs.append(BopImageObject(o.obj_id, o.mask_visib, o.R_m2c, o.t_m2c_m, verts[o.obj_id]))
        frames.append(frame_from_bop_image(im.rgb, im.depth_m, im.K, objs, im.R_w2c, im.t_w2c_m,
                                           frame_id=f"{im.im_id:06d}"))
    if not frames:
        raise FrameFolderError(f"{d}: the BOP scene holds no image")
    path = write_frame_folder(out_dir, frames, depth_format="npy", gravity_world=g,
                              source={"kind": "bop", "scene": str(d), "models": str(models) if models.is_dir() else None})
    return path, len(frames)


__all__ = ["BopImageObject", "BopImportConfig", "canonical_from_model", "frame_from_bop_image", "import_bop"]
