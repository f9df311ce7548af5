"""MDE-side and canonical metrics against analytic cases (docs/metrics.md)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rotenv.metrics.canonical import rot_can_deg
from rotenv.metrics.mde import (
    Sim3,
    abs_rel,
    normal_angle_error_deg,
    normals_from_point_map,
    sc_niod,
    sim3_align,
)
from rotenv.metrics.pointcloud import sample_surface
from rotenv import so3


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _asymmetric_cloud(n: int = 1500, seed: int = 0) -> np.ndarray:
    """An asymmetric object (a box with an off-centre block on top), centred near the origin, ~0.4 m."""
    body = trimesh.creation.box((0.30, 0.18, 0.10))
    knob = trimesh.creation.box((0.08, 0.06, 0.12))
    knob.apply_translation((0.09, 0.04, 0.11))
    return np.vstack([sample_surface(body, n, seed), sample_surface(knob, n // 3, seed + 1)])


def _random_sim3(rng: np.random.Generator, max_deg: float = 20.0) -> Sim3:
    w = _unit(rng.normal(size=3)) * np.radians(rng.uniform(0.3, 1.0) * max_deg)
    return Sim3(so3.exp(w), rng.normal(scale=0.05, size=3), float(rng.uniform(0.8, 1.25)))


OBJ_CENTRE = np.array([0.1, -0.05, 1.2])  # the object sits 1.2 m in front of the camera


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
    P = _asymmetric_cloud() + OBJ_CENTRE
    for _ in range(3):
        T = _random_sim3(rng)
        Q = T.apply(P)
        A = sim3_align(Q, P)  # A(Q) ~ P, so A = T^-1
        inv = T.inverse()
        assert so3.angle_deg(A.R.T @ inv.R) < 1e-3
        assert A.s == pytest.approx(inv.s, rel=1e-5)
        np.testing.assert_allclose(A.t, inv.t, atol=1e-5)
        np.testing.assert_allclose(A.apply(Q), P, atol=1e-5)


def test_sc_niod_zero_for_a_similar_copy() -> None:
    rng = np.random.default_rng(2)
    P = _asymmetric_cloud() + OBJ_CENTRE
    for _ in range(4):
        T = _random_sim3(rng)
        value, A = sc_niod(P, T.apply(P))
        assert 0.0 <= value < 1e-3
        assert A.s == pytest.approx(1.0 / T.s, rel=1e-4)


def test_sc_niod_grows_with_anisotropic_stretch() -> None:
    rng = np.random.default_rng(3)
    P = _asymmetric_cloud() + OBJ_CENTRE
    c = P.mean(axis=0)
    T = _random_sim3(rng)
    values = []
    for k in (0.0, 0.05, 0.1, 0.2):
        stretched = c + (P - c) * np.array([1.0 + k, 1.0, 1.0])
        values.append(sc_niod(P, T.apply(stretched))[0])
    assert values[0] < 1e-3
    assert all(b > a for a, b in zip(values, values[1:])), values
    assert values[1] > 2e-3


def test_sc_niod_subsampling_and_validation() -> None:
    P = _asymmetric_cloud() + OBJ_CENTRE
    value, _ = sc_niod(P, P, max_points=500)
    assert value < 0.05  # different random subsets of the same surface
    assert sc_niod(P, P, max_points=None)[0] == pytest.approx(0.0, abs=1e-9)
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
    n = _unit(normal)
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = np.stack([(u - (W - 1) / 2) / f, (v - (H - 1) / 2) / f, np.ones_like(u)], axis=2)
    lam = -dist / (rays @ n)
    return rays * lam[..., None]


def test_normals_of_a_plane_equal_its_normal() -> None:
    n = _unit([0.3, -0.2, -1.0])  # towards the camera (n . x < 0 for points in front)
    P = _plane_point_map(n, dist=1.5)
    N = normals_from_point_map(P)
    assert np.all(np.isnan(N[0])) and np.all(np.isnan(N[:, -1]))  # border undefined
    inner = N[1:-1, 1:-1].reshape(-1, 3)
    assert np.all(np.isfinite(inner))
    np.testing.assert_allclose(np.linalg.norm(inner, axis=1), 1.0, atol=1e-12)
    ang = np.degrees(np.arccos(np.clip(inner @ n, -1, 1)))
    assert ang.max() < 0.5
    # orientation does not depend on the pixel order: flipping the image keeps the normal
    flipped = normals_from_point_map(P[:, ::-1])[1:-1, 1:-1].reshape(-1, 3)
    assert np.degrees(np.arccos(np.clip(flipped @ n, -1, 1))).max() < 0.5
    # invalid pixels (z = 0) poison their neighbours, not the rest
    Q = P.copy()
    Q[10, 10] = 0.0
    NQ = normals_from_point_map(Q)
    for v, u in [(10, 10), (9, 10), (11, 10), (10, 9), (10, 11)]:
        assert np.all(np.isnan(NQ[v, u]))
    assert np.all(np.isfinite(NQ[5, 5]))


@pytest.mark.parametrize("angle_deg", [10.0, 30.0])
def test_normal_error_of_two_planes_is_their_angle(angle_deg: float) -> None:
    n1 = _unit([0.0, 0.0, -1.0])
    a = np.radians(angle_deg)
    n2 = np.array([np.sin(a), 0.0, -np.cos(a)])
    P1, P2 = _plane_point_map(n1, 2.0), _plane_point_map(n2, 1.0)
    assert normal_angle_error_deg(P2, P1) == pytest.approx(angle_deg, abs=0.05)
    assert normal_angle_error_deg(P1, P1) == pytest.approx(0.0, abs=1e-5)
    # scale-invariant in the prediction; a mask restricts the pixels
    assert normal_angle_error_deg(3.0 * P2, P1) == pytest.approx(angle_deg, abs=0.05)
    mask = np.zeros(P1.shape[:2], dtype=bool)
    assert np.isnan(normal_angle_error_deg(P2, P1, mask=mask))
    mask[5:8, 5:8] = True
    assert normal_angle_error_deg(P2, P1, mask=mask) == pytest.approx(angle_deg, abs=0.05)


def _canonical_cloud() -> np.ndarray:
    """An asymmetric canonical cloud (largest extent 1, centred at its bounding-box centre)."""
    C = _asymmetric_cloud(1200, seed=5)
    C = C - 0.5 * (C.max(axis=0) + C.min(axis=0))
    return C / np.max(C.max(axis=0) - C.min(axis=0))


def test_rot_can_zero_for_identical_clouds() -> None:
    C = _canonical_cloud()
    assert rot_can_deg(C, C) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("theta_deg", [5.0, 15.0, 25.0])
def test_rot_can_recovers_the_rotation(theta_deg: float) -> None:
    C = _canonical_cloud()
    rng = np.random.default_rng(int(theta_deg))
    R = so3.exp(_unit(rng.normal(size=3)) * np.radians(theta_deg))
    assert rot_can_deg(C, C @ R.T) == pytest.approx(theta_deg, abs=0.05)
    assert rot_can_deg(C @ R.T, C) == pytest.approx(theta_deg, abs=0.05)


def test_sc_niod_of_identical_clouds_is_exactly_zero_with_subsampling():
    """The reference view compared with itself: the subsampling must not make two identical clouds differ."""
    from rotenv.metrics.mde import sc_niod

    P = np.random.default_rng(3).normal(size=(5000, 3)) * [0.05, 0.03, 0.02]
    value, A = sc_niod(P, P.copy(), max_points=3000, align_points=500)
    assert value < 1e-9


# ------------------------------------------------------------------------------------------------------------
# In the env: the ground-truth-depth floor of the MDE-side metrics, and the sensor model above it.
#
# With depth="gt" the point map *is* the rendered ground truth, so the scene metrics (AbsRel, normal-angle
# error, and their rotated-minus-reference deltas) are 0 up to float rounding. SC-nIoD is not 0: the reference
# and the rotated view sample the same surfaces at different points (each view's own pixel grid, one point
# per pixel), and the Chamfer distance of two discrete samplings of one surface is a fraction of the sample
# spacing (~ z / f per pixel), here ~0.5% of the object's diagonal. The Sim(3) alignment runs on a
# 2000-point subsample (SC_NIOD_ALIGN_POINTS), which adds a little where segments are larger. The floor is
# therefore a discretisation effect: it roughly doubles when the resolution is halved (checked below).
# Measured (oracle, 4 objects, the six views below, seeds 0-2, 320x240): SC-nIoD median 0.0043-0.0053, max
# 0.0071, min 0.0026; 160x120: median 0.011; 640x480: median 0.0032 (where the 2000-point alignment
# subsample starts to matter, so it only falls 1.6x). The sensor model (z^2 noise, quantisation, edge
# dropout) raised SC-nIoD on every paired object, by 1.18x at least and 1.34-1.47x in the median.

_MDE_VIEWS = (("roll", -30.0), ("roll", 15.0), ("pitch", 20.0), ("pitch", -10.0), ("yaw", -20.0), ("yaw", 10.0))
_MDE_SEEDS = (0, 1)
_N_OBJ = 4
#: absolute bounds with a stated margin over the measured floor (max 0.0071, median <= 0.0053 at 320x240)
GT_SC_NIOD_MAX = 0.012
GT_SC_NIOD_MEDIAN_MAX = 0.008


def _mde_sweep(depth: str, seed: int, width: int = 320, height: int = 240, **kw) -> dict:
    from helpers import axis_action, make_env

    env = make_env(reconstructor="oracle", gar=False, depth=depth, num_objects=_N_OBJ, width=width,
                   height=height, **kw)
    try:
        env.reset(seed=seed)
        rows = [env.step(axis_action(axis, ang))[4] for axis, ang in _MDE_VIEWS]
    finally:
        env.close()
    sc = np.array([np.where(r["valid"], r["sc_niod"], np.nan)[:_N_OBJ] for r in rows])
    scene = {k: np.array([r[k] for r in rows]) for k in
             ("abs_rel", "abs_rel_ref", "abs_rel_delta", "normal_err_deg", "normal_err_ref_deg",
              "normal_err_delta_deg")}
    return {"sc_niod": sc, "valid": np.array([r["valid"][:_N_OBJ] for r in rows]), **scene}


@pytest.fixture(scope="module")
def mde_runs():
    # "gt" needs mde_metrics=True (off by default for ground truth); "sensor" relies on its default (on)
    return {(depth, seed): _mde_sweep(depth, seed, **({"mde_metrics": True} if depth == "gt" else {}))
            for depth in ("gt", "sensor") for seed in _MDE_SEEDS}


def test_gt_depth_mde_metrics_sit_at_their_floor(mde_runs) -> None:
    sc = np.concatenate([mde_runs[("gt", s)]["sc_niod"].ravel() for s in _MDE_SEEDS])
    valid = np.concatenate([mde_runs[("gt", s)]["valid"].ravel() for s in _MDE_SEEDS])
    assert valid.sum() >= 20  # enough (object, view) pairs for the bound to mean something
    v = sc[valid]
    assert np.isfinite(v).all() and np.isnan(sc[~valid]).all()
    # not exactly 0: the rotated view really samples the surface anew (a reused reference cloud would give 0)
    assert v.min() > 1e-4
    assert v.max() < GT_SC_NIOD_MAX, v.max()
    assert np.median(v) < GT_SC_NIOD_MEDIAN_MAX, np.median(v)
    for s in _MDE_SEEDS:
        r = mde_runs[("gt", s)]
        for k in ("abs_rel", "abs_rel_ref", "abs_rel_delta"):
            assert np.all(r[k] == 0.0), (k, r[k])  # the point map is the ground truth, bit for bit
        for k in ("normal_err_deg", "normal_err_ref_deg", "normal_err_delta_deg"):
            assert np.all(np.abs(r[k]) < 1e-5), (k, r[k])  # arccos of a rounded unit dot product


def test_gt_sc_niod_floor_is_discretisation(mde_runs) -> None:
    """Half the resolution, twice the pixel spacing on the surface: the floor about doubles (measured 2.1x)."""
    coarse = _mde_sweep("gt", _MDE_SEEDS[0], width=160, height=120, mde_metrics=True)["sc_niod"]
    fine = mde_runs[("gt", _MDE_SEEDS[0])]["sc_niod"]
    m = np.isfinite(coarse) & np.isfinite(fine)
    assert m.sum() >= 8
    ratio = coarse[m] / fine[m]
    assert np.median(ratio) > 1.5, ratio
    assert np.median(coarse[m]) > GT_SC_NIOD_MEDIAN_MAX  # the 320x240 bound would not hold at 160x120


def test_sensor_depth_lifts_the_mde_metrics_clearly_above_the_floor(mde_runs) -> None:
    ratios = []
    for s in _MDE_SEEDS:
        g, n = mde_runs[("gt", s)], mde_runs[("sensor", s)]
        # same seed, same scene: the sensor model does not change which objects are pair-valid
        np.testing.assert_array_equal(g["valid"], n["valid"])
        m = g["valid"]
        ratios.append(n["sc_niod"][m] / g["sc_niod"][m])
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
