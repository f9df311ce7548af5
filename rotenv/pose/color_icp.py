"""``pose_stage="color_icp"``: coloured point-to-plane ICP of the stage-1 mesh to the masked point map (CPU).

A CPU-runnable stand-in for FoundationPose's role: keep the stage-1 canonical mesh ``C`` and scale ``s``,
re-estimate ``(R, t)`` (``X = s R C + t``, OpenCV camera frame, metres) with open3d's
``registration_colored_icp`` (Park, Zhou and Koltun, "Colored Point Cloud Registration Revisited", ICCV 2017:
a joint photometric and point-to-plane geometric objective), coarse to fine as in open3d's tutorial.

* Source: ``n_model_points`` area-uniform samples of ``s C`` with their face normals and colours (the mesh's
  vertex or face colours, e.g. SAM 3D's vertex colours), kept where the normal faces the camera at the stage-1
  pose (the point map sees one side). A mesh without colours has nothing to compare the image with: the
  colour term is then switched off (``lambda_geometric = 1``, plain point-to-plane ICP); a constant grey
  would pull the points towards image regions of that grey.
* Target: the object's masked point-map points with the image colours (0..1), normals estimated
  (``KDTreeSearchParamHybrid``) and turned towards the camera.
* Passes: voxel sizes ``voxel_sizes`` and correspondence radii ``max_corr`` (fractions of ``s``), each
  ``iterations[k]`` iterations, starting from the stage-1 pose (the first radius bounds the stage-1 error the
  stage can correct); the seen side is recomputed at the start of each pass. The last
  ``point_to_point_passes`` passes use open3d's point-to-point estimation instead: on a partial view of flat
  faces point-to-plane lets the model slide in the plane, point-to-point pins the seen side onto the segment.

Measured on the env's views (320x240, 9 views, 35 objects, stage 1 = truth turned by 3 deg and shifted by
4 mm): ADD-S 4.5 mm median before, 0.7 mm median and 4.2 mm max after, every object closer than before;
without the point-to-point pass some boxes slid further off (max 35 mm).

Deterministic for a config (seeded sampling; on one thread inside :func:`rotenv.threads.limit`, as the ``icp``
stage). A segment with fewer than ``min_points`` points raises :class:`ReconstructionFailed`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from rotenv import threads
from rotenv.config import options_config
from rotenv.errors import InvalidConfigError, import_open3d
from rotenv.observation import Observation
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed


@dataclass(frozen=True)
class ColorIcpConfig:
    """Options of ``pose_stage="color_icp"`` (distances are fractions of the object's scale ``s``)."""

    voxel_sizes: tuple[float, ...] = (0.03, 0.015, 0.0075)
    max_corr: tuple[float, ...] = (0.2, 0.06, 0.03)
    iterations: tuple[int, ...] = (50, 30, 14)
    lambda_geometric: float = 0.968      # open3d's default weight of the geometric term
    point_to_point_passes: int = 1       # last passes run point-to-point instead (resists sliding on flat faces)
    n_model_points: int = 4000
    min_points: int = 30
    seed: int = 0

    def __post_init__(self) -> None:
        n = {len(self.voxel_sizes), len(self.max_corr), len(self.iterations)}
        if len(n) != 1 or not self.voxel_sizes:
            raise InvalidConfigError(f"voxel_sizes {self.voxel_sizes}, max_corr {self.max_corr} and iterations "
                                     f"{self.iterations} need the same, non-zero length")
        if not all(v > 0 for v in self.voxel_sizes + self.max_corr) or not all(k >= 1 for k in self.iterations):
            raise InvalidConfigError("voxel_sizes and max_corr must be > 0 and iterations >= 1")
        if not 0.0 <= self.lambda_geometric <= 1.0:
            raise InvalidConfigError(f"lambda_geometric must be in [0, 1], got {self.lambda_geometric}")


def mesh_sample_colours(mesh: trimesh.Trimesh, face_idx: np.ndarray) -> np.ndarray | None:
    """(n, 3) colours in 0..1 of samples on faces ``face_idx``: the mean of the face's vertex colours (or the
    face colour); None for a mesh without colours."""
    vis = mesh.visual
    try:
        if getattr(vis, "kind", None) == "vertex":
            vc = np.asarray(vis.vertex_colors, dtype=np.float64)[:, :3] / 255.0
            return vc[mesh.faces[face_idx]].mean(axis=1)
        if getattr(vis, "kind", None) == "face":
            return np.asarray(vis.face_colors, dtype=np.float64)[face_idx, :3] / 255.0
    except (AttributeError, IndexError, ValueError):
        pass
    return None


class ColoredIcpPoseStage:
    """Pose stage: open3d coloured ICP (point-to-plane + photometric) of the stage-1 mesh to the masked segment."""

    name = "color_icp"
    summary = 'open3d coloured point-to-plane ICP of the stage-1 mesh to the masked point map (CPU)'
    options = ColorIcpConfig

    def __init__(self, config: ColorIcpConfig | None = None, /, **options) -> None:
        self.config = options_config(ColorIcpConfig, config, options, "pose stage 'color_icp' options")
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
        lam = cfg.lambda_geometric if col is not None else 1.0
        tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pm.points_cam[m].astype(np.float64)))
        tgt.colors = o3d.utility.Vector3dVector(np.asarray(observation.rgb)[m].astype(np.float64) / 255.0)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R1, t1
        with threads.limit():  # open3d on one thread: its threaded reductions change the last bits
            reg = o3d.pipelines.registration
            n_pass = len(cfg.voxel_sizes)
            for k, (vox_rel, corr_rel, iters) in enumerate(zip(cfg.voxel_sizes, cfg.max_corr, cfg.iterations)):
                vox = vox_rel * s
                Rk, tk = T[:3, :3], T[:3, 3]
                facing = np.einsum("ij,ij->i", N @ Rk.T, P @ Rk.T + tk) < 0  # the side seen at the current pose
                if facing.sum() < cfg.min_points:
                    facing[:] = True
                src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[facing]))
                src.normals = o3d.utility.Vector3dVector(N[facing])
                src.colors = o3d.utility.Vector3dVector(col[facing] if col is not None else
                                                        np.full((int(facing.sum()), 3), 0.5))
                sd, td = src.voxel_down_sample(vox), tgt.voxel_down_sample(vox)
                td.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.0 * vox, max_nn=30))
                td.orient_normals_towards_camera_location(np.zeros(3))
                if len(sd.points) < 6 or len(td.points) < 6:
                    continue
                crit = reg.ICPConvergenceCriteria(relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=iters)
                try:
                    if k >= n_pass - cfg.point_to_point_passes:
                        res = reg.registration_icp(sd, td, corr_rel * s, T, reg.TransformationEstimationPointToPoint(),
                                                   crit)
                    else:
                        res = reg.registration_colored_icp(
                            sd, td, corr_rel * s, T, reg.TransformationEstimationForColoredICP(lambda_geometric=lam),
                            crit)
                except RuntimeError as err:  # open3d: no correspondences within the radius
                    msg = str(err).split("]", 1)[-1].strip().replace("\x1b[0;m", "").strip()
                    raise ReconstructionFailed(f"color_icp: open3d's coloured ICP failed at radius "
                                               f"{corr_rel * s * 1e3:.1f} mm: {msg}") from None
                T = np.asarray(res.transformation)
        from rotenv import so3

        return ObjectRecon(stage1.canonical_mesh, so3.project(T[:3, :3]), T[:3, 3].copy(), s)


__all__ = ["ColorIcpConfig", "ColoredIcpPoseStage", "mesh_sample_colours"]
