"""The rotation sets of the ``icp`` pose stage's hypotheses ``R_1 G_k``.

Each set is a stack ``G`` (K, 3, 3) of canonical-frame rotations with ``G[0]`` the identity (the stage-1
rotation itself): the 60 rotations of the icosahedral group (every rotation lies within 44 deg of one of
them), the 24 of the cube group (within 62 deg), seeded uniform draws, or the identity alone.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

HYPOTHESIS_KINDS = ("icosahedral", "cube", "uniform", "stage1")
GROUP_SIZE = {"icosahedral": 60, "cube": 24, "stage1": 1}  # the fixed sets' sizes


def group_rotations(kind: str) -> np.ndarray:
    """The rotations (K, 3, 3) of the icosahedral (``kind="icosahedral"``, K = 60) or the cube group (``"cube"``,
    K = 24), the identity first."""
    G = Rotation.create_group("I" if kind == "icosahedral" else "O").as_matrix()
    ident = int(np.argmin(np.abs(G - np.eye(3)).reshape(len(G), -1).sum(axis=1)))
    return np.concatenate([np.eye(3)[None], np.delete(G, ident, axis=0)])


def hypothesis_rotations(config) -> np.ndarray:
    """The canonical-frame rotations ``G_k`` (K, 3, 3) of the hypotheses ``R_1 G_k``; ``G_0`` is the identity.
    ``config``: an :class:`rotenv.pose.icp.IcpPoseConfig` (its ``hypotheses``, ``n_hypotheses`` and ``seed``)."""
    kind = config.hypotheses
    if kind == "stage1":
        return np.eye(3)[None]
    if kind == "uniform":
        rest = Rotation.random(config.n_hypotheses - 1, random_state=config.seed).as_matrix().reshape(-1, 3, 3)
        return np.concatenate([np.eye(3)[None], rest])
    return group_rotations(kind)


__all__ = ["GROUP_SIZE", "HYPOTHESIS_KINDS", "group_rotations", "hypothesis_rotations"]
