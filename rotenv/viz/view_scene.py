"""The 3D content of one view, in that view's camera frame (OpenCV: x right, y down, z forward, metres): the
coloured point map, every object's mesh placed by each layout (this view's, GAR's, the reference view's carried
by the known camera motion) and by the truth, the camera frustum and the gravity cue. The GLB writer, the
third-person picture and the rerun recording all draw a :class:`ViewScene`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from rotenv.viz import layers as L

#: the gravity arrow's length, metres
GRAVITY_ARROW_M = 0.15


@dataclass(frozen=True)
class PlacedMesh:
    """One object's mesh as one layer places it.

    ``mesh``: the canonical mesh (canonical frame, inside [-0.5, 0.5]^3); ``T_cam_obj`` (4, 4): camera <-
    canonical with the scale, ``[[s R, t], [0, 1]]`` (``t`` in metres), so the placed vertices are
    ``s R C + t``; ``valid``: whether the object counts in the view pair."""

    layer: str
    object_name: str
    mesh: trimesh.Trimesh
    T_cam_obj: np.ndarray
    valid: bool = True

    @property
    def node_name(self) -> str:
        return f"{self.layer}/{self.object_name}"


@dataclass(frozen=True)
class ViewScene:
    """``points_cam`` (M, 3) float32 metres and ``colors`` (M, 3) uint8 of the point map's valid pixels (every
    ``point_stride``-th); ``meshes``; ``K`` (3, 3) and ``image_size`` (w, h) of the view; ``gravity_cam`` (3,)
    unit vector, the gravity cue GAR used (None where there is none); ``R_world_cam``, ``p_world_cam``: the
    camera in the world (simulated scenes; the third-person picture needs them)."""

    points_cam: np.ndarray
    colors: np.ndarray
    point_stride: int
    meshes: tuple[PlacedMesh, ...]
    K: np.ndarray
    image_size: tuple[int, int]
    gravity_cam: np.ndarray | None
    R_world_cam: np.ndarray
    p_world_cam: np.ndarray

    def layer(self, name: str) -> tuple[PlacedMesh, ...]:
        return tuple(m for m in self.meshes if m.layer == name)

    def frustum_corners_cam(self, depth_m: float | None = None) -> np.ndarray:
        """(5, 3): the optical centre and the image corners (top-left, top-right, bottom-right, bottom-left: the
        outer edges of the corner pixels, OpenCV pixel centres at integers) back-projected to planar depth
        ``depth_m`` (default: the farthest point, at least 0.1 m)."""
        if depth_m is None:
            depth_m = max(0.1, float(self.points_cam[:, 2].max())) if len(self.points_cam) else 0.5
        w, h = self.image_size
        lo_u, lo_v, hi_u, hi_v = -0.5, -0.5, w - 0.5, h - 0.5
        uv1 = np.array([[lo_u, lo_v, 1], [hi_u, lo_v, 1], [hi_u, hi_v, 1], [lo_u, hi_v, 1]], dtype=np.float64)
        rays = uv1 @ np.linalg.inv(self.K).T
        return np.vstack([np.zeros(3), rays * depth_m])

    def gravity_arrow_cam(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(start, end) metres: :data:`GRAVITY_ARROW_M` along the gravity cue from the point map's centroid."""
        g = self.gravity_cam
        if g is None or not np.all(np.isfinite(g)):
            return None
        start = self.points_cam.mean(axis=0) if len(self.points_cam) else np.array([0.0, 0.0, 0.5])
        return start, start + GRAVITY_ARROW_M * np.asarray(g, dtype=np.float64) / np.linalg.norm(g)


def layout_matrix(R: np.ndarray, t: np.ndarray, s: float) -> np.ndarray:
    """(4, 4) ``[[s R, t], [0, 1]]``: camera <- canonical of the layout ``X = s R C + t``."""
    T = np.eye(4)
    T[:3, :3] = float(s) * np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def motion_matrix(R_cur_ref: np.ndarray, t_cur_ref: np.ndarray) -> np.ndarray:
    """(4, 4) current <- reference camera: ``x_cur = R_cur_ref x_ref + t_cur_ref``."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_cur_ref, t_cur_ref
    return T


def _points(point_map, rgb: np.ndarray | None, max_points: int) -> tuple[np.ndarray, np.ndarray, int]:
    valid = point_map.valid.reshape(-1)
    idx = np.flatnonzero(valid)
    stride = max(1, int(np.ceil(len(idx) / max_points))) if max_points > 0 else 1
    idx = idx[::stride]
    pts = point_map.points_cam.reshape(-1, 3)[idx].astype(np.float32)
    if rgb is not None and rgb.shape[:2] == point_map.valid.shape:
        col = rgb.reshape(-1, 3)[idx].astype(np.uint8)
    else:
        col = np.full((len(idx), 3), 200, np.uint8)
    return pts, col, stride


def view_scene_from_env(env, info: dict, max_points: int = 60_000) -> ViewScene:
    """The :class:`ViewScene` of ``env``'s last observed view (an unwrapped
    :class:`~rotenv.envs.rotation_env.RotationEnv` after ``reset`` or ``step``; ``info`` what that call
    returned, for ``valid``). The layouts of the objects reconstructed in this view (as the 2D overlay draws
    them); their reference layer after a step (after ``reset`` the view *is* the reference view); the truth
    of every object where the view has object poses. ``max_points``: at most this many point-map
    points, every k-th valid pixel (0: all)."""
    cur, ref = env.last_view, env.evaluator.view
    motion = env.last_camera_motion
    truth = env.last_truth
    names = [str(n) for n in env.source.labels.names]
    valid = np.asarray(info.get("valid", np.ones(len(names), bool)), dtype=bool)
    T_cur_ref = motion_matrix(motion.R_cur_ref, motion.t_cur_ref)
    is_step = cur is not ref
    meshes: list[PlacedMesh] = []
    for i, o in enumerate(cur.objects):
        name = names[i] if i < len(names) else f"object{i}"
        ok = bool(i < len(valid) and valid[i])
        if not o.ok:  # not reconstructed here (not visible in one of the views, or failed): nothing to compare
            continue
        if is_step and ref is not None and i < len(ref.objects) and ref.objects[i].ok:
            r = ref.objects[i].recon
            meshes.append(PlacedMesh(L.REFERENCE.name, name, r.canonical_mesh, T_cur_ref @ layout_matrix(r.R, r.t, r.s), ok))
        r = o.recon
        meshes.append(PlacedMesh(L.CURRENT.name, name, r.canonical_mesh, layout_matrix(r.R, r.t, r.s), ok))
        if o.gar_R is not None:
            meshes.append(PlacedMesh(L.GAR.name, name, r.canonical_mesh, layout_matrix(o.gar_R, r.t, r.s), ok))
    for tr in truth:
        meshes.append(PlacedMesh(L.TRUTH.name, str(tr.name), tr.canonical_mesh,
                                 layout_matrix(tr.R_cam_obj, tr.t_cam_obj, tr.scale_m), True))
    pts, col, stride = _points(cur.point_map, env.last_rgb, max_points)
    g = cur.gravity_cam
    w, h = env.source.image_size
    return ViewScene(points_cam=pts, colors=col, point_stride=stride, meshes=tuple(meshes),
                     K=np.asarray(env.intrinsics.K, dtype=np.float64), image_size=(int(w), int(h)),
                     gravity_cam=None if g is None else np.asarray(g, dtype=np.float64),
                     R_world_cam=np.asarray(motion.R_world_cam, dtype=np.float64),
                     p_world_cam=np.asarray(motion.p_world_cam, dtype=np.float64))


__all__ = ["GRAVITY_ARROW_M", "PlacedMesh", "ViewScene", "layout_matrix", "motion_matrix", "view_scene_from_env"]
