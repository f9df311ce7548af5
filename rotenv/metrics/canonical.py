"""Canonical-mesh metric (docs/metrics.md; arXiv 2606.22987, Sec. "Canonical Mesh", Eq. 6): ``Rot_can``; and the test
that finds a canonical mesh's axes of revolution, which the ICP-based metrics do not count turns about.

Canonical clouds are (N, 3) points sampled from the canonical meshes reconstructed from the two views, in the
canonical object frame (docs/conventions.md: origin at the bounding-box centre, +Z up, largest extent 1), so they
are unitless and no camera motion needs undoing.
"""
from __future__ import annotations

import numpy as np
import trimesh

from rotenv import so3
from rotenv.errors import RotenvInputError, import_open3d
from rotenv.metrics.layout import ICP_C_MAX_ITER, icp_angle_deg
from rotenv.metrics.pointcloud import as_cloud, bbox_diagonal, sample_surface

#: Correspondence radius of Rot_can as a fraction of the reference canonical cloud's bounding-box diagonal,
#: the same value and argument as ICP-C (:data:`rotenv.metrics.layout.ICP_C_MAX_CORR_FRAC`): a rotation by
#: theta <= 30 deg moves a point at radius r <= diag / 2 by <= 0.26 diag, inside 0.5 diag. For a canonical
#: object (largest extent 1) the diagonal lies in [1, sqrt(3)], so the radius is 0.5 to 0.87 canonical units.
ROT_CAN_MAX_CORR_FRAC = 0.5

#: Turns (deg) that :func:`revolution_axes` applies about each axis. No polygonal section with fewer than 360
#: sides maps onto itself under either (37 is prime and does not divide 360; 101 neither), so a prism or a
#: faceted solid of revolution passes only through its closeness to the smooth solid.
REVOLUTION_TEST_TURNS_DEG = (37.0, 101.0)

#: Mean distance of the turned surface samples to the mesh, as a fraction of the mesh's largest extent, under
#: which a turn counts as mapping the mesh onto itself. Measured on the shipped kinds (12 draws each): the
#: faceted solids of revolution (can, bowl, bottle, cup, 20-24 sections) stay below 0.0022 about Z; every
#: other (kind, axis) pair, the mug's handle included, is at least 0.028 (a box's Z: 0.038, a book's Z: 0.028).
REVOLUTION_TOL = 0.01

#: Surface samples that :func:`revolution_axes` turns.
REVOLUTION_POINTS = 100


def revolution_axes(
    mesh: trimesh.Trimesh,
    tol: float = REVOLUTION_TOL,
    n_points: int = REVOLUTION_POINTS,
    seed: int = 0,
) -> tuple[int, ...]:
    """Axes of the mesh's frame (0 = X, 1 = Y, 2 = Z), through its origin, about which ``mesh`` is a solid
    of revolution: each turn of :data:`REVOLUTION_TEST_TURNS_DEG` about the axis moves ``n_points`` surface
    samples (seeded) to a mean exact distance from the mesh below ``tol`` times its largest extent.

    For a canonical mesh (origin at the bounding-box centre, +Z up) a can, bowl, bottle or cup gives ``(2,)``,
    a sphere ``(0, 1, 2)`` and a box, mug or wedge ``()``. The ICP-based metrics take the axes (rotated into
    the clouds' frame) as their ``symmetry_axes``. Costs ~1 ms for a few hundred faces (open3d ray casting).
    """
    if not (np.isfinite(tol) and tol > 0):
        raise RotenvInputError(f"tol must be a positive fraction of the mesh's extent, got {tol}")
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    if len(f) == 0:
        raise RotenvInputError("revolution_axes needs a mesh with faces")
    extent = float((v.max(axis=0) - v.min(axis=0)).max())
    if not extent > 0:
        raise RotenvInputError("revolution_axes needs a mesh with a non-zero extent")
    o3d = import_open3d("revolution_axes")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    P = sample_surface(mesh, int(n_points), seed=seed)

    def maps_onto_itself(axis: int, turn_deg: float) -> bool:
        R = so3.exp(np.radians(turn_deg) * np.eye(3)[axis])
        d = scene.compute_distance(o3d.core.Tensor((P @ R.T).astype(np.float32))).numpy()
        return float(d.mean()) < tol * extent

    return tuple(k for k in range(3) if all(maps_onto_itself(k, a) for a in REVOLUTION_TEST_TURNS_DEG))


def rot_can_deg(
    C_ref: np.ndarray,
    C_rot: np.ndarray,
    max_corr_frac: float = ROT_CAN_MAX_CORR_FRAC,
    max_iter: int = ICP_C_MAX_ITER,
    symmetry_axes: np.ndarray | None = None,
) -> float:
    """The paper's Rot_can (degrees): angle of the ICP rotation aligning the two canonical clouds.

    ``C_ref`` (N, 3) is sampled from the canonical mesh reconstructed from the reference view, ``C_rot``
    (M, 3) from the rotated view's, both in the canonical frame (unitless). Point-to-point ICP
    (:func:`rotenv.metrics.layout.icp_angle_deg`) runs from the identity, aligning ``C_rot`` onto ``C_ref``
    with correspondence radius ``max_corr_frac * L_diag(C_ref)`` (:data:`ROT_CAN_MAX_CORR_FRAC`); it estimates
    a translation too (dropped), and the clouds are not re-centred, since the canonical frame is already
    centred by construction. 0 means the canonical orientation did not change across views.

    ``symmetry_axes`` (K, 3), canonical frame: the reference mesh's axes of revolution, e.g.
    ``np.eye(3)[list(revolution_axes(mesh_ref))]``; turns about them are not counted, as in ICP-C
    (:func:`rotenv.metrics.layout.icp_c_deg`). Without them every rotation counts.
    """
    a = as_cloud(C_ref, "C_ref")
    b = as_cloud(C_rot, "C_rot")
    diag = bbox_diagonal(a)
    if not diag > 0:
        raise RotenvInputError("C_ref has a zero bounding-box diagonal (all points coincide)")
    return icp_angle_deg(b, a, max_corr_frac * diag, max_iter=max_iter, symmetry_axes=symmetry_axes)
