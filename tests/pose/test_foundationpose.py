"""Pose stage ``foundationpose`` (rotenv.pose.foundationpose) end to end on a stand-in estimator with
FoundationPose's ``register`` signature, and what it needs without its repository or CUDA."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import axis_action, make_env
from rotenv.errors import MissingDependencyError, MissingWeightsError, ReconstructionFailed
from rotenv.observation import Observation, PointMap
from rotenv.pose.foundationpose import FoundationPoseStage
from rotenv.recon.base import ObjectRecon
from rotenv.registry import POSE_STAGES


class StandInFoundationPose:
    """FoundationPose as rotenv sees it (NVlabs/FoundationPose ``estimater.py``): built with the mesh in metres,
    ``register(K, rgb, depth, ob_mask, ob_id=None, glctx=None, iteration=5)`` -> (4, 4) ob_in_cam of that mesh.
    It answers with the truth of the object whose centre is nearest the masked depth back-projected with K."""

    def __init__(self, mesh, holder):
        self.mesh, self.holder = mesh, holder
        holder.setdefault("built", 0)
        holder["built"] += 1

    def register(self, K, rgb, depth, ob_mask, ob_id=None, glctx=None, iteration=5):
        assert K.shape == (3, 3) and depth.dtype == np.float32 and ob_mask.dtype == bool and iteration == 5
        v, u = np.nonzero(ob_mask & (depth > 0))
        z = depth[v, u].astype(np.float64)
        pts = np.c_[(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z]
        truth = self.holder["env"].last_truth
        o = min(truth, key=lambda o: np.linalg.norm(o.t_cam_obj - pts.mean(0)))
        # the mesh it was given is the stage-1 mesh in metres (s C): compare with the truth's
        assert np.abs(np.asarray(self.mesh.vertices) - o.scale_m * np.asarray(o.canonical_mesh.vertices)).max() < 1e-12
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = o.R_cam_obj, o.t_cam_obj
        return T


def test_foundationpose_stage_end_to_end_on_a_stand_in(perturbed_stage1):
    holder: dict = {}
    POSE_STAGES.register("foundationpose_standin",
                         lambda: FoundationPoseStage(estimator_factory=lambda mesh: StandInFoundationPose(mesh, holder)),
                         source="tests")
    try:
        env = make_env(reconstructor=perturbed_stage1, pose_stage="foundationpose_standin", gar=False,
                       width=160, height=120)
        holder["env"] = env
        try:
            env.reset(seed=1)
            _, _, _, _, info = env.step(axis_action("pitch", -10))
            truth = env.last_truth
        finally:
            env.close()
    finally:
        POSE_STAGES.unregister("foundationpose_standin")
    v = np.flatnonzero(info["valid"])
    assert len(v) >= 1 and holder["built"] >= 1
    for i in v:  # the stage-1 perturbation is replaced by FoundationPose's pose; mesh and scale kept
        assert np.abs(info["layout_R"][i] - truth[i].R_cam_obj).max() < 1e-12
        assert np.abs(info["layout_t"][i] - truth[i].t_cam_obj).max() < 1e-12
        assert info["layout_s"][i] == truth[i].scale_m


def test_foundationpose_without_its_repo_or_cuda_says_what_it_needs(monkeypatch):
    monkeypatch.delenv("ROTENV_FOUNDATIONPOSE_REPO", raising=False)
    with pytest.raises(MissingDependencyError, match="nvdiffrast.*NVlabs/FoundationPose"):
        POSE_STAGES.make("foundationpose")
    import trimesh

    obs = Observation(rgb=np.zeros((8, 8, 3), np.uint8), instance=np.ones((8, 8), np.int32), K=np.eye(3),
                      n_objects=1).with_point_map(PointMap.from_depth(np.ones((8, 8)), np.eye(3)))
    stage1 = ObjectRecon(trimesh.creation.box((1, 1, 1)), np.eye(3), np.array([0, 0, 1.0]), 0.1)
    with pytest.raises(MissingWeightsError, match="ROTENV_FOUNDATIONPOSE_REPO"):
        FoundationPoseStage().refine(obs, 0, stage1)
    relative = obs.with_point_map(PointMap.from_depth(np.ones((8, 8)), np.eye(3), is_metric=False))
    with pytest.raises(ReconstructionFailed, match="metric"):
        FoundationPoseStage(estimator_factory=lambda m: None).refine(relative, 0, stage1)

    class Broken:
        def register(self, K, rgb, depth, ob_mask, ob_id=None, glctx=None, iteration=5):
            return np.full((4, 4), np.nan)

    with pytest.raises(ReconstructionFailed, match="non-finite"):
        FoundationPoseStage(estimator_factory=lambda m: Broken()).refine(obs, 0, stage1)
