"""Penetration metric against analytic cases and a brute-force separating-axis enumeration."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from rotenv.metrics.physics import (
    DEFAULT_PEN_THRESHOLD,
    convex_hull3,
    pairwise_penetration,
    pen_rate,
    penetration_depth_m,
)


def _box(extents, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    m = trimesh.creation.box(extents)
    m.apply_translation(centre)
    return m


def _rigid(mesh: trimesh.Trimesh, R: np.ndarray, t: np.ndarray) -> trimesh.Trimesh:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    out = mesh.copy()
    out.apply_transform(T)
    return out


def _brute_depth(va: np.ndarray, vb: np.ndarray) -> float:
    """Naive penetration depth: min over all face normals (both signs) and all edge-pair cross products."""
    A = trimesh.Trimesh(va).convex_hull
    B = trimesh.Trimesh(vb).convex_hull
    ea = A.vertices[A.edges_unique[:, 1]] - A.vertices[A.edges_unique[:, 0]]
    eb = B.vertices[B.edges_unique[:, 1]] - B.vertices[B.edges_unique[:, 0]]
    cr = np.cross(ea[:, None, :], eb[None, :, :]).reshape(-1, 3)
    norm = np.linalg.norm(cr, axis=1)
    cr = cr[norm > 1e-12] / norm[norm > 1e-12, None]
    dirs = np.vstack([A.face_normals, -A.face_normals, B.face_normals, -B.face_normals, cr, -cr])
    g = (A.vertices @ dirs.T).max(axis=0) - (B.vertices @ dirs.T).min(axis=0)
    return max(0.0, float(g.min()))


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("d", [1e-4, 0.01, 0.05])
def test_two_boxes_with_known_overlap(axis: int, d: float) -> None:
    ea = np.array([0.3, 0.2, 0.25])
    eb = np.array([0.22, 0.35, 0.28])
    centre = np.zeros(3)
    centre[axis] = (ea[axis] + eb[axis]) / 2 - d  # overlap d along `axis`, smaller than the other overlaps
    a, b = _box(ea), _box(eb, centre)
    assert penetration_depth_m(a, b) == pytest.approx(d, rel=1e-9)
    # Rigid motions of the pair (e.g. another camera frame) do not change it.
    R = Rotation.from_rotvec([0.4, -1.1, 0.7]).as_matrix()
    t = np.array([0.1, -0.2, 0.9])
    assert penetration_depth_m(_rigid(a, R, t), _rigid(b, R, t)) == pytest.approx(d, rel=1e-9)
    phi = pairwise_penetration([a, b])
    expected = d / min(np.linalg.norm(ea), np.linalg.norm(eb))  # smaller bounding-box (space) diagonal
    assert phi[0, 1] == pytest.approx(expected, rel=1e-9)
    assert phi[1, 0] == phi[0, 1] and phi[0, 0] == 0.0 and phi[1, 1] == 0.0


def test_separated_and_touching_boxes_give_zero() -> None:
    a = _box((0.2, 0.2, 0.2))
    assert penetration_depth_m(a, _box((0.2, 0.2, 0.2), (0.25, 0.0, 0.0))) == 0.0
    assert penetration_depth_m(a, _box((0.1, 0.1, 0.1), (0.3, 0.3, 0.3))) == 0.0
    # Touching face to face (a settled stack) and edge to edge.
    assert penetration_depth_m(a, _box((0.2, 0.2, 0.2), (0.0, 0.0, 0.2))) < 1e-12
    assert penetration_depth_m(a, _box((0.2, 0.2, 0.2), (0.2, 0.2, 0.0))) < 1e-12


def test_pen_rate_three_boxes_one_overlapping_pair() -> None:
    a = _box((0.2, 0.2, 0.2))
    b = _box((0.2, 0.2, 0.2), (0.15, 0.0, 0.0))  # 5 cm into a: phi = 0.05 / 0.346 > 0.02
    c = _box((0.2, 0.2, 0.2), (0.0, 0.5, 0.0))
    assert pen_rate([a, b, c]) == pytest.approx(1.0 / 3.0)
    assert pen_rate([a, b, c], threshold=0.2) == 0.0
    # A settled scene (resting contact only) scores 0.
    assert pen_rate([a, _box((0.2, 0.2, 0.2), (0.0, 0.0, 0.2)), c]) == 0.0
    assert DEFAULT_PEN_THRESHOLD == 0.02


def test_none_entries_are_skipped() -> None:
    a = _box((0.2, 0.2, 0.2))
    b = _box((0.2, 0.2, 0.2), (0.15, 0.0, 0.0))
    phi = pairwise_penetration([a, None, b])
    assert np.all(np.isnan(phi[1])) and np.all(np.isnan(phi[:, 1]))
    assert phi[0, 2] == pytest.approx(0.05 / np.linalg.norm([0.2, 0.2, 0.2]))
    assert pen_rate([a, None, b]) == pen_rate([a, b]) == 1.0
    assert np.isnan(pen_rate([a, None]))
    assert np.isnan(pen_rate([]))


@pytest.mark.parametrize("r1, r2, c", [(0.05, 0.08, 0.11), (0.1, 0.1, 0.15), (0.06, 0.03, 0.085)])
def test_spheres_depth_is_r1_plus_r2_minus_c(r1: float, r2: float, c: float) -> None:
    s1 = trimesh.creation.icosphere(subdivisions=3, radius=r1)
    s2 = trimesh.creation.icosphere(subdivisions=3, radius=r2)
    direction = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    s2.apply_translation(c * direction)
    depth = penetration_depth_m(s1, s2)
    # The polytopes lie between their inscribed and circumscribed balls, and depth is monotone under
    # inclusion, so it lies between the two balls' depths (the tessellation tolerance).
    r1_in = float(np.min(np.einsum("ij,ij->i", s1.face_normals, s1.triangles[:, 0])))
    r2_in = float(np.min(np.einsum("ij,ij->i", s2.face_normals, s2.triangles[:, 0] - c * direction)))
    assert r1_in + r2_in - c - 1e-12 <= depth <= r1 + r2 - c + 1e-12
    assert depth == pytest.approx(r1 + r2 - c, abs=(r1 - r1_in) + (r2 - r2_in))


def test_matches_brute_force_on_random_hulls() -> None:
    rng = np.random.default_rng(7)
    n_colliding = 0
    for k in range(150):
        na, nb = rng.integers(5, 25, size=2)
        va = Rotation.random(random_state=k).apply(rng.normal(size=(na, 3)) * rng.uniform(0.02, 0.2, 3))
        shift = rng.normal(size=3) * rng.uniform(0.05, 0.3)
        vb = rng.normal(size=(nb, 3)) * rng.uniform(0.02, 0.2, 3) + shift
        expected = _brute_depth(va, vb)
        n_colliding += expected > 0
        assert penetration_depth_m(va, vb) == pytest.approx(expected, abs=1e-12)
    assert 30 < n_colliding < 140  # both regimes are exercised


@pytest.mark.parametrize("offset", [0.16, 0.12, 0.06, 0.0])
def test_matches_brute_force_on_round_hulls_with_many_vertices(offset: float) -> None:
    # ~80 hull vertices each: arcs cross several Gauss-map cells, so the cell walk takes several steps.
    rng = np.random.default_rng(9)
    pts = rng.normal(size=(2, 80, 3))
    pts /= np.linalg.norm(pts, axis=2, keepdims=True)
    va = pts[0] * [0.09, 0.07, 0.05]
    vb = Rotation.from_rotvec([0.2, 0.5, -0.3]).apply(pts[1] * [0.08, 0.06, 0.05]) + [offset, 0.02, -0.01]
    assert penetration_depth_m(va, vb) == pytest.approx(_brute_depth(va, vb), abs=1e-12)


def test_edge_to_edge_tetrahedra() -> None:
    # A's top edge runs along x at z = 0, B's bottom edge along y at z = gap: no face of either separates
    # them, only the edge-edge axis z does. Rotated so that z is none of the fixed pruning directions.
    R = Rotation.from_rotvec([0.3, -0.7, 0.4]).as_matrix()
    va = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, -1.0], [0.0, 1.0, -1.0]]) @ R.T
    for gap in [0.05, 1e-6, -1e-3, -0.05]:
        vb = np.array([[0.0, -1.0, gap], [0.0, 1.0, gap], [-1.0, 0.0, gap + 1], [1.0, 0.0, gap + 1]]) @ R.T
        assert penetration_depth_m(va, vb) == pytest.approx(max(0.0, -gap), abs=1e-12)
        assert penetration_depth_m(va, vb) == pytest.approx(_brute_depth(va, vb), abs=1e-12)


def test_disjoint_hulls_that_no_face_axis_separates() -> None:
    # Found by a random search: disjoint, yet neither the pruning directions nor any face normal nor the
    # edge pairs near the contact separate them; only the exact overlap test reports 0.
    va = np.array(
        [[-0.168537, -0.064314, -0.125863], [0.078219, -0.228331, -0.019865],
         [-0.091801, 0.011936, -0.013723], [-0.106373, 0.12615, -0.056509],
         [-0.046794, 0.06249, -0.014015], [-0.160437, 0.326037, 0.007681],
         [0.197954, -0.107356, 0.101771], [0.207354, -0.04391, 0.075712],
         [0.082203, -0.115673, 0.006704]]
    )
    vb = np.array(
        [[-0.190075, 0.124001, 0.050406], [-0.135977, 0.224314, 0.552293],
         [0.013583, 0.07476, 0.495535], [-0.180484, 0.040585, 0.380727],
         [-0.240715, 0.123607, 0.425214], [-0.258128, 0.113362, 0.540804],
         [-0.363462, 0.156274, 0.330581], [-0.075903, 0.138583, 0.408632]]
    )
    assert _brute_depth(va, vb) == 0.0
    assert penetration_depth_m(va, vb) == 0.0


def test_transformed_hull_equals_hull_of_transformed_mesh() -> None:
    rng = np.random.default_rng(8)
    canon = trimesh.creation.icosphere(subdivisions=1, radius=0.5)
    canon.apply_scale([1.0, 0.6, 0.3])
    other = _box((0.2, 0.3, 0.2), (0.25, 0.05, 0.0))
    R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    t, s = np.array([0.05, 0.0, 0.02]), 0.4
    moved = canon.copy()
    moved.apply_transform(np.diag([s, s, s, 1.0]))
    moved = _rigid(moved, R, t)
    hull = convex_hull3(canon).transformed(R, t, s)
    assert hull.diameter_m == pytest.approx(convex_hull3(moved).diameter_m)
    d = penetration_depth_m(moved, other)
    assert d > 0
    assert penetration_depth_m(hull, other) == pytest.approx(d, abs=1e-12)
    np.testing.assert_allclose(pairwise_penetration([hull, other]), pairwise_penetration([moved, other]))


def test_chained_transformed_hull_takes_tables_and_diameter_from_its_source() -> None:
    """A placed hull builds its edge tables and diameter lazily from the hull it came from; placing a placed
    hull again (two scales, two rotations) must still give the qhull hull's diameter and penetration depth."""
    rng = np.random.default_rng(9)
    canon = trimesh.creation.icosphere(subdivisions=1, radius=0.5)
    canon.apply_scale([1.0, 0.6, 0.3])
    other = _box((0.2, 0.3, 0.2), (0.2, 0.05, 0.0))
    (R1, R2), (t1, t2), (s1, s2) = Rotation.random(2, random_state=3).as_matrix(), rng.normal(size=(2, 3)) * 0.02, (0.8, 0.5)
    moved = canon.copy()
    moved.apply_transform(np.diag([s1 * s2] * 3 + [1.0]))
    moved = _rigid(moved, R2 @ R1, s2 * R2 @ t1 + t2)
    ref = convex_hull3(moved)
    hull = convex_hull3(canon).transformed(R1, t1, s1).transformed(R2, t2, s2)
    assert hull.diameter_m == pytest.approx(ref.diameter_m, rel=1e-12)
    d = penetration_depth_m(ref, other)
    assert d > 0
    assert penetration_depth_m(hull, other) == pytest.approx(d, abs=1e-12)


def test_invalid_input_raises() -> None:
    with pytest.raises(ValueError):
        convex_hull3(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        convex_hull3(np.full((5, 3), np.nan))
    with pytest.raises(ValueError):
        pen_rate([_box((1, 1, 1))] * 2, threshold=-1.0)


def test_fcl_depth_is_an_upper_bound_of_the_exact_depth_and_pen_rate_matches_the_exact_phi():
    """pen_rate trusts FCL's depth as an upper bound to skip exact computations: check that invariant on
    random overlapping hull pairs, and that pen_rate equals the rate computed from the exact phi matrix."""
    from rotenv.metrics.physics import convex_hull3, fcl_contact_depth_m, hull_penetration_depth_m, pairwise_penetration, pen_rate
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(5)
    n_checked = 0
    for _ in range(60):
        a = rng.normal(size=(30, 3)) * rng.uniform(0.5, 1.5, 3)
        b = rng.normal(size=(30, 3)) * rng.uniform(0.5, 1.5, 3) @ Rotation.random(random_state=rng.integers(1e9)).as_matrix().T
        b += rng.normal(scale=1.0, size=3)
        A, B = convex_hull3(a), convex_hull3(b)
        exact = hull_penetration_depth_m(A, B)
        if exact > 0:
            assert fcl_contact_depth_m(A, B) >= exact - 1e-9
            n_checked += 1
    assert n_checked > 20
    for seed in range(10):
        r = np.random.default_rng(seed)
        meshes = [trimesh.creation.box(extents=r.uniform(0.5, 1.0, 3)).apply_translation(r.uniform(-0.8, 0.8, 3))
                  for _ in range(5)]
        for thr in (0.0, 0.02, 0.1, 0.3):
            phi = pairwise_penetration(meshes)
            iu = np.triu_indices(5, 1)
            assert pen_rate(meshes, thr) == pytest.approx(np.mean(phi[iu] > thr))
