"""``pose_stage="foundationpose"``: NVIDIA's FoundationPose (Wen et al., CVPR 2024) as the second stage.

FoundationPose (github NVlabs/FoundationPose, ``estimater.py``, as ``run_demo.py`` uses it)::

    est = FoundationPose(model_pts=mesh.vertices, model_normals=mesh.vertex_normals, mesh=mesh,
                         scorer=ScorePredictor(), refiner=PoseRefinePredictor(), glctx=dr.RasterizeCudaContext())
    ob_in_cam = est.register(K=K, rgb=rgb, depth=depth, ob_mask=mask, iteration=5)   # (4, 4)

``K`` (3, 3) pixels, ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float metres (0 = none), ``ob_mask`` (H, W) bool,
the mesh in metres. ``ob_in_cam`` maps the mesh's own coordinates to the OpenCV camera frame (FoundationPose
centres the mesh internally and returns the pose of the mesh *as given*, ``get_tf_to_centered_mesh``). Here the
mesh is the stage-1 canonical mesh scaled to metres, ``s C`` (bbox-centred already), so ``X = R (s C) + t``: the
returned ``R``, ``t`` replace stage 1's and ``C``, ``s`` are kept. The depth is the point map's z with its
``K_used``, so the point map must be metric. CUDA only (nvdiffrast, its own networks and weights): the estimator is
built lazily from ``repo`` (``$ROTENV_FOUNDATIONPOSE_REPO``, the checkout holding ``estimater.py`` and
``weights/``), once, and re-pointed at each new mesh with its ``reset_object``; tests pass a stand-in
``estimator_factory(mesh) -> object with register(K, rgb, depth, ob_mask, iteration=...)``.
"""
from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from rotenv import so3
from rotenv.config import options_config
from rotenv.errors import InvalidConfigError
from rotenv.errors import MissingWeightsError, NeedsCudaError
from rotenv.observation import Observation
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed

REPO_ENV = "ROTENV_FOUNDATIONPOSE_REPO"


@dataclass(frozen=True)
class FoundationPoseConfig:
    """Options of ``pose_stage="foundationpose"``: ``repo`` (the FoundationPose checkout; "" =
    ``$ROTENV_FOUNDATIONPOSE_REPO``), ``iteration`` (refinement iterations of ``register``)."""

    repo: str = ""
    iteration: int = 5

    def __post_init__(self) -> None:
        if self.iteration < 1:
            raise InvalidConfigError(f"iteration must be >= 1, got {self.iteration}")


def pose_from_ob_in_cam(ob_in_cam: Any) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) of a (4, 4) object-in-camera matrix (tensor or array); ReconstructionFailed if it is
    not a finite rigid transform."""
    T = np.asarray(ob_in_cam.detach().cpu().numpy() if hasattr(ob_in_cam, "detach") else ob_in_cam, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ReconstructionFailed(f"FoundationPose returned {T.shape} {'' if np.isfinite(T).all() else 'non-finite '}"
                                   "pose; expected a finite (4, 4) ob_in_cam")
    R = T[:3, :3]
    if not so3.is_rotation(R):
        raise ReconstructionFailed("FoundationPose's ob_in_cam rotation is not a rotation matrix")
    return R, T[:3, 3].copy()


class FoundationPoseStage:
    """Pose stage: FoundationPose ``register`` with the stage-1 mesh (metres) on the view's RGB, depth and mask."""

    name = "foundationpose"
    summary = 'NVIDIA FoundationPose register() with the stage-1 mesh (CUDA; repo= or $ROTENV_FOUNDATIONPOSE_REPO)'
    requires = ('nvdiffrast',)
    install = "FoundationPose's own environment (github NVlabs/FoundationPose: CUDA, nvdiffrast, its weights; not on PyPI), with rotenv installed into it; see docs/adapters.md"
    options = FoundationPoseConfig

    def __init__(self, config: FoundationPoseConfig | None = None, /, *, estimator_factory: Callable[[trimesh.Trimesh], Any] | None = None, **options) -> None:
        self.config = options_config(FoundationPoseConfig, config, options, "pose stage 'foundationpose' options")
        self._factory = estimator_factory
        self._est = None
        self._mesh_key = None

    def _real_factory(self) -> Callable[[trimesh.Trimesh], Any]:
        repo = self.config.repo or os.environ.get(REPO_ENV, "")
        if not repo or not (Path(repo).expanduser() / "estimater.py").is_file():
            raise MissingWeightsError(f"pose stage 'foundationpose' needs the FoundationPose checkout (github "
                                      f"NVlabs/FoundationPose, with its weights/ and built extensions): pass "
                                      f"pose_stage_kwargs={{'repo': '/path/to/FoundationPose'}} or set ${REPO_ENV} "
                                      f"(got {repo!r}); it runs on CUDA only, in FoundationPose's own environment")
        import torch

        if not torch.cuda.is_available():
            raise NeedsCudaError(f"pose stage 'foundationpose' runs on CUDA only (nvdiffrast); "
                                 f"torch.cuda.is_available() is False here (torch {torch.__version__})")
        repo = str(Path(repo).expanduser())
        if repo not in sys.path:
            sys.path.insert(0, repo)
        import nvdiffrast.torch as dr  # noqa: PLC0415
        from estimater import FoundationPose, PoseRefinePredictor, ScorePredictor  # noqa: PLC0415

        scorer, refiner, glctx = ScorePredictor(), PoseRefinePredictor(), dr.RasterizeCudaContext()

        def build(mesh: trimesh.Trimesh):
            if self._est is None:
                return FoundationPose(model_pts=mesh.vertices, model_normals=mesh.vertex_normals, mesh=mesh,
                                      scorer=scorer, refiner=refiner, glctx=glctx)
            self._est.reset_object(model_pts=mesh.vertices, model_normals=mesh.vertex_normals, mesh=mesh)
            return self._est

        return build

    def _estimator(self, mesh_m: trimesh.Trimesh, key) -> Any:
        if self._factory is None:
            self._factory = self._real_factory()
        if self._est is None or self._mesh_key is None or key[0] is not self._mesh_key[0] or key[1] != self._mesh_key[1]:
            self._est = self._factory(mesh_m)
            self._mesh_key = key  # holds the mesh itself: an id could be reused by another mesh once it is freed
        return self._est

    def refine(self, observation: Observation, i: int, stage1: ObjectRecon) -> ObjectRecon:
        pm = observation.point_map
        if pm is None or not pm.is_metric:
            raise ReconstructionFailed("foundationpose needs a metric point map (depth in metres)")
        mask = observation.mask(i)
        if not (mask & pm.valid).any():
            raise ReconstructionFailed(f"object {i} has no depth inside its mask")
        s = float(stage1.s)
        mesh_m = stage1.canonical_mesh.copy()
        mesh_m.apply_scale(s)
        est = self._estimator(mesh_m, (stage1.canonical_mesh, s))
        T = est.register(K=np.asarray(pm.K_used, dtype=np.float64), rgb=np.asarray(observation.rgb),
                         depth=np.asarray(observation.depth_m, dtype=np.float32), ob_mask=mask,
                         iteration=self.config.iteration)
        R, t = pose_from_ob_in_cam(T)
        return ObjectRecon(stage1.canonical_mesh, R, t, s)

    def close(self) -> None:
        self._est = None
        self._factory = None


__all__ = ["FoundationPoseConfig", "FoundationPoseStage", "REPO_ENV", "pose_from_ob_in_cam"]
