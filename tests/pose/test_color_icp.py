"""Pose stage ``color_icp`` (rotenv.pose.color_icp: open3d coloured / point-to-plane ICP, CPU) on the env's
rendered views."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from helpers import axis_action, make_env, perturb
from rotenv.errors import ReconstructionFailed
from rotenv.observation import Observation, PointMap
from rotenv.recon.base import ObjectRecon


def adds_m(o, R, t) -> float:
    """ADD-S (m): mean distance from the mesh vertices placed at (R, t) to the nearest vertex placed at the
    truth (symmetric objects are not penalised for an equivalent pose)."""
    P = o.scale_m * np.asarray(o.canonical_mesh.vertices)
    return float(cKDTree(P @ o.R_cam_obj.T + o.t_cam_obj).query(P @ R.T + t)[0].mean())


@pytest.mark.slow
def test_color_icp_recovers_a_perturbed_pose_on_rendered_views(perturbed_stage1):
    env = make_env(reconstructor=perturbed_stage1, pose_stage="color_icp", gar=False)
    before, after = [], []
    try:
        for seed in (0, 1, 2):
            env.reset(seed=seed)
            for axis, angle in (("yaw", 12), ("pitch", -10), ("roll", 20)):
                _, _, _, _, info = env.step(axis_action(axis, angle))
                for i in np.flatnonzero(info["valid"]):
                    o = env.last_truth[i]
                    before.append(adds_m(o, *perturb(o, i)))
                    after.append(adds_m(o, info["layout_R"][i], info["layout_t"][i]))
    finally:
        env.close()
    before, after = np.array(before), np.array(after)
    assert len(after) >= 20
    # measured (320x240, these 9 views, 35 objects): ADD-S 4.5 mm median before, 0.68 mm median and 4.2 mm
    # max after; every object closer than before (largest ratio 0.96: partial views of boxes slide)
    assert (after < before).all(), np.round(1e3 * np.c_[before, after], 2)
    assert np.median(after) < 1.5e-3 and np.median(after / before) < 0.35


def test_color_icp_refuses_a_tiny_segment():
    from rotenv.pose.color_icp import ColoredIcpPoseStage
    import trimesh

    obs = Observation(rgb=np.zeros((8, 8, 3), np.uint8), instance=np.zeros((8, 8), np.int32), K=np.eye(3),
                      n_objects=1).with_point_map(PointMap.from_depth(np.ones((8, 8)), np.eye(3)))
    box = trimesh.creation.box((1, 1, 1))
    with pytest.raises(ReconstructionFailed, match="segment has 0 points"):
        ColoredIcpPoseStage().refine(obs, 0, ObjectRecon(box, np.eye(3), np.zeros(3), 0.1))
