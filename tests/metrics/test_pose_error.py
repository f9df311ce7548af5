"""rotenv.metrics.pose_error: BOP's pose errors against independent computations (closed forms on boxes, a
brute-force minimum over a dense set of symmetry rotations, explicit loops) and BOP 2019's recalls by hand."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rotenv.metrics import pose_error as pe

# a box with half extents (mm), its 8 corners
HALF = np.array([40.0, 25.0, 60.0])
BOX = np.array(list(itertools.product(*[(-h, h) for h in HALF])))
DIAM = 2 * float(np.linalg.norm(HALF))
NO_SYM = {"diameter": DIAM}
Z2 = {"diameter": DIAM, "symmetries_discrete": [[-1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}
AXIAL_Z = {"diameter": DIAM, "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _naive_mssd(R_e, t_e, R_g, t_g, pts, sym_list):
    """Loops as in the BOP definition: for each symmetry, the largest point distance; the least of those."""
    best = math.inf
    for R_s, t_s in sym_list:
        worst = 0.0
        for p in pts:
            a = R_e @ p + t_e
            b = R_g @ (R_s @ p + t_s) + t_g
            worst = max(worst, math.dist(a, b))
        best = min(best, worst)
    return best


def test_symmetry_transformations_follow_bop():
    R, t = pe.symmetry_transformations(NO_SYM)
    assert R.shape == (1, 3, 3) and np.allclose(R[0], np.eye(3)) and np.allclose(t, 0)
    R, t = pe.symmetry_transformations(Z2)
    assert R.shape == (2, 3, 3) and np.allclose(R[1], _rz(np.pi)) and np.allclose(t, 0)
    R, t = pe.symmetry_transformations(AXIAL_Z, 0.01)
    n = math.ceil(math.pi / 0.01)  # 315 steps of 2 pi / 315
    assert len(R) == n
    angles = np.sort(np.mod(np.arctan2(R[:, 1, 0], R[:, 0, 0]), 2 * np.pi))
    np.testing.assert_allclose(angles, 2 * np.pi * np.arange(n) / n, atol=1e-12)
    np.testing.assert_allclose(R[:, 2, 2], 1.0, atol=1e-12)
    # an axis through an offset: the offset point stays put, every transform is rigid
    off = {"symmetries_continuous": [{"axis": [0, 1, 1], "offset": [10, -5, 3]}],
           "symmetries_discrete": [[1, 0, 0, 7, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]]}
    R, t = pe.symmetry_transformations(off, 0.1)
    assert len(R) == 2 * math.ceil(math.pi / 0.1)
    np.testing.assert_allclose(np.einsum("sij,sik->sjk", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(R[0] @ [10, -5, 3] + t[0], [10, -5, 3], atol=1e-12)  # a continuous step alone
    # the combination is continuous after discrete: R_c R_d, R_c t_d + t_c
    R_c = pe.axis_angle_matrix([0, 1, 1], 2 * np.pi / math.ceil(math.pi / 0.1))
    R_d, t_d = np.diag([1.0, -1.0, -1.0]), np.array([7.0, 0.0, 0.0])
    o = np.array([10.0, -5, 3])
    k = math.ceil(math.pi / 0.1) + 1
    np.testing.assert_allclose(R[k], R_c @ R_d, atol=1e-12)
    np.testing.assert_allclose(t[k], R_c @ t_d + o - R_c @ o, atol=1e-12)


def test_re_te_and_a_pure_translation():
    rng = np.random.default_rng(0)
    for _ in range(20):
        R = _random_rotation(rng)
        t_g = rng.uniform(-100, 100, 3) + [0, 0, 800]
        d = rng.normal(size=3) * 30
        for info in (NO_SYM, Z2, AXIAL_Z):
            syms = pe.symmetry_transformations(info)
            assert pe.mssd(R, t_g + d, R, t_g, BOX, syms) == pytest.approx(np.linalg.norm(d), rel=1e-12)
        assert pe.te(t_g + d, t_g) == pytest.approx(np.linalg.norm(d), rel=1e-12)
        assert pe.add(R, t_g + d, R, t_g, BOX) == pytest.approx(np.linalg.norm(d), rel=1e-12)
        assert pe.adi(R, t_g + d, R, t_g, BOX) <= np.linalg.norm(d) + 1e-9
        assert pe.re_deg(R, R) == pytest.approx(0.0, abs=1e-5)  # acos near 1: sqrt(rounding), BOP's formula
        a = rng.uniform(0, np.pi)
        axis = rng.normal(size=3)
        assert pe.re_deg(pe.axis_angle_matrix(axis, a) @ R, R) == pytest.approx(np.degrees(a), abs=1e-6)


def test_box_rotated_about_its_axis_has_the_closed_form_displacement():
    # a rotation by a about z moves every corner by 2 sin(a/2) * sqrt(hx^2 + hy^2) (all corners equally far
    # from the axis): MSSD = ADD = that; with the half-turn symmetry the nearer of a and pi - a counts
    r = float(np.hypot(HALF[0], HALF[1]))
    R_g, t_g = _random_rotation(np.random.default_rng(1)), np.array([10.0, -20.0, 700.0])
    for a in np.radians([0.0, 5.0, 30.0, 90.0, 150.0, 179.0, 180.0]):
        R_e = R_g @ _rz(a)
        moved = 2 * math.sin(a / 2) * r
        assert pe.mssd(R_e, t_g, R_g, t_g, BOX, pe.symmetry_transformations(NO_SYM)) == pytest.approx(moved, abs=1e-9)
        assert pe.add(R_e, t_g, R_g, t_g, BOX) == pytest.approx(moved, abs=1e-9)
        with_sym = min(moved, 2 * math.sin((math.pi - a) / 2) * r)
        assert pe.mssd(R_e, t_g, R_g, t_g, BOX, pe.symmetry_transformations(Z2)) == pytest.approx(with_sym, abs=1e-9)
    # the half turn itself: a symmetric box is exactly where it was
    R_e = R_g @ _rz(np.pi)
    assert pe.mssd(R_e, t_g, R_g, t_g, BOX, pe.symmetry_transformations(Z2)) == pytest.approx(0.0, abs=1e-9)
    assert pe.mspd(R_e, t_g, R_g, t_g, K, BOX, pe.symmetry_transformations(Z2)) == pytest.approx(0.0, abs=1e-9)
    assert pe.re_deg(R_e, R_g) == pytest.approx(180.0, abs=1e-5)  # re does not see symmetry
    assert pe.adi(R_e, t_g, R_g, t_g, BOX) == pytest.approx(0.0, abs=1e-9)  # ADD-S sees the same corners


def test_mspd_of_a_sideways_shift_is_f_dx_over_z():
    # a shift parallel to the image plane moves every point's projection by f dx / z (z the same for all)
    R = np.eye(3)
    t_g = np.array([0.0, 0.0, 900.0])
    for dx in (1.0, 7.5, 40.0):
        e = pe.mspd(R, t_g + [dx, 0, 0], R, t_g, K, np.zeros((1, 3)), pe.symmetry_transformations(NO_SYM))
        assert e == pytest.approx(600.0 * dx / 900.0, rel=1e-12)
    # a flat square at one depth: the same, whatever its points
    sq = np.array([[x, y, 0.0] for x in (-30, 30) for y in (-30, 30)])
    e = pe.mspd(R, t_g + [0, 12.0, 0], R, t_g, K, sq, pe.symmetry_transformations(Z2))
    assert e == pytest.approx(600.0 * 12.0 / 900.0, rel=1e-12)


def test_mssd_and_mspd_equal_the_naive_loops_over_the_same_symmetries():
    # 150 points: more than the hull's vertices, so the branch and bound over the hull is what is compared
    rng = np.random.default_rng(2)
    pts = rng.uniform(-50, 50, (150, 3))
    info = {"symmetries_discrete": Z2["symmetries_discrete"],
            "symmetries_continuous": [{"axis": [0.2, 0.1, 1.0], "offset": [3.0, -2.0, 1.0]}]}
    R_s, t_s = pe.symmetry_transformations(info, 0.2)
    sym_list = list(zip(R_s, t_s))
    worst = 0.0
    for _ in range(5):
        R_g, R_e = _random_rotation(rng), _random_rotation(rng)
        t_g, t_e = rng.uniform(-50, 50, 3) + [0, 0, 800], rng.uniform(-50, 50, 3) + [0, 0, 800]
        want = _naive_mssd(R_e, t_e, R_g, t_g, pts, sym_list)
        worst = max(worst, abs(pe.mssd(R_e, t_e, R_g, t_g, pts, (R_s, t_s)) - want))
        proj = lambda x: (K @ x)[:2] / (K @ x)[2]  # noqa: E731
        naive_px = min(max(math.dist(proj(R_e @ p + t_e), proj(R_g @ (Rs @ p + ts) + t_g)) for p in pts)
                       for Rs, ts in sym_list)
        assert pe.mspd(R_e, t_e, R_g, t_g, K, pts, (R_s, t_s)) == pytest.approx(naive_px, rel=1e-9)
    assert worst < 1e-9


def test_continuous_symmetry_is_within_the_discretisation_of_a_dense_brute_force_minimum():
    # a solid of revolution about z (points on circles), estimate = truth rotated about the model axis by any
    # angle plus a small error: BOP's 315-step set finds a minimum within the step's travel of the minimum
    # over 20000 angles; the travel of the farthest point per step is <= max_sym_disc_step * diameter
    rng = np.random.default_rng(3)
    ang = rng.uniform(0, 2 * np.pi, 200)
    rad, z = rng.uniform(5, 40, 200), rng.uniform(-30, 30, 200)
    pts = np.c_[rad * np.cos(ang), rad * np.sin(ang), z]
    diam = float(np.max(np.linalg.norm(pts[:, None] - pts[None], axis=2)))
    syms = pe.symmetry_transformations(AXIAL_Z, 0.01)
    dense = np.linspace(0, 2 * np.pi, 20000, endpoint=False)
    worst = 0.0
    for _ in range(4):
        R_g, t_g = _random_rotation(rng), rng.uniform(-50, 50, 3) + [0, 0, 800]
        R_e = R_g @ _rz(rng.uniform(0, 2 * np.pi)) @ pe.axis_angle_matrix(rng.normal(size=3), 0.02)
        t_e = t_g + rng.normal(size=3)
        x_e = pts @ R_e.T + t_e
        brute = min(np.linalg.norm(x_e - (pts @ (R_g @ _rz(a)).T + t_g), axis=1).max() for a in dense)
        got = pe.mssd(R_e, t_e, R_g, t_g, pts, syms)
        assert got >= brute - 1e-9
        worst = max(worst, got - brute)
    assert worst <= 0.01 * diam / 2  # half a step at most (measured 0.16 mm of a 0.45 mm bound)


def test_float32_rounded_inputs_give_the_same_errors():
    # a BOP round trip may store R, t and the model as float32: measured max change over 50 random poses of
    # the box (mm, at 800 mm): 4.2e-5 mm MSSD, 1.8e-5 mm ADD, 7.9e-6 px MSPD, 8.3e-6 deg re (re near 0 is
    # sqrt-sensitive: tested from 3 deg on); tolerances about 3x
    rng = np.random.default_rng(4)
    syms = pe.symmetry_transformations(Z2)
    d_mssd = d_mspd = d_re = d_add = 0.0
    for _ in range(50):
        R_g, t_g = _random_rotation(rng), rng.uniform(-100, 100, 3) + [0, 0, 800]
        R_e = R_g @ pe.axis_angle_matrix(rng.normal(size=3), rng.uniform(0.05, 1.0))
        t_e = t_g + rng.normal(size=3) * 10
        args64 = (R_e, t_e, R_g, t_g)
        args32 = tuple(np.asarray(a, np.float32).astype(np.float64) for a in args64)
        box32 = BOX.astype(np.float32).astype(np.float64)
        d_mssd = max(d_mssd, abs(pe.mssd(*args64, BOX, syms) - pe.mssd(*args32, box32, syms)))
        d_mspd = max(d_mspd, abs(pe.mspd(*args64, K, BOX, syms) - pe.mspd(*args32, K, box32, syms)))
        d_add = max(d_add, abs(pe.add(*args64, BOX) - pe.add(*args32, box32)))
        d_re = max(d_re, abs(pe.re_deg(R_e, R_g) - pe.re_deg(args32[0], args32[2])))
    assert d_mssd < 1.5e-4 and d_add < 1e-4 and d_mspd < 3e-5 and d_re < 3e-5, (d_mssd, d_mspd, d_add, d_re)


def test_vsd_closed_forms():
    h, w = 40, 50
    K1 = np.array([[1e6, 0, w / 2], [0, 1e6, h / 2], [0, 0, 1.0]])  # a far-off focal length: distance = depth
    gt = np.zeros((h, w))
    gt[10:30, 10:30] = 500.0
    test = np.where(gt > 0, gt, 900.0)  # the object in front of a wall, nothing occludes it
    taus = pe.VSD_TAUS
    np.testing.assert_allclose(pe.vsd(gt, gt, test, K1, 15.0, taus, 100.0), 0.0)
    # the estimate 20 mm behind: all pixels matched, each 0.2 diameters off -> wrong for tau <= 0.2
    est = np.where(gt > 0, gt + 20.0, 0.0)
    e = pe.vsd(est, gt, test, K1, 15.0, taus, 100.0)
    np.testing.assert_allclose(e, (taus <= 0.2 + 1e-12).astype(float), atol=1e-6)
    # an estimate beside the truth (no overlap): every pixel of the union is unmatched
    est = np.roll(gt, 25, axis=1)
    np.testing.assert_allclose(pe.vsd(est, gt, np.where(gt + est > 0, gt + est, 900.0), K1, 15.0, taus, 100.0), 1.0)
    # half the truth occluded by a nearer wall: the occluded half is not visible, so it does not count
    occ = test.copy()
    occ[:, :20] = 300.0
    np.testing.assert_allclose(pe.vsd(gt, gt, occ, K1, 15.0, taus, 100.0), 0.0)
    # nothing rendered at all
    np.testing.assert_allclose(pe.vsd(np.zeros_like(gt), np.zeros_like(gt), test, K1, 15.0, taus), 1.0)
    # the distance image: depth * |(x, y, 1)| with pixel centres at integer coordinates
    d = pe.distance_image(np.full((3, 3), 10.0), np.array([[1.0, 0, 1], [0, 1.0, 1], [0, 0, 1]]))
    assert d[1, 1] == pytest.approx(10.0) and d[0, 0] == pytest.approx(10.0 * math.sqrt(3))


def test_bop19_recalls_by_hand():
    # 4 targets, diameters 100 and 200 mm; MSSD 4, 12, 30 mm and one missing
    r = pe.mssd_recalls([4.0, 12.0, 30.0, np.nan], [100.0, 100.0, 200.0, 100.0])
    # thresholds 5, 10, ..., 50 mm (d=100) and 10..100 (d=200): correct strictly below
    want = []
    for th in pe.MSSD_THRESHOLDS:
        want.append((int(4.0 < th * 100) + int(12.0 < th * 100) + int(30.0 < th * 200) + 0) / 4)
    np.testing.assert_allclose(r, want)
    assert r[0] == 0.25 and r[-1] == 0.75
    assert pe.average_recall(r) == pytest.approx(np.mean(want))
    # strictness: an error equal to the threshold is not correct
    assert pe.recalls(np.array([5.0]), np.array([5.0]))[0] == 0.0
    # MSPD: thresholds scale with the image width (1280 px: 10..100 px)
    np.testing.assert_allclose(pe.mspd_recalls([9.0], 1280), [1] * 10)
    np.testing.assert_allclose(pe.mspd_recalls([9.0], 640), [0] + [1] * 9)
    np.testing.assert_allclose(pe.mspd_recalls([9.0], 320), [0, 0, 0, 1, 1, 1, 1, 1, 1, 1])
    # VSD: one recall per (tau, threshold): 100 of them
    v = pe.vsd_recalls(np.zeros((3, 10)))
    assert v.shape == (100,) and np.all(v == 1.0)
    assert pe.ar_bop19(None, 0.5, 0.7) is None
    assert pe.ar_bop19(0.3, 0.5, 0.7) == pytest.approx(0.5)
    assert np.isnan(pe.average_recall(pe.mssd_recalls([], [])))
    np.testing.assert_allclose(pe.MSSD_THRESHOLDS, [0.05 * k for k in range(1, 11)])
    np.testing.assert_allclose(pe.MSPD_THRESHOLDS_PX, [5.0 * k for k in range(1, 11)])


def test_the_hull_bound_search_equals_the_full_minimum_on_a_dense_model():
    # MSSD and MSPD search the symmetries bounded by the hull's vertices; here against all points and all
    # 315 symmetries, on a solid of revolution with points inside and on its surface
    rng = np.random.default_rng(5)
    ang, rad, z = rng.uniform(0, 2 * np.pi, 3000), 40 * np.sqrt(rng.uniform(0, 1, 3000)), rng.uniform(-30, 30, 3000)
    pts = np.c_[rad * np.cos(ang), rad * np.sin(ang), z]
    R_s, t_s = pe.symmetry_transformations(AXIAL_Z, 0.01)
    for _ in range(6):
        R_g, t_g = _random_rotation(rng), rng.uniform(-80, 80, 3) + [0, 0, 600]
        R_e = R_g @ _rz(rng.uniform(0, 2 * np.pi)) @ pe.axis_angle_matrix(rng.normal(size=3), rng.uniform(0, 0.3))
        t_e = t_g + rng.normal(size=3) * 5
        x_e = pts @ R_e.T + t_e
        x_g = np.einsum("sij,nj->sni", R_g @ R_s, pts) + (t_s @ R_g.T + t_g)[:, None, :]
        full = np.linalg.norm(x_g - x_e[None], axis=2).max(axis=1).min()
        assert pe.mssd(R_e, t_e, R_g, t_g, pts, (R_s, t_s)) == pytest.approx(full, rel=1e-12)
        p_e = x_e @ K.T
        p_g = x_g @ K.T
        full_px = np.linalg.norm(p_g[..., :2] / p_g[..., 2:] - (p_e[:, :2] / p_e[:, 2:])[None], axis=2).max(axis=1).min()
        assert pe.mspd(R_e, t_e, R_g, t_g, K, pts, (R_s, t_s)) == pytest.approx(full_px, rel=1e-12)
