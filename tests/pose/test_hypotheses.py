"""rotenv.pose.hypotheses: the rotation hypothesis sets of the icp pose stage."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rotenv.pose.hypotheses import hypothesis_rotations
from rotenv.pose.icp import IcpPoseConfig


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0))))


def test_hypothesis_sets() -> None:
    for kind, n in (("icosahedral", 60), ("cube", 24), ("stage1", 1)):
        G = hypothesis_rotations(IcpPoseConfig(hypotheses=kind))
        assert G.shape == (n, 3, 3)
        np.testing.assert_allclose(G[0], np.eye(3), atol=1e-12)
        np.testing.assert_allclose(G @ G.transpose(0, 2, 1), np.broadcast_to(np.eye(3), G.shape), atol=1e-9)
    G = hypothesis_rotations(IcpPoseConfig(hypotheses="uniform", n_hypotheses=10, seed=3))
    assert G.shape == (10, 3, 3) and np.allclose(G[0], np.eye(3))
    np.testing.assert_array_equal(G, hypothesis_rotations(IcpPoseConfig(hypotheses="uniform", n_hypotheses=10, seed=3)))
    # the icosahedral set covers SO(3) to within 45 deg
    Gi = hypothesis_rotations(IcpPoseConfig())
    for R in Rotation.random(200, random_state=0).as_matrix():
        assert min(_angle_deg(R, g) for g in Gi) < 45.0
