"""The default reconstructor ``geometric`` (rotenv/recon/geometric.py) on analytic point maps.

Analytic cases: point maps of boxes and cylinders sampled on symmetric grids in known poses in the camera
frame, built directly as an :class:`~rotenv.observation.Observation` with a :class:`PointMap`. A symmetric
grid has a diagonal covariance in the solid's own frame, so the principal in-plane axis, the centre and the
extents are exact: the rule of the module docstring gives R's columns (Z = the normalised up prior, X = the
principal in-plane axis with a non-negative camera-x component, Y = Z x X), ``t`` = the centre, ``s`` = the
largest extent and a canonical box of extents ``extents / s``, to rounding."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rotenv.errors import InvalidConfigError, ReconstructionFailed
from rotenv.observation import Observation, PointMap
from rotenv.recon.base import ObjectRecon
from rotenv.recon.geometric import DEFAULT_UP_PRIOR_CAM, Geometric


#: float64 rounding on points ~0.5 m from the camera: R, t, s and the canonical extents of the box and
#: lying-cylinder cases are off by at most 7.8e-16 (measured)
EXACT = 1e-14
UP = np.asarray(DEFAULT_UP_PRIOR_CAM) / np.linalg.norm(DEFAULT_UP_PRIOR_CAM)


def _observation(points: np.ndarray, n_invalid: int = 0, width: int = 80) -> Observation:
    """One object (index 0) whose mask holds ``points`` (M, 3), camera frame, one per pixel in row-major
    order; the first ``n_invalid`` of them are marked as pixels without a point."""
    m = len(points)
    h = m // width + 2
    pm = np.zeros((h * width, 3), np.float64)
    valid = np.zeros(h * width, bool)
    inst = np.zeros(h * width, np.int32)
    pm[width:width + m] = points  # row 0 is background
    valid[width + n_invalid:width + m] = True
    inst[width:width + m] = 1
    K = np.array([[300.0, 0.0, width / 2], [0.0, 300.0, h / 2], [0.0, 0.0, 1.0]])
    point_map = PointMap(pm.reshape(h, width, 3), valid.reshape(h, width), K)
    obs = Observation(rgb=np.zeros((h, width, 3), np.uint8), instance=inst.reshape(h, width), K=K, n_objects=1)
    return obs.with_point_map(point_map)


def _frame(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) with Z = z and X = x_hint made orthogonal to z."""
    z = np.asarray(z, float) / np.linalg.norm(z)
    x = np.asarray(x_hint, float) - (np.asarray(x_hint, float) @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _box_grid(extents, n=(9, 7, 5)) -> np.ndarray:
    """A symmetric grid (N, 3) filling a box of ``extents`` (metres) centred at 0, faces included."""
    axes = [np.linspace(-e / 2, e / 2, k) for e, k in zip(extents, n)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def _box_surface(extents, n=9) -> np.ndarray:
    """Points on the 6 faces of a box (a symmetric grid per face), centred at 0."""
    g = _box_grid(extents, (n, n, n))
    half = np.asarray(extents) / 2
    return g[(np.abs(np.abs(g) - half) < 1e-12).any(axis=1)]


def _cylinder_surface(radius: float, length: float, n_angle: int = 24, n_len: int = 11) -> np.ndarray:
    """Points on a cylinder's side and caps, axis along local X, centred at 0 (n_angle divisible by 4, so
    the extent across the axis is exactly 2 * radius along local Y and Z)."""
    phi = 2 * np.pi * np.arange(n_angle) / n_angle
    x = np.linspace(-length / 2, length / 2, n_len)
    side = np.stack([np.repeat(x, n_angle), np.tile(radius * np.cos(phi), n_len),
                     np.tile(radius * np.sin(phi), n_len)], -1)
    caps = [np.stack([np.full(n_angle, e), r * np.cos(phi), r * np.sin(phi)], -1)
            for e in (-length / 2, length / 2) for r in (radius / 3, 2 * radius / 3)]
    return np.vstack([side, *caps, [[-length / 2, 0, 0], [length / 2, 0, 0]]])


def _place(local: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return local @ R.T + t


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[(hi if k & 1 << a else lo)[a] for a in range(3)] for k in range(8)])


def _assert_layout(rec: ObjectRecon, R_exp: np.ndarray, t_exp: np.ndarray, extents_exp, tol=EXACT) -> None:
    """R, t, s, the canonical box's extents and its placement against the analytic values."""
    ext = np.asarray(extents_exp, float)
    s = ext.max()
    np.testing.assert_allclose(rec.R, R_exp, atol=tol, rtol=0)
    np.testing.assert_allclose(rec.t, t_exp, atol=tol, rtol=0)
    assert abs(rec.s - s) < tol
    lo, hi = rec.canonical_mesh.bounds
    np.testing.assert_allclose(hi - lo, ext / s, atol=tol, rtol=0)
    np.testing.assert_allclose((lo + hi) / 2, 0.0, atol=tol)
    assert abs((hi - lo).max() - 1.0) < tol  # the canonical frame's largest extent is 1
    # the canonical box placed by the layout is the solid's bounding box in the camera frame
    placed = _box_corners(lo, hi) * rec.s @ rec.R.T + rec.t
    want = _box_corners(-ext / 2, ext / 2) @ R_exp.T + t_exp
    d = np.linalg.norm(placed[:, None] - want[None], axis=2)
    assert np.all(d.min(axis=1) < 10 * tol) and np.all(d.min(axis=0) < 10 * tol)
    rec.check()


@pytest.mark.parametrize("x_hint, flips", [((1.0, 0.3, -0.2), False), ((-1.0, 0.4, 0.1), True),
                                           ((0.2, 1.0, 0.0), False), ((-0.3, -1.0, 0.5), True)])
def test_box_upright_in_the_prior_frame(x_hint, flips):
    """A box whose up axis is the prior: Z is the prior, X the box's long in-plane axis signed towards the
    camera's +x, t its centre, s its largest extent, the canonical box its extents / s."""
    R_box = _frame(UP, x_hint)
    assert (R_box[0, 0] < 0) == flips
    t = np.array([0.04, -0.03, 0.55])
    ext = (0.12, 0.07, 0.05)
    rec = Geometric().reconstruct(_observation(_place(_box_grid(ext), R_box, t)), 0)
    sign = -1.0 if flips else 1.0  # the documented sign: X towards the camera's +x (image right)
    R_exp = R_box @ np.diag([sign, sign, 1.0])  # X and Y flip together (Y = Z x X)
    assert rec.R[0, 0] >= 0
    _assert_layout(rec, R_exp, t, ext)


def test_canonical_box_is_trimeshs_box_of_the_extents():
    """The canonical mesh is a closed box equal, vertex for vertex and face for face, to
    ``trimesh.creation.box`` of the normalised extents (built from a cached unit box, without processing)."""
    import trimesh

    ext = (0.12, 0.07, 0.05)
    for R_box in (_frame(UP, (1.0, 0.0, 0.0)), _frame(UP, (0.3, 1.0, 0.0))):
        mesh = Geometric().reconstruct(_observation(_place(_box_grid(ext), R_box, np.array([0.0, 0.0, 0.6]))),
                                       0).canonical_mesh
        ref = trimesh.creation.box(extents=mesh.extents)
        assert np.array_equal(mesh.faces, ref.faces)
        np.testing.assert_allclose(mesh.vertices, ref.vertices, rtol=0, atol=1e-15)
        assert mesh.is_watertight and mesh.is_volume


def test_tall_box_surface_scale_is_its_height():
    """Only the box's surface (what a depth camera sees of all sides), tallest along Z: s is the height and
    the canonical box is (e_x, e_y, e_z) / e_z."""
    R_box = _frame(UP, (1.0, 0.0, 0.0))
    t = np.array([-0.05, 0.02, 0.62])
    ext = (0.06, 0.04, 0.15)
    rec = Geometric().reconstruct(_observation(_place(_box_surface(ext), R_box, t)), 0)
    _assert_layout(rec, R_box, t, ext)
    assert rec.canonical_mesh.extents[2] == pytest.approx(1.0, abs=EXACT)


def test_box_without_its_bottom_face_is_centred_on_its_bounding_box():
    """What a camera above the table sees: the top and the four sides, no bottom face. The points' mean is
    then above the box's centre; t must be the centre of the bounding box (the canonical frame's origin),
    not the mean."""
    R_box = _frame(UP, (1.0, -0.2, 0.1))
    t = np.array([0.02, 0.01, 0.5])
    ext = (0.1, 0.08, 0.06)
    local = _box_surface(ext)
    local = local[local[:, 2] > -ext[2] / 2 + 1e-9]  # drop the bottom face's interior ...
    local = np.vstack([local, _box_corners(-np.asarray(ext) / 2, np.asarray(ext) / 2)[:4]])  # ... keep its rim
    pts = _place(local, R_box, t)
    assert np.linalg.norm(pts.mean(axis=0) - t) > 0.005
    rec = Geometric().reconstruct(_observation(pts), 0)
    _assert_layout(rec, R_box, t, ext)


def test_lying_cylinder_axis_is_x():
    """A cylinder lying in the plane orthogonal to the prior: X is its axis (signed towards camera +x), the
    extents are (length, 2 r, 2 r)."""
    R_cyl = _frame(UP, (-0.8, 0.5, 0.3))  # axis with a negative camera-x component: X must flip
    t = np.array([0.0, 0.05, 0.5])
    r, length = 0.03, 0.16
    rec = Geometric().reconstruct(_observation(_place(_cylinder_surface(r, length), R_cyl, t)), 0)
    _assert_layout(rec, R_cyl @ np.diag([-1.0, -1.0, 1.0]), t, (length, 2 * r, 2 * r))


def test_standing_cylinder_up_and_centre():
    """A cylinder standing along the prior: no preferred in-plane axis, but Z, t, the height and an in-plane
    extent between the inscribed and circumscribed widths of the 24-gon are fixed."""
    R_cyl = _frame(UP, (1.0, 0.0, 0.0)) @ Rotation.from_euler("y", -90, degrees=True).as_matrix()
    assert np.allclose(R_cyl[:, 0], UP)  # the cylinder's local X (its axis) is up
    t = np.array([0.03, 0.0, 0.58])
    r, h = 0.035, 0.11
    rec = Geometric().reconstruct(_observation(_place(_cylinder_surface(r, h), R_cyl, t)), 0)
    np.testing.assert_allclose(rec.R[:, 2], UP, atol=EXACT)
    assert rec.R[0, 0] >= 0 and abs(rec.R[:, 0] @ UP) < EXACT
    np.testing.assert_allclose(rec.t, t, atol=EXACT)
    ext = rec.canonical_mesh.extents * rec.s
    assert ext[2] == pytest.approx(h, abs=EXACT) and rec.s == pytest.approx(h, abs=EXACT)
    for e in ext[:2]:
        assert 2 * r * np.cos(np.pi / 24) - EXACT <= e <= 2 * r + EXACT


@pytest.mark.parametrize("up", [(0.0, 0.0, -2.0), (0.3, -1.0, -0.4), (0.0, -0.5, -0.866)])
def test_up_prior_is_z_whatever_the_object(up):
    """The prior is not estimated: Z is the normalised prior even for a box tilted 25 deg away from it; the
    box's extents are then those of its bounding box in the prior's frame (checked by containment)."""
    u = np.asarray(up) / np.linalg.norm(up)
    tilt = Rotation.from_rotvec(np.radians(25) * _frame(u, (1, 0, 0))[:, 0]).as_matrix()
    R_box = tilt @ _frame(u, (1.0, 0.2, 0.0))
    pts = _place(_box_grid((0.1, 0.06, 0.04)), R_box, np.array([0.0, 0.0, 0.6]))
    rec = Geometric(up_prior_cam=up).reconstruct(_observation(pts), 0)
    np.testing.assert_allclose(rec.R[:, 2], u, atol=EXACT)
    np.testing.assert_allclose(rec.R.T @ rec.R, np.eye(3), atol=EXACT)
    assert np.linalg.det(rec.R) == pytest.approx(1.0, abs=EXACT)
    # the points fill the placed canonical box: every point inside, every face touched
    local = (pts - rec.t) @ rec.R / rec.s
    lo, hi = rec.canonical_mesh.bounds
    assert np.all(local >= lo - EXACT) and np.all(local <= hi + EXACT)
    np.testing.assert_allclose(local.min(axis=0), lo, atol=EXACT)
    np.testing.assert_allclose(local.max(axis=0), hi, atol=EXACT)


def test_too_few_points_fail_and_the_threshold_is_inclusive():
    pts = _place(_box_grid((0.1, 0.05, 0.04), (7, 7, 1)), np.eye(3), np.array([0.0, 0.0, 0.5]))  # 49 points
    with pytest.raises(ReconstructionFailed, match="49 valid points"):
        Geometric().reconstruct(_observation(pts), 0)
    rec = Geometric(min_points=49).reconstruct(_observation(pts), 0)
    assert rec.s == pytest.approx(0.1, abs=EXACT)


def test_only_valid_pixels_of_the_mask_count():
    """100 mask pixels of which 60 have no point: 40 valid points, fewer than 50."""
    pts = _place(_box_grid((0.1, 0.05, 0.04), (5, 5, 4)), np.eye(3), np.array([0.0, 0.0, 0.5]))
    assert len(pts) == 100
    Geometric().reconstruct(_observation(pts), 0)
    with pytest.raises(ReconstructionFailed, match="40 valid points"):
        Geometric().reconstruct(_observation(pts, n_invalid=60), 0)


def test_degenerate_point_set_fails():
    with pytest.raises(ReconstructionFailed, match="degenerate"):
        Geometric().reconstruct(_observation(np.tile([0.01, 0.02, 0.5], (80, 1))), 0)


@pytest.mark.parametrize("up", [(0.0, 0.0, 0.0), (1.0, np.nan, 0.0), (1.0, 0.0)])
def test_bad_up_prior_is_refused(up):
    with pytest.raises(InvalidConfigError, match="up_prior_cam"):
        Geometric(up_prior_cam=up)
