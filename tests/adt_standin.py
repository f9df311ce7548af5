"""An Aria Digital Twin provider stand-in: the calls and data layout of projectaria-tools'
``AriaDigitalTwinDataProvider`` (facebookresearch/projectaria_tools,
``projects/AriaDigitalTwinDatasetTools/python/bindings.cpp``; the ADT tutorials'
``adt_quickstart_tutorial.ipynb`` and ``adt_depth_maps_to_pointcloud_tutorial.ipynb``), over a synthetic sequence
whose geometry is known here, because no ADT sequence can be downloaded in the test environment.

Mirrored calls: ``get_aria_camera_calibration(StreamId)`` (a real ``CameraCalibration``),
``get_aria_device_capture_timestamps_ns(StreamId)``, ``get_start_time_ns()``, ``get_end_time_ns()``,
``get_aria_image_by_timestamp_ns(t, sid)``, ``get_depth_image_by_timestamp_ns(t, sid)`` (uint16 mm),
``get_segmentation_image_by_timestamp_ns(t, sid)`` (uint64 instance ids), ``get_aria_3d_pose_by_timestamp_ns(t)``
(``transform_scene_device`` a real ``sophus.SE3``, ``gravity_world``), ``get_object_3d_boundingboxes_by_timestamp_ns(t)``
(id -> ``transform_scene_object`` SE3, ``aabb`` [xmin, xmax, ymin, ymax, zmin, zmax]), ``get_instance_info_by_id(id)``
(``name``, ``category``, ``motion_type`` a real ``adt.MotionType``, ``canonical_pose.up_vector``). Each query
returns a ``*WithDt``-like object with ``is_valid()``, ``dt_ns()`` and ``data()``; images have ``to_numpy_array()``.
What the stand-in cannot reproduce: a real fisheye calibration (the raw camera here is a linear one of another
focal and size, so the rectification still resamples through projectaria-tools' own functions).

The scene: a horizontal table (a static instance, the background once imported) seen from above by a tilted
camera, and two dynamic boxes standing on it. The scene frame has gravity along -z.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from projectaria_tools.core import calibration, sophus
from projectaria_tools.projects import adt
from scipy.spatial.transform import Rotation

RAW_SIZE, RAW_F = 96, 50.0
G_SCENE = np.array([0.0, 0.0, -9.81])
TABLE_ID, OBJ_IDS = 5000, (7001, 7002)


class WithDt:
    def __init__(self, data, valid: bool = True, dt_ns: int = 0) -> None:
        self._data, self._valid, self._dt = data, valid, dt_ns

    def is_valid(self) -> bool:
        return self._valid

    def dt_ns(self) -> int:
        return self._dt

    def data(self):
        return self._data


class Image:
    def __init__(self, a: np.ndarray) -> None:
        self._a = a

    def to_numpy_array(self) -> np.ndarray:
        return self._a


def se3(R: np.ndarray, t: np.ndarray):
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return sophus.SE3.from_matrix(M)


class AdtProviderStandIn:
    """Two timestamps; ``break_`` = {"segmentation_size", "pose_invalid"} makes a malformed source,
    "pose_invalid_first" one whose first timestamp has no valid pose (a gap, skipped)."""

    def __init__(self, break_: str | None = None) -> None:
        self.break_ = break_
        self.T_device_cam = se3(Rotation.from_euler("xyz", [3, -2, 1], degrees=True).as_matrix(), np.array([0.01, 0.0, 0.0]))
        self.raw = calibration.get_linear_camera_calibration(RAW_SIZE, RAW_SIZE, RAW_F, "camera-rgb", self.T_device_cam)
        self.stamps = [1_000_000_000, 1_050_000_000]
        # an upright camera looking down at the table at z = 0 from 0.6 m, tilted by 35 deg, turned about its
        # optical axis per frame; the raw sensor is mounted sideways, as Aria's RGB camera is (raw image = the
        # upright one turned by 90 deg: upright = raw @ R_UPRIGHT_RAW^T, so the importer must turn it back)
        # written here, not imported from rotenv.io.adt: the raw image's +x is the upright image's down
        # (Aria's RGB camera; projectaria's rotate_camera_calib_cw90deg turns it upright)
        R_UPRIGHT_RAW = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

        self.R_scene_cam = {}
        self.R_scene_cam_upright = {}
        for k, t in enumerate(self.stamps):
            R = (Rotation.from_euler("x", 180 + 35, degrees=True) * Rotation.from_euler("z", 20 * k, degrees=True))
            self.R_scene_cam_upright[t] = R.as_matrix()
            self.R_scene_cam[t] = R.as_matrix() @ R_UPRIGHT_RAW
        self.p_scene_cam = np.array([0.0, -0.42, 0.6])
        self.boxes = {7001: (np.array([0.02, 0.0, 0.0]), np.array([0.06, 0.04, 0.10]), 30.0),
                      7002: (np.array([-0.07, -0.03, 0.0]), np.array([0.05, 0.05, 0.05]), -50.0)}

    # -- the scene, in the raw camera's pixels
    def _T_scene_cam(self, t: int) -> np.ndarray:
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = self.R_scene_cam[t], self.p_scene_cam
        return M

    def object_pose_scene(self, iid: int):
        xy, size, yaw = self.boxes[iid]
        R = Rotation.from_euler("z", yaw, degrees=True).as_matrix()
        # object frame: origin at the box's base, +y up in its own frame (canonical_pose.up_vector = (0, 1, 0))
        R_scene_obj = R @ Rotation.from_euler("x", 90, degrees=True).as_matrix()
        return R_scene_obj, np.array([xy[0], xy[1], 0.0]), size

    def _render(self, t: int):
        """Raw-pixel depth (table plane and box tops as flat-topped columns, coarse but known) and labels."""
        u, v = np.meshgrid(np.arange(RAW_SIZE, dtype=float), np.arange(RAW_SIZE, dtype=float))
        c = (RAW_SIZE - 1) / 2
        rays = np.stack([(u - c) / RAW_F, (v - c) / RAW_F, np.ones_like(u)], axis=-1)
        T = self._T_scene_cam(t)
        R, p = T[:3, :3], T[:3, 3]
        d_scene = rays @ R.T  # ray directions in the scene
        s = -p[2] / d_scene[..., 2]  # hits z = 0
        depth = s.copy()  # planar depth = the ray's z scale (rays have z = 1)
        labels = np.full(u.shape, TABLE_ID, dtype=np.uint64)
        hit = p + s[..., None] * d_scene
        for iid in OBJ_IDS:
            R_so, base, size = self.object_pose_scene(iid)
            local = (hit - base) @ R_so  # table hit in the object frame (x, y up, z)
            half = size / 2
            inside = (np.abs(local[..., 0]) < half[0]) & (np.abs(local[..., 2]) < half[2])
            # the box's top face at height size[1]: where the ray crosses it inside the footprint
            st = (size[1] - p[2]) / d_scene[..., 2]
            top = p + st[..., None] * d_scene
            lt = (top - base) @ R_so
            on_top = (np.abs(lt[..., 0]) < half[0]) & (np.abs(lt[..., 2]) < half[2])
            m = inside | on_top
            depth = np.where(on_top, st, depth)
            labels[m] = iid
        rgb = np.zeros((RAW_SIZE, RAW_SIZE, 3), np.uint8)
        rgb[..., 0] = (u * 2).astype(np.uint8)
        rgb[..., 1] = (v * 2).astype(np.uint8)
        rgb[labels == OBJ_IDS[0]] = (200, 30, 30)
        rgb[labels == OBJ_IDS[1]] = (30, 30, 200)
        return rgb, np.rint(depth * 1000).astype(np.uint16), labels

    # -- the provider's calls
    def get_aria_camera_calibration(self, stream_id):
        return self.raw

    def get_aria_device_capture_timestamps_ns(self, stream_id):
        return list(self.stamps)

    def get_start_time_ns(self) -> int:
        return self.stamps[0]

    def get_end_time_ns(self) -> int:
        return self.stamps[-1]

    def get_aria_image_by_timestamp_ns(self, t, stream_id):
        return WithDt(Image(self._render(t)[0]))

    def get_depth_image_by_timestamp_ns(self, t, stream_id):
        return WithDt(Image(self._render(t)[1]))

    def get_segmentation_image_by_timestamp_ns(self, t, stream_id):
        lab = self._render(t)[2]
        if self.break_ == "segmentation_size":
            lab = lab[:-8]
        return WithDt(Image(lab))

    def get_aria_3d_pose_by_timestamp_ns(self, t):
        T_sc = self._T_scene_cam(t)
        T_dc = self.T_device_cam.to_matrix()
        T_sd = T_sc @ np.linalg.inv(T_dc)
        pose = SimpleNamespace(transform_scene_device=sophus.SE3.from_matrix(T_sd), gravity_world=G_SCENE.copy())
        invalid = self.break_ == "pose_invalid" or (self.break_ == "pose_invalid_first" and t == self.stamps[0])
        return WithDt(pose, valid=not invalid)

    def get_object_3d_boundingboxes_by_timestamp_ns(self, t):
        out = {}
        for iid in OBJ_IDS:
            R_so, base, size = self.object_pose_scene(iid)
            aabb = np.array([-size[0] / 2, size[0] / 2, 0.0, size[1], -size[2] / 2, size[2] / 2])
            out[iid] = SimpleNamespace(transform_scene_object=se3(R_so, base), aabb=aabb)
        out[TABLE_ID] = SimpleNamespace(transform_scene_object=se3(np.eye(3), np.zeros(3)),
                                        aabb=np.array([-1, 1, -1, 1, -0.01, 0.0]))
        return WithDt(out)

    def get_instance_info_by_id(self, iid):
        dyn = iid in OBJ_IDS
        return SimpleNamespace(id=iid, name=f"box_{iid}" if dyn else "table", category="box" if dyn else "table",
                               motion_type=adt.MotionType.DYNAMIC if dyn else adt.MotionType.STATIC,
                               canonical_pose=SimpleNamespace(up_vector=np.array([0.0, 1.0, 0.0]),
                                                              front_vector=np.array([0.0, 0.0, 1.0])))
