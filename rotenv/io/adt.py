"""Aria Digital Twin (ADT) sequences -> frame folders, through ``projectaria-tools`` (``pip install 'rotenv[adt]'``).

The calls and data layout follow facebookresearch/projectaria_tools
(``projects/AriaDigitalTwinDatasetTools/python/bindings.cpp`` and the ADT tutorials
``examples/adt_quickstart_tutorial.ipynb``, ``examples/adt_depth_maps_to_pointcloud_tutorial.ipynb``):

* ``AriaDigitalTwinDataPathsProvider(sequence).get_datapaths_by_device_num(0)`` -> ``AriaDigitalTwinDataProvider``;
* ``get_aria_device_capture_timestamps_ns(StreamId("214-1"))``: the RGB camera's frames;
* ``get_aria_image_by_timestamp_ns(t, sid)``, ``get_depth_image_by_timestamp_ns(t, sid)`` (uint16 mm, the RGB
  camera's geometry), ``get_segmentation_image_by_timestamp_ns(t, sid)`` (uint64 instance ids): each a
  ``*WithDt`` with ``is_valid()``, ``dt_ns()`` and ``data().to_numpy_array()``;
* ``get_aria_3d_pose_by_timestamp_ns(t).data()``: ``transform_scene_device`` (``sophus.SE3``) and
  ``gravity_world`` (the closed-loop trajectory's gravity in the scene frame);
* ``get_object_3d_boundingboxes_by_timestamp_ns(t).data()``: instance id -> ``transform_scene_object`` (SE3)
  and ``aabb`` ``[xmin, xmax, ymin, ymax, zmin, zmax]`` in the object frame (metres);
* ``get_instance_info_by_id(id)``: ``name``, ``category``, ``motion_type`` (``STATIC`` / ``DYNAMIC``),
  ``canonical_pose.up_vector`` (the object's up in its own frame);
* ``get_aria_camera_calibration(sid)`` (the RGB fisheye) and ``calibration.get_linear_camera_calibration(w, h,
  f, label, T_device_camera)``; ``distort_by_calibration`` resamples the RGB image onto that pinhole and
  ``distort_label_by_calibration`` (nearest neighbour) the segmentation and the depth.

Each kept timestamp becomes one frame: rectified to a pinhole of ``size_px`` square pixels with focal
``focal_px`` (default: the study's ADT source camera, f = 610.94 px at 1408 px, 98.1 deg), optionally turned
upright (Aria's RGB sensor is mounted sideways: ``np.rot90(k=3)``, the orientation ADT's viewers show),
``T_world_cam = T_scene_device @ T_device_camera`` in the scene frame, ``gravity_world`` from the trajectory
(``gravity_cam`` is the same gravity in the camera frame), and as objects the instances of ``motion`` type
(default ``DYNAMIC``: the movable objects; static furniture, including the table, stays background, which
``gravity="plane"`` needs) that cover at least ``min_pixels`` pixels, with their 3D-box pose in the canonical
frame of ``docs/conventions.md`` (origin at the box centre, +Z = the instance's up vector, scale = the largest
box extent).
"""
from __future__ import annotations

import itertools

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.io.frames import FrameData, FrameFolderError, FrameObject, write_frame_folder

RGB_STREAM = "214-1"
PAPER_ADT_FOCAL_PX = 610.94
PAPER_ADT_SIZE_PX = 1408
#: image side -> camera axes of np.rot90(img, k=3) (clockwise): x' = -y, y' = x, z' = z
R_UPRIGHT_RAW = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _import_aria():
    from rotenv.errors import MissingDependencyError

    try:
        from projectaria_tools.core import calibration
        from projectaria_tools.core.stream_id import StreamId
        from projectaria_tools.projects import adt
    except ImportError as e:
        raise MissingDependencyError(f"ADT import needs projectaria-tools: pip install 'rotenv[adt]' "
                                     f"(or pip install projectaria-tools) ({e})") from e
    return calibration, StreamId, adt


@dataclass(frozen=True)
class AdtImportConfig:
    """``stride``: keep every n-th RGB frame; ``max_frames``: at most this many; ``size_px`` / ``focal_px``: the
    rectified pinhole (default: the raw image's side and 610.94 px scaled to it); ``upright``: rotate the
    sideways Aria image upright; ``motion``: ``dynamic`` | ``static`` | ``all`` instances become objects;
    ``min_pixels``: fewest mask pixels for an object; ``max_dt_ns``: largest gap between an image and its
    depth / segmentation / pose / boxes."""

    stride: int = 1
    max_frames: int | None = None
    size_px: int | None = None
    focal_px: float | None = None
    upright: bool = True
    motion: str = "dynamic"
    min_pixels: int = 150
    max_dt_ns: int = 1_000_000

    def __post_init__(self) -> None:
        if self.motion not in ("dynamic", "static", "all"):
            raise RotenvInputError(f"motion must be 'dynamic', 'static' or 'all', got {self.motion!r}")
        if self.stride < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise RotenvInputError(f"stride and max_frames must be >= 1, got {self.stride}, {self.max_frames}")


def open_adt_provider(sequence: str | Path, device_num: int = 0):
    """The ``AriaDigitalTwinDataProvider`` of an ADT sequence folder (device ``device_num``)."""
    _, _, adt = _import_aria()
    seq = Path(sequence)
    if not seq.is_dir():
        raise FrameFolderError(f"{seq}: not an ADT sequence folder")
    try:  # projectaria-tools reports a malformed sequence as a RuntimeError naming the file and key
        paths = adt.AriaDigitalTwinDataPathsProvider(str(seq)).get_datapaths_by_device_num(device_num)
        if paths is None:
            raise FrameFolderError(f"{seq}: projectaria-tools found no data paths for device {device_num}")
        return adt.AriaDigitalTwinDataProvider(paths)
    except RuntimeError as e:
        raise FrameFolderError(f"{seq}: projectaria-tools cannot read this ADT sequence: {e}") from None


class _InvalidAt(FrameFolderError):
    """One timestamp's data is missing or too far away (the frame is skipped, not the import)."""

    def __init__(self, what: str, message: str) -> None:
        super().__init__(message)
        self.what = what


def _valid(with_dt, what: str, t_ns: int, max_dt_ns: int, where: str):
    if not with_dt.is_valid():
        raise _InvalidAt(what, f"{where}: {what} at timestamp {t_ns} ns is not valid")
    if abs(int(with_dt.dt_ns())) > max_dt_ns:
        raise _InvalidAt(what, f"{where}: {what} at timestamp {t_ns} ns is {int(with_dt.dt_ns())} ns away "
                               f"(max_dt_ns = {max_dt_ns})")
    return with_dt.data()


def _canonical_from_up(up_obj: np.ndarray) -> np.ndarray:
    """R_obj_can (3, 3): a rotation whose third column is the object's unit up vector (in its frame)."""
    z = np.asarray(up_obj, dtype=np.float64)
    n = np.linalg.norm(z)
    z = np.array([0.0, 0.0, 1.0]) if not np.isfinite(n) or n < 1e-9 else z / n
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = a - (a @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def adt_frames(provider, config: AdtImportConfig = AdtImportConfig(), where: str = "ADT sequence",
               skipped: dict | None = None):
    """Yield ``(FrameData, gravity_world)`` per kept RGB timestamp of ``provider`` (an
    ``AriaDigitalTwinDataProvider`` or an object with the same calls). A timestamp whose image, pose or boxes
    are not valid or lie more than ``max_dt_ns`` away is skipped (ADT has such gaps): ``skipped`` (a dict, if
    given) counts the reasons and keeps the first message of each."""
    calibration, StreamId, adt = _import_aria()
    sid = StreamId(RGB_STREAM)
    raw = provider.get_aria_camera_calibration(sid)
    w_raw, _ = (int(x) for x in raw.get_image_size())
    size = int(config.size_px or w_raw)
    focal = float(config.focal_px or PAPER_ADT_FOCAL_PX * size / PAPER_ADT_SIZE_PX)
    T_dc = raw.get_transform_device_camera()
    pin = calibration.get_linear_camera_calibration(size, size, focal, raw.get_label(), T_dc)
    (fx, fy), (cx, cy) = pin.get_focal_lengths(), pin.get_principal_point()
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    if config.upright:
        K = np.array([[fy, 0.0, size - 1 - cy], [0.0, fx, cx], [0.0, 0.0, 1.0]])
    R_new_raw = R_UPRIGHT_RAW if config.upright else np.eye(3)
    turn = (lambda img: np.ascontiguousarray(np.rot90(img, k=3))) if config.upright else (lambda img: img)
    stamps = list(provider.get_aria_device_capture_timestamps_ns(sid))[:: config.stride]
    if not stamps:
        raise FrameFolderError(f"{where}: the RGB stream {RGB_STREAM} has no frames")
    kept = 0
    for t in stamps:
        if config.max_frames is not None and kept >= config.max_frames:
            break
        t = int(t)
        if t < provider.get_start_time_ns() or t > provider.get_end_time_ns():
            continue  # outside the ground truth's time span (as the ADT tutorials skip it)
        try:
            rgb = _valid(provider.get_aria_image_by_timestamp_ns(t, sid), "RGB image", t, config.max_dt_ns, where)
            depth = _valid(provider.get_depth_image_by_timestamp_ns(t, sid), "depth image", t, config.max_dt_ns,
                           where)
            seg = _valid(provider.get_segmentation_image_by_timestamp_ns(t, sid), "segmentation image", t,
                         config.max_dt_ns, where)
            pose = _valid(provider.get_aria_3d_pose_by_timestamp_ns(t), "Aria 3D pose", t, config.max_dt_ns, where)
            boxes = _valid(provider.get_object_3d_boundingboxes_by_timestamp_ns(t), "object 3D boxes", t,
                           config.max_dt_ns, where)
        except _InvalidAt as e:
            if skipped is not None:
                entry = skipped.setdefault(e.what, {"count": 0, "first": str(e)})
                entry["count"] += 1
            continue
        rgb_np = np.asarray(rgb.to_numpy_array())
        if rgb_np.ndim != 3 or rgb_np.shape[2] != 3 or rgb_np.dtype != np.uint8:
            raise FrameFolderError(f"{where}: RGB image at {t} ns must be (H, W, 3) uint8, got {rgb_np.shape} "
                                   f"{rgb_np.dtype}")
        d_np = np.asarray(depth.to_numpy_array())
        s_np = np.asarray(seg.to_numpy_array())
        for name, img in (("depth image", d_np), ("segmentation image", s_np)):
            if img.shape[:2] != rgb_np.shape[:2]:
                raise FrameFolderError(f"{where}: {name} at {t} ns is {img.shape[1]}x{img.shape[0]} px, the RGB "
                                       f"image {rgb_np.shape[1]}x{rgb_np.shape[0]} px")
        rgb_r = turn(np.asarray(calibration.distort_by_calibration(rgb_np, pin, raw)))
        # depth resampled by nearest neighbour, as the labels (distort_depth_by_calibration interpolates
        # bilinearly, which blends object and background depths along every silhouette)
        depth_mm = turn(np.asarray(calibration.distort_label_by_calibration(d_np.astype(np.uint64), pin, raw)))
        labels = turn(np.asarray(calibration.distort_label_by_calibration(s_np.astype(np.uint64), pin, raw)))
        T_sc = (pose.transform_scene_device @ T_dc).to_matrix()
        T_sc = np.asarray(T_sc, dtype=np.float64).reshape(4, 4)
        T_world_cam = T_sc.copy()
        T_world_cam[:3, :3] = T_sc[:3, :3] @ R_new_raw.T
        g_world = np.asarray(pose.gravity_world, dtype=np.float64).reshape(3)
        ids, counts = np.unique(labels, return_counts=True)
        inst = np.zeros(labels.shape, dtype=np.int32)
        objs: list[FrameObject] = []
        for iid, cnt in zip(ids.tolist(), counts.tolist()):
            if iid == 0 or cnt < config.min_pixels or iid not in boxes:
                continue
            info = provider.get_instance_info_by_id(iid)
            motion = str(getattr(info.motion_type, "name", info.motion_type)).lower()
            if config.motion != "all" and motion != config.motion:
                continue
            box = boxes[iid]
            T_so = np.asarray(box.transform_scene_object.to_matrix(), dtype=np.float64).reshape(4, 4)
            lo_hi = np.asarray(box.aabb, dtype=np.float64).reshape(3, 2)
            centre_obj = lo_hi.mean(axis=1)
            R_obj_can = _canonical_from_up(np.asarray(info.canonical_pose.up_vector, dtype=np.float64))
            T_cam_obj = np.linalg.inv(T_world_cam) @ T_so
            objs.append(FrameObject(
                name=f"{info.name}", kind=str(getattr(info, "category", "")), symmetry="",
                R_cam_obj=T_cam_obj[:3, :3] @ R_obj_can, t_cam_obj_m=T_cam_obj[:3, :3] @ centre_obj + T_cam_obj[:3, 3],
                scale_m=float((lo_hi[:, 1] - lo_hi[:, 0]).max())))
            inst[labels == iid] = len(objs)
        kept += 1
        yield FrameData(rgb=rgb_r.astype(np.uint8), depth_m=(depth_mm.astype(np.float64) / 1000.0).astype(np.float32),
                        instance=inst, K=K, objects=tuple(objs), T_world_cam=T_world_cam,
                        gravity_cam=T_world_cam[:3, :3].T @ (g_world / np.linalg.norm(g_world)),
                        frame_id=f"{t}", timestamp_ns=t), g_world


def import_adt(source, out_dir: str | Path, config: AdtImportConfig = AdtImportConfig()) -> tuple[Path, int]:
    """Convert an ADT sequence folder (or an open provider) into the frame folder ``out_dir``; returns the
    index path and the number of frames."""
    provider = open_adt_provider(source) if isinstance(source, (str, Path)) else source
    where = str(source) if isinstance(source, (str, Path)) else "ADT sequence"
    skipped: dict = {}
    frames = adt_frames(provider, config, where, skipped)
    first = next(frames, None)  # the first kept frame gives the world's gravity; the rest stream to disk
    if first is None:
        why = "; ".join(f"{k}: {v['count']} timestamp(s), e.g. {v['first']}" for k, v in skipped.items())
        raise FrameFolderError(f"{where}: no RGB frame with valid data lies in the ground truth's time span"
                               + (f" ({why})" if why else ""))
    g_world = first[1]
    n = [0]

    def stream():
        for fr, _ in itertools.chain([first], frames):
            n[0] += 1
            yield fr

    source_info = {"kind": "adt", "sequence": where, "stream": RGB_STREAM, "skipped": skipped,
                   "config": {k: getattr(config, k) for k in config.__dataclass_fields__}}
    path = write_frame_folder(out_dir, stream(), depth_format="png",
                              gravity_world=list(g_world / np.linalg.norm(g_world)), source=source_info)
    return path, n[0]


__all__ = ["AdtImportConfig", "adt_frames", "import_adt", "open_adt_provider"]
