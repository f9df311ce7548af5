"""Canonical-mesh metric (DESIGN section 5, paper Sec. "Canonical Mesh", Eq. 6): ``Rot_can``.

Canonical clouds are (N, 3) points sampled from the canonical meshes reconstructed from the two views, in the
canonical object frame (DESIGN section 2: origin at the bounding-box centre, +Z up, largest extent 1), so they
are unitless and no camera motion needs undoing.
"""
from __future__ import annotations

import numpy as np

from rotenv.metrics.layout import ICP_C_MAX_ITER, icp_rotation
from rotenv.metrics.pointcloud import as_cloud, bbox_diagonal
from rotenv import so3

#: Correspondence radius of Rot_can as a fraction of the reference canonical cloud's bounding-box diagonal,
#: the same value and argument as ICP-C (:data:`rotenv.metrics.layout.ICP_C_MAX_CORR_FRAC`): a rotation by
#: theta <= 30 deg moves a point at radius r <= diag / 2 by <= 0.26 diag, inside 0.5 diag. For a canonical
#: object (largest extent 1) the diagonal lies in [1, sqrt(3)], so the radius is 0.5 to 0.87 canonical units.
ROT_CAN_MAX_CORR_FRAC = 0.5


def rot_can_deg(
    C_ref: np.ndarray,
    C_rot: np.ndarray,
    max_corr_frac: float = ROT_CAN_MAX_CORR_FRAC,
    max_iter: int = ICP_C_MAX_ITER,
) -> float:
    """The paper's Rot_can (degrees): angle of the ICP rotation aligning the two canonical clouds.

    ``C_ref`` (N, 3) is sampled from the canonical mesh reconstructed from the reference view, ``C_rot``
    (M, 3) from the rotated view's, both in the canonical frame (unitless). Point-to-point ICP
    (:func:`rotenv.metrics.layout.icp_rotation`) runs from the identity, aligning ``C_rot`` onto ``C_ref``
    with correspondence radius ``max_corr_frac * L_diag(C_ref)`` (:data:`ROT_CAN_MAX_CORR_FRAC`); it estimates
    a translation too (dropped), and the clouds are not re-centred, since the canonical frame is already
    centred by construction. 0 means the canonical orientation did not change across views; rotations about
    a shape's symmetry axes are invisible, as in the paper.
    """
    a = as_cloud(C_ref, "C_ref")
    b = as_cloud(C_rot, "C_rot")
    diag = bbox_diagonal(a)
    if not diag > 0:
        raise ValueError("C_ref has a zero bounding-box diagonal (all points coincide)")
    return so3.angle_deg(icp_rotation(b, a, max_corr_frac * diag, max_iter=max_iter))
