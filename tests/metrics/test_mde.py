"""MDE-side metrics (rotenv.metrics.mde) against analytic cases (docs/metrics.md), and their values in the env
on true and on sensor depth."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import asymmetric_cloud, unit
from rotenv import so3
from rotenv.metrics.mde import (
    Sim3,
    abs_rel,
    normal_angle_error_deg,
    normals_from_point_map,
    sc_niod,
    sim3_align,
)


def _random_sim3(rng: np.random.Generator, max_deg: float = 20.0) -> Sim3:
    w = unit(rng.normal(size=3)) * np.radians(rng.uniform(0.3, 1.0) * max_deg)
    return Sim3(so3.exp(w), rng.normal(scale=0.05, size=3), float(rng.uniform(0.8, 1.25)))


OBJ_CENTRE = np.array([0.1, -0.05, 1.2])  # the object sits 1.2 m in front of the camera
#: Measured errors of the exact cases below: Sim(3) alignment rotation <= 6.6e-14 deg, scale and translation
#: <= 4e-15; SC-nIoD of a similar copy <= 4e-15; plane normals <= 3.1e-13 deg; normal-angle error <= 3.9e-14
#: deg; Rot_can <= 3.2e-14 deg (exact correspondences). Tolerances leave ~100x (ICP-based ~1000x) for other
#: machines' rounding; angles are atan2-based (rotenv.so3), accurate near 0.
EXACT = 1e-12
EXACT_DEG = 1e-11


def _angles_deg(N: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Angles (degrees) between rows of N and n, by atan2 (no arccos rounding near 0)."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(N, n), axis=-1), N @ n))


def test_sim3_helpers_roundtrip() -> None:
    rng = np.random.default_rng(0)
    T = _random_sim3(rng)
    x = rng.normal(size=(10, 3))
    np.testing.assert_allclose(T.inverse().apply(T.apply(x)), x, atol=1e-12)
    U = Sim3.from_matrix(T.matrix)
    np.testing.assert_allclose(U.R, T.R, atol=1e-12)
    np.testing.assert_allclose(U.t, T.t, atol=1e-12)
    assert U.s == pytest.approx(T.s, rel=1e-12)
    np.testing.assert_allclose(T.apply(x), np.array([T.s * T.R @ p + T.t for p in x]), atol=1e-12)


def test_sim3_align_recovers_known_similarity() -> None:
    rng = np.random.default_rng(1)
    P = asymmetric_cloud() + OBJ_CENTRE
    for _ in range(3):
        T = _random_sim3(rng)
        Q = T.apply(P)
        A = sim3_align(Q, P)  # A(Q) ~ P, so A = T^-1
        inv = T.inverse()
        assert so3.angle_deg(A.R.T @ inv.R) < EXACT_DEG
        assert A.s == pytest.approx(inv.s, rel=EXACT)
        np.testing.assert_allclose(A.t, inv.t, rtol=0, atol=EXACT)
        np.testing.assert_allclose(A.apply(Q), P, rtol=0, atol=EXACT)


def test_sc_niod_zero_for_a_similar_copy() -> None:
    rng = np.random.default_rng(2)
    P = asymmetric_cloud() + OBJ_CENTRE
    for _ in range(4):
        T = _random_sim3(rng)
        value, A = sc_niod(P, T.apply(P))
        assert 0.0 <= value < EXACT
        assert A.s == pytest.approx(1.0 / T.s, rel=EXACT)


def test_sc_niod_grows_with_anisotropic_stretch() -> None:
    rng = np.random.default_rng(3)
    P = asymmetric_cloud() + OBJ_CENTRE
    c = P.mean(axis=0)
    T = _random_sim3(rng)
    values = []
    for k in (0.0, 0.05, 0.1, 0.2):
        stretched = c + (P - c) * np.array([1.0 + k, 1.0, 1.0])
        values.append(sc_niod(P, T.apply(stretched))[0])
    assert values[0] < EXACT
    assert all(b > a for a, b in zip(values, values[1:])), values
    assert values[1] > 2e-3


def test_sc_niod_subsampling_and_validation() -> None:
    P = asymmetric_cloud() + OBJ_CENTRE
    value, _ = sc_niod(P, P, max_points=500)
    assert value < 0.05  # different random subsets of the same surface
    assert sc_niod(P, P, max_points=None)[0] == pytest.approx(0.0, abs=EXACT)
    with pytest.raises(ValueError):
        sc_niod(np.zeros((0, 3)), P)
    with pytest.raises(ValueError):
        sc_niod(np.ones((5, 3)), P)  # zero diagonal
    with pytest.raises(ValueError):
        sc_niod(P, np.full((4, 3), np.nan))


def test_abs_rel_hand_computed() -> None:
    gt = np.array([[1.0, 2.0, 4.0], [0.0, 2.0, np.nan]])
    pred = np.array([[1.5, 2.0, 3.0], [5.0, 0.0, 1.0]])
    # valid in both: (0,0), (0,1), (0,2) -> |0.5|/1, 0/2, 1/4
    assert abs_rel(pred, gt) == pytest.approx((0.5 + 0.0 + 0.25) / 3)
    assert abs_rel(gt, gt) == 0.0
    # median alignment removes a global scale
    assert abs_rel(3.0 * gt, gt, align="median") == pytest.approx(0.0, abs=1e-12)
    assert np.isnan(abs_rel(np.zeros((2, 2)), np.ones((2, 2))))
    with pytest.raises(ValueError):
        abs_rel(np.ones((2, 2)), np.ones((2, 3)))


def _plane_point_map(normal, dist: float, H: int = 24, W: int = 32, f: float = 30.0) -> np.ndarray:
    """Point map (H, W, 3) of the plane ``{x : n . x = -dist}`` (n unit, pointing towards the camera)."""
    n = unit(normal)
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = np.stack([(u - (W - 1) / 2) / f, (v - (H - 1) / 2) / f, np.ones_like(u)], axis=2)
    lam = -dist / (rays @ n)
    return rays * lam[..., None]


def test_normals_of_a_plane_equal_its_normal() -> None:
    n = unit([0.3, -0.2, -1.0])  # towards the camera (n . x < 0 for points in front)
    P = _plane_point_map(n, dist=1.5)
    N = normals_from_point_map(P)
    assert np.all(np.isnan(N[0])) and np.all(np.isnan(N[:, -1]))  # border undefined
    inner = N[1:-1, 1:-1].reshape(-1, 3)
    assert np.all(np.isfinite(inner))
    np.testing.assert_allclose(np.linalg.norm(inner, axis=1), 1.0, atol=1e-12)
    assert _angles_deg(inner, n).max() < EXACT_DEG
    # orientation does not depend on the pixel order: flipping the image keeps the normal
    flipped = normals_from_point_map(P[:, ::-1])[1:-1, 1:-1].reshape(-1, 3)
    assert _angles_deg(flipped, n).max() < EXACT_DEG
    # invalid pixels (z = 0) poison their neighbours, not the rest
    Q = P.copy()
    Q[10, 10] = 0.0
    NQ = normals_from_point_map(Q)
    for v, u in [(10, 10), (9, 10), (11, 10), (10, 9), (10, 11)]:
        assert np.all(np.isnan(NQ[v, u]))
    assert np.all(np.isfinite(NQ[5, 5]))


@pytest.mark.parametrize("angle_deg", [10.0, 30.0])
def test_normal_error_of_two_planes_is_their_angle(angle_deg: float) -> None:
    n1 = unit([0.0, 0.0, -1.0])
    a = np.radians(angle_deg)
    n2 = np.array([np.sin(a), 0.0, -np.cos(a)])
    P1, P2 = _plane_point_map(n1, 2.0), _plane_point_map(n2, 1.0)
    assert normal_angle_error_deg(P2, P1) == pytest.approx(angle_deg, abs=EXACT_DEG)
    assert normal_angle_error_deg(P1, P1) == pytest.approx(0.0, abs=EXACT_DEG)
    # scale-invariant in the prediction; a mask restricts the pixels
    assert normal_angle_error_deg(3.0 * P2, P1) == pytest.approx(angle_deg, abs=EXACT_DEG)
    mask = np.zeros(P1.shape[:2], dtype=bool)
    assert np.isnan(normal_angle_error_deg(P2, P1, mask=mask))
    mask[5:8, 5:8] = True
    assert normal_angle_error_deg(P2, P1, mask=mask) == pytest.approx(angle_deg, abs=EXACT_DEG)


def test_sc_niod_of_identical_clouds_is_exactly_zero_with_subsampling():
    """The reference view compared with itself: the subsampling must not make two identical clouds differ."""
    from rotenv.metrics.mde import sc_niod

    P = np.random.default_rng(3).normal(size=(5000, 3)) * [0.05, 0.03, 0.02]
    value, A = sc_niod(P, P.copy(), max_points=3000, align_points=500)
    assert value < EXACT  # measured 2.3e-17


_MDE_VIEWS = (("roll", -30.0), ("roll", 15.0), ("pitch", 20.0), ("pitch", -10.0), ("yaw", -20.0), ("yaw", 10.0))
_MDE_SEEDS = (0, 1)
_N_OBJ = 4


def _masked_cloud(obs: dict, i: int) -> np.ndarray:
    """Object i's depth pixels back-projected (camera frame, metres), from the observation alone."""
    from rotenv.camera import backproject

    P = backproject(obs["depth"], obs["intrinsics"].astype(np.float64))
    return P[(obs["segmentation"] == i + 1) & (obs["depth"] > 0)].astype(np.float64)


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())


def _alignment_bound(info: dict, i: int, Q: np.ndarray, c: np.ndarray, L: float) -> float:
    """Upper bound, over L, on how far SC-nIoD's alignment A moves a point of Q (the rotated view's cloud in
    the reference frame). info reports T = A^-1, x -> s R x + t, through d = T(c) - c (c = centroid of P_ref,
    |d| = dt_norm L), the angle of R (dr_norm) and s - 1. For x = A(q): |q - x| = |T(x) - x| <= |d| + k |x - c|
    with k = ||s R - I|| <= |s - 1| + s angle(R), and |x - c| <= |q - c| + |q - x|, so
    |q - x| <= (|d| + k max|q - c|) / (1 - k)."""
    s = 1.0 + info["mde_s_minus_1"][i]
    k = abs(s - 1.0) + s * np.radians(info["mde_dr_norm"][i])
    assert k < 1.0
    r = np.linalg.norm(Q - c, axis=1).max()
    return float((info["mde_dt_norm"][i] * L + k * r) / (1.0 - k) / L)


def _mde_sweep(depth: str, seed: int, width: int = 320, height: int = 240, **kw) -> dict:
    from helpers import axis_action, make_env
    from scipy.spatial.transform import Rotation

    env = make_env(reconstructor="oracle", gar=False, depth=depth, num_objects=_N_OBJ, width=width,
                   height=height, **kw)
    floor = np.full((len(_MDE_VIEWS), _N_OBJ), np.nan)
    bound = np.full((len(_MDE_VIEWS), _N_OBJ), np.nan)
    try:
        obs0, _ = env.reset(seed=seed)
        rows = []
        for k, (axis, ang) in enumerate(_MDE_VIEWS):
            obs, _, _, _, info = env.step(axis_action(axis, ang))
            rows.append(info)
            if "mde_dt_norm" not in info:
                continue
            a = np.zeros(3)
            a[("roll", "pitch", "yaw").index(axis)] = ang
            R_a = Rotation.from_euler("ZXY", a, degrees=True).as_matrix().T  # docs/conventions.md
            for i in np.flatnonzero(info["valid"][:_N_OBJ]):
                P, Q = _masked_cloud(obs0, i), _masked_cloud(obs, i) @ R_a  # x_0 = R_a^T x_a
                L = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0)))
                floor[k, i] = _chamfer(P, Q) / L
                bound[k, i] = _alignment_bound(info, i, Q, P.mean(axis=0), L)
    finally:
        env.close()
    sc = np.array([np.where(r["valid"], r["sc_niod"], np.nan)[:_N_OBJ] for r in rows])
    scene = {k: np.array([r[k] for r in rows]) for k in
             ("abs_rel", "abs_rel_ref", "abs_rel_delta", "normal_err_deg", "normal_err_ref_deg",
              "normal_err_delta_deg")}
    return {"sc_niod": sc, "floor": floor, "bound": bound,
            "valid": np.array([r["valid"][:_N_OBJ] for r in rows]), **scene}


@pytest.fixture(scope="module")
def mde_runs():
    # "gt" needs mde_metrics=True (off by default for ground truth); "sensor" relies on its default (on)
    return {(depth, seed): _mde_sweep(depth, seed, **({"mde_metrics": True} if depth == "gt" else {}))
            for depth in ("gt", "sensor") for seed in _MDE_SEEDS}


@pytest.mark.slow
def test_gt_depth_mde_metrics_sit_at_their_floor(mde_runs) -> None:
    sc = np.concatenate([mde_runs[("gt", s)]["sc_niod"].ravel() for s in _MDE_SEEDS])
    valid = np.concatenate([mde_runs[("gt", s)]["valid"].ravel() for s in _MDE_SEEDS])
    assert valid.sum() >= 20  # enough (object, view) pairs for the bound to mean something
    v = sc[valid]
    assert np.isfinite(v).all() and np.isnan(sc[~valid]).all()
    # not exactly 0: the rotated view really samples the surface anew (a reused reference cloud would give 0)
    assert v.min() > 1e-4
    for s in _MDE_SEEDS:
        r = mde_runs[("gt", s)]
        m = r["valid"]
        # every object: the independently computed sampling floor, up to what the alignment can change
        gap = np.abs(r["sc_niod"][m] - r["floor"][m])
        assert np.all(gap <= r["bound"][m] + 1e-12), (gap, r["bound"][m])
        for k in ("abs_rel", "abs_rel_ref", "abs_rel_delta", "normal_err_deg", "normal_err_ref_deg",
                  "normal_err_delta_deg"):
            assert np.all(r[k] == 0.0), (k, r[k])  # the point map is the ground truth, bit for bit


@pytest.mark.slow
def test_gt_sc_niod_floor_is_discretisation(mde_runs) -> None:
    """Half the resolution, twice the pixel spacing on the surface: the floor about doubles (measured 2.1x)."""
    coarse = _mde_sweep("gt", _MDE_SEEDS[0], width=160, height=120, mde_metrics=True)["sc_niod"]
    fine = mde_runs[("gt", _MDE_SEEDS[0])]["sc_niod"]
    m = np.isfinite(coarse) & np.isfinite(fine)
    assert m.sum() >= 8
    ratio = coarse[m] / fine[m]
    assert np.median(ratio) > 1.5, ratio


@pytest.mark.slow
def test_sensor_depth_lifts_the_mde_metrics_clearly_above_the_floor(mde_runs) -> None:
    ratios = []
    for s in _MDE_SEEDS:
        g, n = mde_runs[("gt", s)], mde_runs[("sensor", s)]
        # same seed, same scene: the sensor model does not change which objects are pair-valid
        np.testing.assert_array_equal(g["valid"], n["valid"])
        m = g["valid"]
        ratios.append(n["sc_niod"][m] / g["sc_niod"][m])
        # the noisy clouds' Chamfer distance at the known motion, up to the alignment's effect (as with gt)
        assert np.all(np.abs(n["sc_niod"][m] - n["floor"][m]) <= n["bound"][m] + 1e-12)
        assert np.all(n["abs_rel"] > 1e-3) and np.all(n["abs_rel_ref"] > 1e-3)  # measured >= 1.86e-3
        assert np.all(n["normal_err_deg"] > 10.0)  # measured >= 27 deg (quantised depth, noisy normals)
        # the rotated views' errors differ from the reference view's (deltas are exactly 0 with gt)
        assert np.abs(n["abs_rel_delta"]).max() > 1e-4 and np.abs(n["normal_err_delta_deg"]).max() > 1.0
    r = np.concatenate(ratios)
    assert np.all(r > 1.0), r  # every paired object: measured min 1.18
    assert np.median(r) > 1.2, r  # measured 1.34-1.47


def test_mde_metrics_default_off_for_gt_depth() -> None:
    from helpers import axis_action, make_env

    env = make_env(reconstructor="oracle", gar=False, num_objects=_N_OBJ, width=160, height=120)
    try:
        assert env.mde_metrics is False
        env.reset(seed=0)
        info = env.step(axis_action("yaw", 10.0))[4]
    finally:
        env.close()
    assert "sc_niod" not in info and "abs_rel" not in info
    assert "icp_c_deg" in info


def test_sim3_align_survives_the_scaled_icp_collapse():
    """Two views of one object under the learned depth network (tests/data/sim3_collapse.npz, 500 points each,
    reference-camera frame): plain scaled point-to-point ICP shrinks the source onto the target (scale ~0.15
    where the RMS-radius ratio is ~1.06; with 2000 points it reaches NaN). sim3_align keeps a scale within its
    band and an alignment at least as good as its init."""
    from pathlib import Path

    import open3d as o3d

    from rotenv.metrics.mde import SIM3_MAX_CORR_FRAC, SIM3_MAX_ITER, SIM3_RELATIVE_TOL, SIM3_SCALE_BAND, Sim3, \
        _rms_radius, sim3_align
    from rotenv.metrics.pointcloud import bbox_diagonal, chamfer_distance

    z = np.load(Path(__file__).parents[1] / "data" / "sim3_collapse.npz")
    src, tgt = z["source"].astype(np.float64), z["target"].astype(np.float64)
    s0 = _rms_radius(tgt) / _rms_radius(src)
    init = Sim3(np.eye(3), tgt.mean(axis=0) - s0 * src.mean(axis=0), s0)
    reg = o3d.pipelines.registration
    plain = reg.registration_icp(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt)),
        SIM3_MAX_CORR_FRAC * bbox_diagonal(tgt), init.matrix, reg.TransformationEstimationPointToPoint(with_scaling=True),
        reg.ICPConvergenceCriteria(relative_fitness=SIM3_RELATIVE_TOL, relative_rmse=SIM3_RELATIVE_TOL,
                                   max_iteration=SIM3_MAX_ITER))
    plain_scale = np.cbrt(np.linalg.det(np.asarray(plain.transformation)[:3, :3]))
    assert not plain_scale > s0 / SIM3_SCALE_BAND, "the fixture no longer shows the collapse"
    A = sim3_align(src, tgt)
    assert s0 / SIM3_SCALE_BAND <= A.s <= s0 * SIM3_SCALE_BAND
    assert chamfer_distance(A.apply(src), tgt) <= chamfer_distance(init.apply(src), tgt)
