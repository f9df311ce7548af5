"""``pose_stage="color_icp"``: coloured point-to-plane ICP of the stage-1 mesh to the masked point map (CPU).

A CPU-runnable stand-in for FoundationPose's role: keep the stage-1 canonical mesh ``C`` and scale ``s``,
re-estimate ``(R, t)`` (``X = s R C + t``, OpenCV camera frame, metres) with open3d's
``registration_colored_icp`` (Park, Zhou and Koltun, "Colored Point Cloud Registration Revisited", ICCV 2017:
a joint photometric and point-to-plane geometric objective), coarse to fine as in open3d's tutorial.

* Source: ``n_model_points`` area-uniform samples of ``s C`` with their face normals and colours (the mesh's
  vertex or face colours, e.g. SAM 3D's vertex colours; grey when it has none, and then the colour term is
  constant and the objective is point-to-plane), kept where the normal faces the camera at the stage-1 pose
  (the point map sees one side).
* Target: the object's masked point-map points with the image colours (0..1), normals estimated
  (``KDTreeSearchParamHybrid``) and turned towards the camera.
* Passes: voxel sizes ``voxel_sizes`` (fractions of ``s``), each ``iterations[k]`` iterations with a
  correspondence radius of ``1.5`` voxels, starting from the stage-1 pose.

Deterministic for a config (seeded sampling; open3d single-threaded meanwhile, as in the ``icp`` stage). A
segment with fewer than ``min_points`` points raises :class:`ReconstructionFailed`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from rotenv.errors import InvalidConfigError, import_open3d
from rotenv.observation import Observation
from rotenv.recon.base import ObjectRecon, ReconstructionFailed


@dataclass(frozen=True)
class ColorIcpConfig:
    """Options of ``pose_stage="color_icp"`` (distances are fractions of the object's scale ``s``)."""

    voxel_sizes: tuple[float, ...] = (0.04, 0.02, 0.01)
    iterations: tuple[int, ...] = (50, 30, 14)
    lambda_geometric: float = 0.968      # open3d's default weight of the geometric term
    n_model_points: int = 4000
    min_points: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.voxel_sizes) != len(self.iterations) or not self.voxel_sizes:
            raise InvalidConfigError(f"voxel_sizes {self.voxel_sizes} and iterations {self.iterations} need the "
                                     "same, non-zero length")
        if not all(v > 0 for v in self.voxel_sizes) or not all(k >= 1 for k in self.iterations):
            raise InvalidConfigError("voxel_sizes must be > 0 and iterations >= 1")
        if not 0.0 <= self.lambda_geometric <= 1.0:
            raise InvalidConfigError(f"lambda_geometric must be in [0, 1], got {self.lambda_geometric}")


def mesh_sample_colours(mesh: trimesh.Trimesh, face_idx: np.ndarray) -> np.ndarray:
    """(n, 3) colours in 0..1 of samples on faces ``face_idx``: the mean of the face's vertex colours (or the
    face colour); grey for a mesh without colours."""
    vis = mesh.visual
    try:
        if getattr(vis, "kind", None) == "vertex":
            vc = np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3] / 255.0
            return vc[mesh.faces[face_idx]].mean(axis=1)
        if getattr(vis, "kind", None) == "face":
            return np.asarray(vis.face_colors, dtype=np.float64)[face_idx, :3] / 255.0
    except (AttributeError, IndexError, ValueError):
        pass
    return np.full((len(face_idx), 3), 0.5)


class ColoredIcpPoseStage:
    """Pose stage: open3d coloured ICP (point-to-plane + photometric) of the stage-1 mesh to the masked segment."""

    name = "color_icp"

    def __init__(self, config: ColorIcpConfig | None = None) -> None:
        self.config = ColorIcpConfig() if config is None else config
        self._o3d = import_open3d("pose stage 'color_icp'")
        self._cache: dict = {}

    def _model(self, mesh: trimesh.Trimesh, s: float):
        key = (id(mesh), s)
        hit = self._cache.get(key)
        if hit is not None and hit[0] is mesh:
            return hit[1:]
        pts, fid = trimesh.sample.sample_surface(mesh, self.config.n_model_points, seed=self.config.seed)
        out = (s * np.asarray(pts, dtype=np.float64), np.asarray(mesh.face_normals[fid], dtype=np.float64),
               mesh_sample_colours(mesh, fid))
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = (mesh, *out)
        return out

    def refine(self, observation: Observation, i: int, stage1: ObjectRecon) -> ObjectRecon:
        o3d = self._o3d
        cfg = self.config
        pm = observation.point_map
        if pm is None:
            raise ReconstructionFailed("color_icp needs the point map")
        m = observation.mask(i) & pm.valid
        if m.sum() < cfg.min_points:
            raise ReconstructionFailed(f"color_icp: the segment has {int(m.sum())} points; {cfg.min_points} needed")
        s = float(stage1.s)
        R1, t1 = np.asarray(stage1.R, dtype=np.float64), np.asarray(stage1.t, dtype=np.float64)
        P, N, col = self._model(stage1.canonical_mesh, s)
        # the side the camera sees at the stage-1 pose: normal towards the camera centre
        facing = np.einsum("ij,ij->i", N @ R1.T, P @ R1.T + t1) < 0
        if facing.sum() < cfg.min_points:
            facing[:] = True
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[facing]))
        src.normals = o3d.utility.Vector3dVector(N[facing])
        src.colors = o3d.utility.Vector3dVector(col[facing])
        tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pm.points_cam[m].astype(np.float64)))
        tgt.colors = o3d.utility.Vector3dVector(np.asarray(observation.rgb)[m].astype(np.float64) / 255.0)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R1, t1
        util = o3d.utility
        threads = util.get_max_threads()
        util.set_max_threads(1)
        try:
            reg = o3d.pipelines.registration
            for vox_rel, iters in zip(cfg.voxel_sizes, cfg.iterations):
                vox = vox_rel * s
                sd, td = src.voxel_down_sample(vox), tgt.voxel_down_sample(vox)
                td.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.0 * vox, max_nn=30))
                td.orient_normals_towards_camera_location(np.zeros(3))
                if len(sd.points) < 6 or len(td.points) < 6:
                    continue
                res = reg.registration_colored_icp(
                    sd, td, 1.5 * vox, T,
                    reg.TransformationEstimationForColoredICP(lambda_geometric=cfg.lambda_geometric),
                    reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=iters))
                T = np.asarray(res.transformation)
        finally:
            util.set_max_threads(threads)
        from rotenv import so3

        return ObjectRecon(stage1.canonical_mesh, so3.project(T[:3, :3]), T[:3, 3].copy(), s)


__all__ = ["ColorIcpConfig", "ColoredIcpPoseStage", "mesh_sample_colours"]
