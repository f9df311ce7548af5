"""BOP scenes: write them and read them back (the BOP dataset format, ``docs/bop.md``).

Format source: github thodan/bop_toolkit, ``docs/bop_datasets_format.md`` (bop_toolkit itself is not on the
package index, so the files are written and read here). Conventions of that format, which this module
keeps at its boundary (rotenv's own code works in metres):

* model, camera and world frames are right-handed; the camera frame is OpenCV's (x right, y down, z forward);
* ``cam_R_m2c``, ``cam_R_w2c``, ``cam_K``: 3x3 matrices saved **row-wise** as 9 numbers;
* ``cam_t_m2c``, ``cam_t_w2c``, model vertices, ``models_info`` extents and diameters: **millimetres**;
* ``x_cam = R_m2c @ x_model + t_m2c`` and ``s [u, v, 1]^T = K (R_m2c x + t_m2c)``;
* depth PNGs are 16-bit; ``depth_mm = png * depth_scale``; 0 = no reading;
* masks are ``mask/{im_id:06d}_{gt_idx:06d}.png`` (the silhouette) and ``mask_visib/`` (its visible part),
  255 inside; ``gt_idx`` is the object's position in ``scene_gt.json[im_id]``;
* ``scene_gt_info.json`` as the toolkit's ``scripts/calc_gt_info.py``: boxes ``[x, y, xmax - xmin, ymax -
  ymin]`` (``misc.calc_2d_bbox``), ``[-1, -1, -1, -1]`` when nothing is visible, ``px_count_all`` and
  ``bbox_obj`` of the whole silhouette on a canvas three times the image (unclipped), ``visib_fract =
  px_count_visib / px_count_all``.

Reader API (for any BOP scene folder, not only rotenv's exports)::

    scene = read_scene("DIR/test/000000", models_dir="DIR/models")
    for im in scene.images:          # BopImage, sorted by im_id
        im.rgb, im.depth_m, im.K      # (H, W, 3) uint8, (H, W) float32 metres (0 = none), (3, 3)
        im.R_w2c, im.t_w2c_m          # world -> camera (None when scene_camera.json has no cam_R_w2c)
        for gt in im.objects:         # BopObject: obj_id, R_m2c (3, 3), t_m2c_m (3,), mask, mask_visib
            ...
    scene.models[obj_id]              # BopModel: info (models_info.json entry), path; .mesh_m() in metres

Missing files and fields raise :class:`BopFormatError` naming the file and the field.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from rotenv.errors import RotenvInputError

MM_PER_M = 1000.0
#: depth PNG unit written by :func:`write_depth_png`: 0.1 mm (16 bits reach 6.55 m)
DEPTH_SCALE_MM = 0.1


class BopFormatError(RotenvInputError):
    """A BOP scene or model folder that lacks a file or a field, or holds one of the wrong shape."""


# -- writing
def _rows(M: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(M, dtype=np.float64).reshape(-1)]


def write_json(path: Path, obj) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(obj, indent=1, sort_keys=True) + "\n")


def write_rgb_png(path: Path, rgb: np.ndarray) -> None:
    import cv2

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):
        raise OSError(f"could not write {path}")


def write_depth_png(path: Path, depth_m: np.ndarray, depth_scale_mm: float = DEPTH_SCALE_MM) -> None:
    """16-bit depth PNG with ``png * depth_scale_mm = depth in mm``; depth beyond the 16-bit range or not
    finite is written as 0 (no reading)."""
    import cv2

    d = np.asarray(depth_m, dtype=np.float64) * MM_PER_M / depth_scale_mm
    d = np.where(np.isfinite(d) & (d > 0) & (d < 65535.5), np.round(d), 0).astype(np.uint16)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), d):
        raise OSError(f"could not write {path}")


def write_mask_png(path: Path, mask: np.ndarray) -> None:
    import cv2

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.where(mask, 255, 0).astype(np.uint8)):
        raise OSError(f"could not write {path}")


def camera_entry(K: np.ndarray, R_w2c: np.ndarray, t_w2c_m: np.ndarray,
                 depth_scale_mm: float = DEPTH_SCALE_MM) -> dict:
    """One ``scene_camera.json`` entry."""
    return {"cam_K": _rows(K), "cam_R_w2c": _rows(R_w2c), "cam_t_w2c": _rows(np.asarray(t_w2c_m) * MM_PER_M),
            "depth_scale": float(depth_scale_mm)}


def gt_entry(obj_id: int, R_m2c: np.ndarray, t_m2c_m: np.ndarray) -> dict:
    """One object of a ``scene_gt.json`` image: ``cam_R_m2c`` row-wise, ``cam_t_m2c`` in mm."""
    return {"obj_id": int(obj_id), "cam_R_m2c": _rows(R_m2c), "cam_t_m2c": _rows(np.asarray(t_m2c_m) * MM_PER_M)}


def calc_2d_bbox(mask: np.ndarray, origin: tuple[int, int] = (0, 0)) -> list[int]:
    """``[x, y, w, h]`` of the set pixels as bop_toolkit's ``misc.calc_2d_bbox`` (unclipped): ``w = xmax -
    xmin``, ``h = ymax - ymin`` (a one-pixel mask is 0 wide); ``[-1, -1, -1, -1]`` for an empty mask (as
    ``scripts/calc_gt_info.py``). ``origin = (u0, v0)``: the image pixel of ``mask[0, 0]`` (an enlarged canvas)."""
    ys, xs = np.nonzero(mask)
    if not len(xs):
        return [-1, -1, -1, -1]
    x0, y0 = int(xs.min()) + origin[0], int(ys.min()) + origin[1]
    return [x0, y0, int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def canvas(shape: tuple[int, int]) -> tuple[tuple[int, int], tuple[int, int]]:
    """BOP's enlarged canvas for an (H, W) image (``calc_gt_info.py``: 3 W x 3 H, the image in the middle):
    ``(shape (3H, 3W), origin (-W, -H))`` for :func:`rotenv.sim.raster.rasterize_depth`."""
    h, w = shape
    return (3 * h, 3 * w), (-w, -h)


def crop_canvas(large: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The image part (H, W) of a :func:`canvas` array."""
    h, w = shape
    return large[h:2 * h, w:2 * w]


def gt_info_entry(mask_large: np.ndarray, mask_visib: np.ndarray, depth_m: np.ndarray) -> dict:
    """One object of a ``scene_gt_info.json`` image, as ``calc_gt_info.py`` computes it: ``mask_large`` the
    full silhouette on the :func:`canvas` (3H, 3W), ``mask_visib`` (H, W) its visible part, ``depth_m`` the
    image's depth (0 = none). ``px_count_all`` counts the silhouette also outside the image, ``bbox_obj`` is
    its unclipped box (``[-1]*4`` when nothing is visible, as the toolkit), ``px_count_valid`` the silhouette's
    in-image pixels with depth, ``visib_fract = px_count_visib / px_count_all``."""
    shape = np.shape(mask_visib)
    mask = crop_canvas(mask_large, shape)
    n_all, n_vis = int(mask_large.sum()), int(mask_visib.sum())
    h, w = shape
    return {"bbox_obj": calc_2d_bbox(mask_large, (-w, -h)) if n_vis else [-1, -1, -1, -1],
            "bbox_visib": calc_2d_bbox(mask_visib), "px_count_all": n_all,
            "px_count_valid": int((mask & (np.asarray(depth_m) > 0)).sum()), "px_count_visib": n_vis,
            "visib_fract": float(n_vis / n_all) if n_all else 0.0}


def silhouette(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, shape: tuple[int, int],
               origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """(H, W) bool silhouette of a mesh in the camera frame (z > 0), occlusion ignored, as BOP's ``mask/``:
    the pixels whose centres (integer coordinates) a projected triangle covers, as the renderer's
    segmentation (``mask_visib/``) rasterises; ``origin``: the image pixel of ``[0, 0]`` (see
    :func:`rotenv.sim.raster.rasterize_depth`)."""
    from rotenv.sim.raster import silhouette as raster

    return raster(vertices_cam, faces, K, shape, origin)


def model_info(vertices_mm: np.ndarray, symmetry: str = "none") -> dict:
    """A ``models_info.json`` entry: extents (mm), diameter (largest vertex distance, mm) and symmetries.

    ``symmetry`` is rotenv's: ``"none"``, ``"z2"`` (a half turn about the model's Z; ``symmetries_discrete``
    holds the 4x4 row-wise transform, translation in mm) or ``"axial_z"`` (a solid of revolution about Z;
    ``symmetries_continuous`` holds ``{"axis": [0, 0, 1], "offset": [0, 0, 0]}``)."""
    from scipy.spatial import ConvexHull
    from scipy.spatial.distance import pdist

    v = np.asarray(vertices_mm, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    try:
        hull = v[ConvexHull(v).vertices]  # the farthest pair lies on the hull
    except Exception:  # noqa: BLE001 - a flat model: all vertices
        hull = v
    info = {"diameter": float(pdist(hull).max()) if len(hull) > 1 else 0.0,
            "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
            "size_x": float(hi[0] - lo[0]), "size_y": float(hi[1] - lo[1]), "size_z": float(hi[2] - lo[2])}
    if symmetry == "z2":
        info["symmetries_discrete"] = [[-1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0,
                                        0.0, 0.0, 0.0, 1.0]]
    elif symmetry == "axial_z":
        info["symmetries_continuous"] = [{"axis": [0.0, 0.0, 1.0], "offset": [0.0, 0.0, 0.0]}]
    return info


# -- reading
def _load_json(path: Path, what: str):
    if not path.is_file():
        there = sorted(p.name for p in path.parent.iterdir()) if path.parent.is_dir() else []
        held = ", ".join(there[:8]) + (f", ... ({len(there)} entries)" if len(there) > 8 else "")
        raise BopFormatError(f"{path}: missing ({what}); the folder holds {held or 'nothing'}")
    try:
        return json.loads(path.read_text())
    except ValueError as e:
        raise BopFormatError(f"{path}: not valid JSON ({e})") from None


def _field(entry: dict, name: str, path: Path, where: str, n: int | None = None):
    if not isinstance(entry, dict) or name not in entry:
        have = sorted(entry) if isinstance(entry, dict) else type(entry).__name__
        raise BopFormatError(f"{path}: {where} has no field {name!r} (it has {have})")
    v = entry[name]
    if n is not None:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
        if a.shape != (n,):
            raise BopFormatError(f"{path}: {where} field {name!r} has {a.size} numbers, expected {n}")
        return a
    return v


def _read_png(path: Path, flags: int):
    import cv2

    if not path.is_file():
        raise BopFormatError(f"{path}: missing image (listed in the scene's json files)")
    img = cv2.imread(str(path), flags)
    if img is None:
        raise BopFormatError(f"{path}: not a readable image")
    return img


@dataclass(frozen=True)
class BopModel:
    """One object model: ``obj_id``, its ``models_info.json`` entry (mm) and its PLY file."""

    obj_id: int
    info: dict
    path: Path

    def mesh_m(self):
        """The model as a trimesh, vertices in metres (the file is in mm)."""
        import trimesh

        if not self.path.is_file():
            raise BopFormatError(f"{self.path}: missing model file of obj_id {self.obj_id}")
        m = trimesh.load(self.path, process=False, force="mesh")
        m.vertices = np.asarray(m.vertices, dtype=np.float64) / MM_PER_M
        return m


@dataclass
class BopObject:
    """One annotated object of an image: pose model -> camera (metres) and its masks (None when absent)."""

    gt_idx: int
    obj_id: int
    R_m2c: np.ndarray
    t_m2c_m: np.ndarray
    mask: np.ndarray | None = None
    mask_visib: np.ndarray | None = None
    info: dict = field(default_factory=dict)  # its scene_gt_info.json entry ({} when absent)


@dataclass
class BopImage:
    """One image of a scene. ``depth_m`` is None when the scene has no ``depth/`` image for it."""

    im_id: int
    K: np.ndarray
    rgb: np.ndarray
    depth_m: np.ndarray | None
    objects: list[BopObject]
    R_w2c: np.ndarray | None = None
    t_w2c_m: np.ndarray | None = None
    depth_scale_mm: float = 1.0


@dataclass
class BopScene:
    """A scene folder read by :func:`read_scene`."""

    path: Path
    images: list[BopImage]
    models: dict[int, BopModel]

    @cached_property
    def by_im_id(self) -> dict[int, BopImage]:
        return {im.im_id: im for im in self.images}


def read_models(models_dir: str | Path) -> dict[int, BopModel]:
    """``obj_id -> BopModel`` from ``models_info.json`` (files ``obj_{obj_id:06d}.ply`` beside it)."""
    d = Path(models_dir)
    info = _load_json(d / "models_info.json", "the models' extents, diameters and symmetries")
    out = {}
    for k, e in info.items():
        for f in ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"):
            _field(e, f, d / "models_info.json", f"model {k}")
        out[int(k)] = BopModel(int(k), e, d / f"obj_{int(k):06d}.ply")
    return out


def read_scene(scene_dir: str | Path, models_dir: str | Path | None = None, *, load_images: bool = True,
               im_ids: list[int] | None = None) -> BopScene:
    """Read a BOP scene folder (``scene_camera.json``, ``scene_gt.json``, optional ``scene_gt_info.json``,
    ``rgb/``, ``depth/``, ``mask/``, ``mask_visib/``) and, when given, its ``models/`` folder.
    ``load_images=False`` reads the json files only (``rgb`` is then an empty array); ``im_ids`` limits the
    images read. RGB images may be .png or .jpg, as in BOP."""
    import cv2

    d = Path(scene_dir)
    if not d.is_dir():
        raise BopFormatError(f"{d}: not a folder (expected a BOP scene folder with scene_camera.json, "
                             f"scene_gt.json and rgb/)")
    cams = _load_json(d / "scene_camera.json", "per-image cam_K, depth_scale")
    gts = _load_json(d / "scene_gt.json", "per-image object poses cam_R_m2c, cam_t_m2c, obj_id")
    infos = _load_json(d / "scene_gt_info.json", "") if (d / "scene_gt_info.json").is_file() else {}
    models = read_models(models_dir) if models_dir is not None else {}
    images = []
    for key in sorted(cams, key=int):
        im_id = int(key)
        if im_ids is not None and im_id not in im_ids:
            continue
        cam = cams[key]
        where = f"image {key}"
        K = _field(cam, "cam_K", d / "scene_camera.json", where, 9).reshape(3, 3)
        scale = float(_field(cam, "depth_scale", d / "scene_camera.json", where)) if "depth_scale" in cam else 1.0
        R_w2c = t_w2c = None
        if "cam_R_w2c" in cam:
            R_w2c = _field(cam, "cam_R_w2c", d / "scene_camera.json", where, 9).reshape(3, 3)
            t_w2c = _field(cam, "cam_t_w2c", d / "scene_camera.json", where, 3) / MM_PER_M
        rgb, depth = np.zeros((0, 0, 3), np.uint8), None
        if load_images:
            p = d / "rgb" / f"{im_id:06d}.png"
            if not p.is_file() and (d / "rgb" / f"{im_id:06d}.jpg").is_file():
                p = d / "rgb" / f"{im_id:06d}.jpg"
            rgb = _read_png(p, cv2.IMREAD_COLOR)[..., ::-1].copy()
            dp = d / "depth" / f"{im_id:06d}.png"
            if dp.is_file():
                depth = (_read_png(dp, cv2.IMREAD_UNCHANGED).astype(np.float32) * np.float32(scale / MM_PER_M))
        if key not in gts:
            raise BopFormatError(f"{d / 'scene_gt.json'}: no entry for image {key} (scene_camera.json has one)")
        objs = []
        im_infos = infos.get(key) or []
        for j, g in enumerate(gts[key]):
            w = f"image {key} object {j}"
            o = BopObject(j, int(_field(g, "obj_id", d / "scene_gt.json", w)),
                          _field(g, "cam_R_m2c", d / "scene_gt.json", w, 9).reshape(3, 3),
                          _field(g, "cam_t_m2c", d / "scene_gt.json", w, 3) / MM_PER_M,
                          info=im_infos[j] if j < len(im_infos) else {})
            if load_images:
                for sub in ("mask", "mask_visib"):
                    mp = d / sub / f"{im_id:06d}_{j:06d}.png"
                    if mp.is_file():
                        setattr(o, sub, _read_png(mp, cv2.IMREAD_GRAYSCALE) > 127)
            objs.append(o)
        images.append(BopImage(im_id, K, rgb, depth, objs, R_w2c, t_w2c, scale))
    return BopScene(d, images, models)


__all__ = ["BopFormatError", "BopImage", "BopModel", "BopObject", "BopScene", "DEPTH_SCALE_MM", "MM_PER_M",
           "calc_2d_bbox", "camera_entry", "canvas", "crop_canvas", "gt_entry", "gt_info_entry", "model_info", "read_models", "read_scene", "silhouette",
           "write_depth_png", "write_json", "write_mask_png", "write_rgb_png"]
