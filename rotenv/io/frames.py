"""The frame folder: recorded (or rendered) RGB-D frames with instance masks, the input of the study's
protocol on real captures (``docs/frames.md``).

Layout (``DIR/``)::

    frames.json              the index: format, version, camera, gravity_world, source, frames
    rgb/000000.png           (H, W, 3) uint8 RGB
    depth/000000.png|.npy    planar depth: 16-bit PNG in depth_unit_m (the frame's, else the folder's, default
                             1 mm), or float32 NPY in metres
    mask/000000.png          16-bit PNG instance ids: 0 background, i + 1 for the frame's object i
    meshes/<name>.obj        canonical object meshes (optional; docs/conventions.md's canonical frame)

Frames and units: the OpenCV camera frame of each frame (x right, y down, z forward), metres; rotations
act on column vectors. ``T_world_cam`` (4, 4) maps camera to world coordinates; ``gravity_world`` (3,) is
the unit gravity direction of that world (rotenv's simulator: (0, 0, -1)); the true gravity in a frame is
``T_world_cam[:3, :3].T @ gravity_world``. ``gravity_cam`` is a *measured* gravity (an IMU, a device
trajectory), optional and independent of the truth. Object poses place canonical points ``C`` in the camera
frame as ``X = scale_m * R_cam_obj @ C + t_cam_obj_m``.

:func:`write_frame_folder` writes frames given as :class:`FrameData`; :func:`read_frame_folder` reads the
index (and checks every field) and loads frames on demand. Every reader of a real source (ADT, RealSense,
BOP) produces :class:`FrameData` and hands it to :func:`write_frame_folder`.
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from rotenv import so3
from rotenv.io.frame_images import FrameFolderError, check_depth_plausible, read_depth, read_png

FORMAT_NAME = "rotenv-frames"
FORMAT_VERSION = 1
INDEX_FILE = "frames.json"
DEPTH_FORMATS = ("png", "npy")
#: default unit of 16-bit depth PNGs (metres per count): 1 mm, as RealSense, ADT and BOP store depth
DEFAULT_DEPTH_UNIT_M = 0.001


@dataclass(frozen=True)
class FrameObject:
    """One object of a frame; index ``i`` in :attr:`FrameData.objects` is instance id ``i + 1`` of the mask.

    Attributes:
        name: object name (unique within the frame).
        kind, symmetry: category and symmetry (``none`` | ``z2`` | ``axial_z``; "" when unknown).
        R_cam_obj, t_cam_obj_m: (3, 3), (3,) metres, the canonical frame in the camera frame, or None (no pose).
        scale_m: the object's largest extent in metres (canonical -> metric), or None.
        mesh_path: a canonical mesh file (relative to the folder when read), or None.
    """

    name: str
    kind: str = ""
    symmetry: str = ""
    R_cam_obj: np.ndarray | None = None
    t_cam_obj_m: np.ndarray | None = None
    scale_m: float | None = None
    mesh_path: str | None = None

    @property
    def has_pose(self) -> bool:
        return self.R_cam_obj is not None and self.t_cam_obj_m is not None


@dataclass(frozen=True)
class FrameData:
    """One frame in memory.

    Attributes:
        rgb: (H, W, 3) uint8.  depth_m: (H, W) float32 planar depth in metres, 0 = no reading.
        instance: (H, W) int32, 0 background, ``i + 1`` object ``i``.  K: (3, 3) float64 pinhole intrinsics.
        objects: per instance id - 1, :class:`FrameObject`.
        T_world_cam: (4, 4) camera -> world, or None.  gravity_cam: (3,) measured unit gravity, or None.
        frame_id: the frame's name in the folder.  timestamp_ns: capture time, or None.
        depth_unit_m: metres per count of this frame's 16-bit depth PNG when written (its sensor's unit: frames
            of two sensors share a folder), or None for the writer's ``depth_unit_m``; a loaded frame carries
            its own ``depth_unit_m`` field (None where it follows the folder's).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    instance: np.ndarray
    K: np.ndarray
    objects: tuple[FrameObject, ...] = ()
    T_world_cam: np.ndarray | None = None
    gravity_cam: np.ndarray | None = None
    frame_id: str = ""
    timestamp_ns: int | None = None
    extra: Mapping = field(default_factory=dict)
    depth_unit_m: float | None = None

    def check(self, where: str = "frame") -> "FrameData":
        """Shapes, dtypes and values as documented, else :class:`FrameFolderError` naming ``where`` and the field."""
        h, w = np.shape(self.depth_m)[:2] if np.ndim(self.depth_m) == 2 else (None, None)
        if h is None:
            raise FrameFolderError(f"{where}: depth_m must be (H, W), got shape {np.shape(self.depth_m)}")
        if np.shape(self.rgb) != (h, w, 3) or np.asarray(self.rgb).dtype != np.uint8:
            raise FrameFolderError(f"{where}: rgb must be ({h}, {w}, 3) uint8 (the depth's size), got "
                                   f"{np.shape(self.rgb)} {np.asarray(self.rgb).dtype}")
        if np.shape(self.instance) != (h, w):
            raise FrameFolderError(f"{where}: instance mask must be ({h}, {w}), got {np.shape(self.instance)}")
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise FrameFolderError(f"{where}: K must be a finite (3, 3) pinhole matrix with fx, fy > 0, got {K.tolist()}")
        inst = np.asarray(self.instance)
        top = int(inst.max(initial=0))
        if inst.min(initial=0) < 0 or top > len(self.objects):
            raise FrameFolderError(f"{where}: instance ids must be in [0, {len(self.objects)}] (0 background, i + 1 "
                                   f"for each of the {len(self.objects)} objects), found {int(inst.min())}..{top}")
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise FrameFolderError(f"{where}: object names must be unique, got {names}")
        return self


# -- small field readers: each error names the file and the field
def _field(d: Mapping, key: str, where: str, default=KeyError):
    if not isinstance(d, Mapping):
        raise FrameFolderError(f"{where}: expected an object with key {key!r}, got {type(d).__name__}")
    if key not in d:
        if default is KeyError:
            raise FrameFolderError(f"{where}: missing field {key!r} (fields present: {sorted(d)})")
        return default
    return d[key]


def _matrix(x, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise FrameFolderError(f"{where}: expected numbers of shape {shape}, got {x!r}") from None
    if a.shape != shape or not np.isfinite(a).all():
        raise FrameFolderError(f"{where}: expected finite numbers of shape {shape}, got shape {a.shape}: {x!r}")
    return a


def _rotation(x, where: str) -> np.ndarray:
    R = _matrix(x, (3, 3), where)
    if not so3.is_rotation(R):
        raise FrameFolderError(f"{where}: not a rotation matrix (R^T R != I or det < 0): {R.tolist()}")
    return R


def _unit(x, where: str) -> np.ndarray:
    g = _matrix(x, (3,), where)
    n = float(np.linalg.norm(g))
    if n < 1e-9:
        raise FrameFolderError(f"{where}: a direction must be non-zero, got {g.tolist()}")
    return g / n


def intrinsics_dict(K: np.ndarray, width: int, height: int) -> dict:
    K = np.asarray(K, dtype=np.float64)
    return {"model": "pinhole", "width": int(width), "height": int(height), "fx": float(K[0, 0]),
            "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2])}


def _intrinsics(d, where: str) -> tuple[np.ndarray, int, int]:
    model = _field(d, "model", where, "pinhole")
    if model != "pinhole":
        raise FrameFolderError(f"{where}.model: only 'pinhole' is supported (rectify first), got {model!r}")
    vals = {}
    for k in ("fx", "fy", "cx", "cy"):
        v = _field(d, k, where)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise FrameFolderError(f"{where}.{k}: expected a finite number of pixels, got {v!r}")
        vals[k] = float(v)
    if vals["fx"] <= 0 or vals["fy"] <= 0:
        raise FrameFolderError(f"{where}: fx, fy must be > 0, got {vals['fx']}, {vals['fy']}")
    wh = []
    for k in ("width", "height"):
        v = _field(d, k, where)
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise FrameFolderError(f"{where}.{k}: expected a positive integer of pixels, got {v!r}")
        wh.append(v)
    K = np.array([[vals["fx"], 0.0, vals["cx"]], [0.0, vals["fy"], vals["cy"]], [0.0, 0.0, 1.0]])
    return K, wh[0], wh[1]


# -- the folder
@dataclass(frozen=True)
class FrameEntry:
    """One frame's index entry (paths relative to the folder; poses already checked)."""

    frame_id: str
    rgb: str
    depth: str
    mask: str
    K: np.ndarray
    width: int
    height: int
    objects: tuple[FrameObject, ...]
    T_world_cam: np.ndarray | None
    gravity_cam: np.ndarray | None
    timestamp_ns: int | None
    depth_unit_m: float | None = None


@dataclass(frozen=True)
class FrameFolder:
    """A read frame folder: the checked index; :meth:`load` reads one frame's images."""

    root: Path
    entries: tuple[FrameEntry, ...]
    gravity_world: np.ndarray | None
    depth_unit_m: float
    source: Mapping

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def max_objects(self) -> int:
        return max((len(e.objects) for e in self.entries), default=0)

    @property
    def has_object_poses(self) -> bool:
        return any(o.has_pose for e in self.entries for o in e.objects)

    def true_gravity_cam(self, i: int) -> np.ndarray | None:
        """(3,) true unit gravity in frame ``i``'s camera frame (from ``T_world_cam`` and ``gravity_world``), or None."""
        e = self.entries[i]
        if e.T_world_cam is None or self.gravity_world is None:
            return None
        return e.T_world_cam[:3, :3].T @ self.gravity_world

    def depth_unit(self, i: int) -> float:
        """Metres per count of frame ``i``'s 16-bit depth PNG: its own ``depth_unit_m``, else the folder's."""
        u = self.entries[i].depth_unit_m
        return self.depth_unit_m if u is None else u

    def load(self, i: int) -> FrameData:
        """Frame ``i`` with its images read (depth in metres), checked."""
        if not 0 <= i < len(self.entries):
            raise FrameFolderError(f"{self.root / INDEX_FILE}: frame index {i} out of range; the folder has "
                                   f"{len(self.entries)} frames (0..{len(self.entries) - 1})")
        e = self.entries[i]
        where = f"{self.root / INDEX_FILE} frames[{i}] ({e.frame_id!r})"
        rgb = read_png(self.root / e.rgb, f"{where}.rgb", color=True)
        unit = self.depth_unit(i)
        depth = read_depth(self.root / e.depth, f"{where}.depth", unit)
        check_depth_plausible(depth, f"{where}.depth", None if e.depth.lower().endswith(".npy") else unit)
        mask = read_png(self.root / e.mask, f"{where}.mask", color=False)
        for name, img in (("rgb", rgb), ("depth", depth), ("mask", mask)):
            if img.shape[:2] != (e.height, e.width):
                raise FrameFolderError(f"{where}.{name}: image is {img.shape[1]}x{img.shape[0]} px, the intrinsics "
                                       f"say {e.width}x{e.height}")
        objs = tuple(o if o.mesh_path is None else
                     FrameObject(o.name, o.kind, o.symmetry, o.R_cam_obj, o.t_cam_obj_m, o.scale_m,
                                 str(self.root / o.mesh_path)) for o in e.objects)
        return FrameData(rgb=rgb, depth_m=depth, instance=mask.astype(np.int32), K=e.K, objects=objs,
                         T_world_cam=e.T_world_cam, gravity_cam=e.gravity_cam, frame_id=e.frame_id,
                         timestamp_ns=e.timestamp_ns, depth_unit_m=e.depth_unit_m).check(where)


def _object_from_json(d, where: str) -> FrameObject:
    name = _field(d, "name", where)
    if not isinstance(name, str) or not name:
        raise FrameFolderError(f"{where}.name: expected a non-empty string, got {name!r}")
    R = _field(d, "R_cam_obj", where, None)
    t = _field(d, "t_cam_obj_m", where, None)
    if (R is None) != (t is None):
        raise FrameFolderError(f"{where}: give both R_cam_obj and t_cam_obj_m (a pose) or neither")
    s = _field(d, "scale_m", where, None)
    if s is not None and (isinstance(s, bool) or not isinstance(s, (int, float)) or not s > 0):
        raise FrameFolderError(f"{where}.scale_m: expected a positive number of metres, got {s!r}")
    mesh = _field(d, "mesh", where, None)
    if mesh is not None and not isinstance(mesh, str):
        raise FrameFolderError(f"{where}.mesh: expected a path relative to the folder, got {mesh!r}")
    return FrameObject(name=name, kind=str(_field(d, "kind", where, "")), symmetry=str(_field(d, "symmetry", where, "")),
                       R_cam_obj=None if R is None else _rotation(R, f"{where}.R_cam_obj"),
                       t_cam_obj_m=None if t is None else _matrix(t, (3,), f"{where}.t_cam_obj_m"),
                       scale_m=None if s is None else float(s), mesh_path=mesh)


def read_frame_folder(root: str | os.PathLike) -> FrameFolder:
    """Read and check ``root/frames.json`` (images are read by :meth:`FrameFolder.load`)."""
    root = Path(root)
    index = root / INDEX_FILE
    if not index.is_file():
        what = f"a folder without {INDEX_FILE}" if root.is_dir() else ("a file, not a folder" if root.exists()
                                                                         else "no such folder")
        raise FrameFolderError(f"{root}: {what}; a frame folder holds {INDEX_FILE} (see docs/frames.md; "
                               "make one with `rotenv frames import` or `rotenv frames write-sim`)")
    try:
        d = json.loads(index.read_text())
    except json.JSONDecodeError as e:
        raise FrameFolderError(f"{index}: not valid JSON ({e})") from None
    where = str(index)
    fmt = _field(d, "format", where)
    if fmt != FORMAT_NAME:
        raise FrameFolderError(f"{where}.format: expected {FORMAT_NAME!r}, got {fmt!r}")
    ver = _field(d, "version", where)
    if ver != FORMAT_VERSION:
        raise FrameFolderError(f"{where}.version: this rotenv reads version {FORMAT_VERSION}, got {ver!r}")
    camera = _field(d, "camera", where, None)
    cam_default = None if camera is None else _intrinsics(camera, f"{where}.camera")
    gw = _field(d, "gravity_world", where, None)
    gravity_world = None if gw is None else _unit(gw, f"{where}.gravity_world")
    unit = _depth_unit(_field(d, "depth_unit_m", where, DEFAULT_DEPTH_UNIT_M), f"{where}.depth_unit_m")
    frames = _field(d, "frames", where)
    if not isinstance(frames, list) or not frames:
        raise FrameFolderError(f"{where}.frames: expected a non-empty list of frames, got {frames!r:.80}")
    entries = []
    for i, f in enumerate(frames):
        w = f"{where} frames[{i}]"
        fid = str(_field(f, "id", w, f"{i:06d}"))
        paths = {k: _field(f, k, w) for k in ("rgb", "depth", "mask")}
        for k, p in paths.items():
            if not isinstance(p, str) or not p:
                raise FrameFolderError(f"{w}.{k}: expected a file path relative to the folder, got {p!r}")
        intr = _field(f, "intrinsics", w, None)
        if intr is None and cam_default is None:
            raise FrameFolderError(f"{w}: missing field 'intrinsics' (and the index has no default 'camera')")
        K, width, height = cam_default if intr is None else _intrinsics(intr, f"{w}.intrinsics")
        T = _field(f, "T_world_cam", w, None)
        if T is not None:
            T = _matrix(T, (4, 4), f"{w}.T_world_cam")
            _rotation(T[:3, :3], f"{w}.T_world_cam[:3, :3]")
        g = _field(f, "gravity_cam", w, None)
        objs = f["objects"] if isinstance(f, dict) and "objects" in f else _objects_from_mask(root / paths["mask"], w)
        if not isinstance(objs, list):
            raise FrameFolderError(f"{w}.objects: expected a list (object i is mask id i + 1), got {objs!r:.80}")
        ts = _field(f, "timestamp_ns", w, None)
        fu = _field(f, "depth_unit_m", w, None)
        entries.append(FrameEntry(fid, paths["rgb"], paths["depth"], paths["mask"], K, width, height,
                                  tuple(_object_from_json(o, f"{w}.objects[{j}]") for j, o in enumerate(objs)),
                                  T, None if g is None else _unit(g, f"{w}.gravity_cam"),
                                  None if ts is None else int(ts),
                                  None if fu is None else _depth_unit(fu, f"{w}.depth_unit_m")))
    return FrameFolder(root, tuple(entries), gravity_world, float(unit), dict(_field(d, "source", where, {}) or {}))


def _objects_from_mask(path: Path, where: str) -> list[dict]:
    """The ``objects`` of a frame that lists none (the field absent, not ``[]``): ``object_1`` .. ``object_k``
    for the mask ids 1..k of its mask PNG (``k`` its largest id; no kind, no symmetry, no pose)."""
    top = int(read_png(path, f"{where}.mask (no 'objects' given: made from its ids)", color=False).max(initial=0))
    return [{"name": f"object_{k}", "kind": "", "symmetry": ""} for k in range(1, top + 1)]


def _depth_unit(unit, where: str) -> float:
    if isinstance(unit, bool) or not isinstance(unit, (int, float)) or not unit > 0 or not math.isfinite(unit):
        raise FrameFolderError(f"{where}: expected a positive number of metres per count, got {unit!r}")
    return float(unit)


def _write_png(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def _obj_json(o: FrameObject, mesh: str | None) -> dict:
    d: dict = {"name": o.name, "kind": o.kind, "symmetry": o.symmetry}
    if o.has_pose:
        d["R_cam_obj"] = np.asarray(o.R_cam_obj, dtype=np.float64).tolist()
        d["t_cam_obj_m"] = np.asarray(o.t_cam_obj_m, dtype=np.float64).tolist()
    if o.scale_m is not None:
        d["scale_m"] = float(o.scale_m)
    if mesh is not None:
        d["mesh"] = mesh
    return d


def write_frame_folder(root: str | os.PathLike, frames: Iterable[FrameData], *, depth_format: str = "png",
                       gravity_world: Sequence[float] | None = None, source: Mapping | None = None,
                       depth_unit_m: float = DEFAULT_DEPTH_UNIT_M) -> Path:
    """Write ``frames`` into a new frame folder ``root``; returns the index path.

    ``depth_format``: ``png`` (16-bit, ``depth_unit_m`` per count, rounded; depth beyond 65535 counts reads 0)
    or ``npy`` (float32 metres, exact). Objects' ``mesh_path`` is written as given (a path relative to the
    folder; put the mesh files there first). ``gravity_world``: the world's gravity direction for ``T_world_cam`` (e.g. (0, 0, -1)). ``source``: free
    JSON-able provenance."""
    if depth_format not in DEPTH_FORMATS:
        raise FrameFolderError(f"depth_format must be one of {list(DEPTH_FORMATS)}, got {depth_format!r}")
    root = Path(root)
    if (root / INDEX_FILE).exists():
        raise FrameFolderError(f"{root} already holds a frame folder ({INDEX_FILE}); choose a new folder")
    root.mkdir(parents=True, exist_ok=True)
    entries = []
    stems: dict[str, str] = {}  # file stem -> the frame id that took it
    for i, fr in enumerate(frames):
        fid = fr.frame_id or f"{i:06d}"
        fr.check(f"frame {i} ({fid!r})")
        stem = _safe(fid)
        if stem in stems:
            raise FrameFolderError(f"frame {i}: its id {fid!r} gives the file name {stem!r}, which frame id "
                                   f"{stems[stem]!r} already took; frame ids must be unique (and stay unique "
                                   "with characters other than letters, digits, '-', '_' and '.' replaced)")
        stems[stem] = fid
        h, w = fr.depth_m.shape
        rgb_rel, mask_rel = f"rgb/{stem}.png", f"mask/{stem}.png"
        _write_png(root / rgb_rel, np.ascontiguousarray(np.asarray(fr.rgb)[..., ::-1]))
        if int(np.asarray(fr.instance).max(initial=0)) > 65535:
            raise FrameFolderError(f"frame {fid!r}: more than 65535 objects do not fit a 16-bit mask")
        _write_png(root / mask_rel, np.asarray(fr.instance).astype(np.uint16))
        z = np.asarray(fr.depth_m, dtype=np.float32)
        z = np.where(np.isfinite(z) & (z > 0), z, np.float32(0.0))
        if depth_format == "npy":
            depth_rel = f"depth/{stem}.npy"
            (root / "depth").mkdir(exist_ok=True)
            np.save(root / depth_rel, z.astype(np.float32))
        else:
            depth_rel = f"depth/{stem}.png"
            unit = depth_unit_m if fr.depth_unit_m is None else _depth_unit(fr.depth_unit_m, f"frame {fid!r} depth_unit_m")
            counts = np.rint(z.astype(np.float64) / unit)
            _write_png(root / depth_rel, np.where(counts <= 65535, counts, 0).astype(np.uint16))
        e: dict = {"id": fid, "rgb": rgb_rel, "depth": depth_rel, "mask": mask_rel,
                   "intrinsics": intrinsics_dict(fr.K, w, h),
                   "objects": [_obj_json(o, o.mesh_path) for o in fr.objects]}
        if fr.T_world_cam is not None:
            e["T_world_cam"] = np.asarray(fr.T_world_cam, dtype=np.float64).tolist()
        if fr.gravity_cam is not None:
            e["gravity_cam"] = np.asarray(fr.gravity_cam, dtype=np.float64).tolist()
        if fr.timestamp_ns is not None:
            e["timestamp_ns"] = int(fr.timestamp_ns)
        if depth_format == "png" and fr.depth_unit_m is not None and float(fr.depth_unit_m) != float(depth_unit_m):
            e["depth_unit_m"] = float(fr.depth_unit_m)
        entries.append(e)
    if not entries:
        raise FrameFolderError(f"no frames to write into {root} (the source gave none)")
    index = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "depth_unit_m": float(depth_unit_m),
             "gravity_world": None if gravity_world is None else [float(x) for x in gravity_world],
             "source": dict(source or {}), "frames": entries}
    path = root / INDEX_FILE
    path.write_text(json.dumps(index, indent=1))
    return path


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))


__all__ = ["DEFAULT_DEPTH_UNIT_M", "FORMAT_NAME", "FORMAT_VERSION", "FrameData", "FrameEntry", "FrameFolder",
           "FrameFolderError", "FrameObject", "INDEX_FILE", "intrinsics_dict", "read_frame_folder",
           "write_frame_folder"]
