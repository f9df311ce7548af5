"""rotenv.metrics.canonical: ``rot_can_deg`` and the axes of revolution.

* Analytic: ``rot_can_deg`` is zero for identical clouds and recovers a known rotation; it does not count a
  turn about a solid of revolution's axis (the object set's own symmetry labels give the axes).
* In the env: ``rot_can_deg`` of ``geometric``'s boxes is compared with an independent ICP (scipy's k-d tree
  and an SVD, written here after Open3D's point-to-point ICP: nearest neighbour within the radius, Kabsch,
  stop when fitness and inlier RMSE change by less than 1e-6) on the canonical samples of the two views'
  boxes, which this test rebuilds from the observations with ``geometric`` itself."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from helpers import asymmetric_cloud, axis_action, make_env, unit
from rotenv import so3
from rotenv.errors import ReconstructionFailed
from rotenv.evaluation.pair import ICP_POINTS
from rotenv.metrics.canonical import ROT_CAN_MAX_CORR_FRAC, revolution_axes, rot_can_deg
from rotenv.metrics.layout import ICP_C_MAX_ITER
from rotenv.metrics.pointcloud import sample_surface, subsample
from rotenv.observation import Observation, PointMap
from rotenv.pipeline.pipeline import PipelineConfig
from rotenv.recon.base import ObjectRecon
from rotenv.recon.geometric import Geometric
from rotenv.registry import RECONSTRUCTORS
from rotenv.sim import objects as O
from rotenv.sim.shapes import OBJECT_KINDS


ICP_EXACT_DEG = 1e-10


def _canonical_cloud() -> np.ndarray:
    """An asymmetric canonical cloud (largest extent 1, centred at its bounding-box centre)."""
    C = asymmetric_cloud(1200, seed=5)
    C = C - 0.5 * (C.max(axis=0) + C.min(axis=0))
    return C / np.max(C.max(axis=0) - C.min(axis=0))


def test_rot_can_zero_for_identical_clouds() -> None:
    C = _canonical_cloud()
    assert rot_can_deg(C, C) == pytest.approx(0.0, abs=ICP_EXACT_DEG)


@pytest.mark.parametrize("theta_deg", [5.0, 15.0, 25.0])
def test_rot_can_recovers_the_rotation(theta_deg: float) -> None:
    C = _canonical_cloud()
    rng = np.random.default_rng(int(theta_deg))
    R = so3.exp(unit(rng.normal(size=3)) * np.radians(theta_deg))
    assert rot_can_deg(C, C @ R.T) == pytest.approx(theta_deg, abs=ICP_EXACT_DEG)
    assert rot_can_deg(C @ R.T, C) == pytest.approx(theta_deg, abs=ICP_EXACT_DEG)


#: exact ICP on paired samples leaves ~1e-13 deg (measured on these cases: <= 5e-14 for the solids of
#: revolution, <= 1.3e-12 for the others)
EXACT_DEG = 1e-10


def _rot(axis: np.ndarray, deg: float) -> np.ndarray:
    return Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, dtype=float) / np.linalg.norm(axis)).as_matrix()


def _asset(kind: str, seed: int) -> O.ObjectAsset:
    return O.sample_object(kind, np.random.default_rng(seed))


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(OBJECT_KINDS) + ["book", "example_drill"])
def test_revolution_axes_agree_with_the_object_set_labels(kind: str) -> None:
    for seed in range(4):
        a = _asset(kind, seed)
        assert revolution_axes(a.canonical_mesh) == ((2,) if a.symmetry == "axial_z" else ()), (kind, seed)


def test_revolution_axes_of_analytic_shapes() -> None:
    assert revolution_axes(trimesh.creation.icosphere(subdivisions=3, radius=0.5)) == (0, 1, 2)
    lying = trimesh.creation.cylinder(radius=0.2, height=1.0, sections=48)
    lying.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))  # axis along X
    assert revolution_axes(lying) == (0,)
    assert revolution_axes(trimesh.creation.box((0.5, 0.5, 1.0))) == ()  # a square section: quarter turns only
    with pytest.raises(ValueError):
        revolution_axes(lying, tol=0.0)


def test_rot_can_does_not_count_a_turn_of_a_canonical_solid_of_revolution() -> None:
    cup, mug = _asset("cup", 0), _asset("mug", 0)
    for asset, counts in ((cup, False), (mug, True)):
        C = sample_surface(asset.canonical_mesh, 300, seed=4)
        axes = np.eye(3)[list(revolution_axes(asset.canonical_mesh))]
        for turn in (6.0, 18.0):
            C_rot = C @ _rot([0, 0, 1], turn).T  # a model whose canonical mesh turned about its up axis
            assert rot_can_deg(C, C_rot, symmetry_axes=axes) == pytest.approx(turn if counts else 0.0, abs=EXACT_DEG)
        C_tilt = C @ _rot([1, 0, 0], 7.0).T
        assert rot_can_deg(C, C_tilt, symmetry_axes=axes) == pytest.approx(7.0, abs=EXACT_DEG)


def open3d_like_icp_deg(src: np.ndarray, tgt: np.ndarray, radius: float, max_iter: int = ICP_C_MAX_ITER,
                        tol: float = 1e-6) -> float:
    """Angle (deg) of point-to-point ICP aligning ``src`` onto ``tgt`` from the identity: nearest neighbour
    within ``radius``, Kabsch with translation, stop when fitness and inlier RMSE change by < ``tol``."""
    tree = cKDTree(tgt)

    def match(p):
        d, j = tree.query(p, distance_upper_bound=radius)
        m = np.isfinite(d)
        return m, j, m.mean(), float(np.sqrt((d[m] ** 2).mean())) if m.any() else 0.0

    p, R_tot = src.copy(), np.eye(3)
    m, j, fit, rmse = match(p)
    for _ in range(max_iter):
        a, b = p[m], tgt[j[m]]
        ca, cb = a.mean(0), b.mean(0)
        U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
        R = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
        p = (p - ca) @ R.T + cb
        R_tot = R @ R_tot
        m, j, fit2, rmse2 = match(p)
        done = abs(fit2 - fit) < tol and abs(rmse2 - rmse) < tol
        fit, rmse = fit2, rmse2
        if done:
            break
    return float(np.degrees(Rotation.from_matrix(R_tot).magnitude()))


def _boxes_from_obs(obs: dict, n: int, recon=None) -> list:
    """``geometric`` (or ``recon``) on a view rebuilt from the env's observation (ground-truth depth: the
    point map is the observed depth back-projected with the intrinsics)."""
    K = obs["intrinsics"].astype(np.float64)
    o = Observation(obs["rgb"], obs["segmentation"], K, n).with_point_map(PointMap.from_depth(obs["depth"], K))
    out = []
    for i in range(n):
        try:
            out.append((recon or Geometric()).reconstruct(o, i))
        except ReconstructionFailed:
            out.append(None)
    return out


def _pipeline_canonical_cloud(mesh, i: int) -> np.ndarray:
    """The canonical samples the env's metrics use: the pipeline's samples of object i, ICP_POINTS of them."""
    return subsample(sample_surface(mesh, PipelineConfig().n_canonical_points, seed=i), ICP_POINTS, seed=0)


def _rot_can_independent(mesh_ref, mesh_cur, i: int) -> float:
    C0, C1 = _pipeline_canonical_cloud(mesh_ref, i), _pipeline_canonical_cloud(mesh_cur, i)
    radius = ROT_CAN_MAX_CORR_FRAC * np.linalg.norm(C0.max(axis=0) - C0.min(axis=0))
    return open3d_like_icp_deg(C1, C0, radius)


#: measured agreement of the env's rot_can_deg with the independent ICP: <= 3.3e-13 deg (seeds 0-2, 34 pairs)
ROT_CAN_TOL_DEG = 1e-11
VIEWS = [("roll", 20.0), ("pitch", 15.0), ("yaw", -15.0)]


@pytest.mark.parametrize("seed", [0, 1])
def test_rot_can_deg_of_geometric_boxes_matches_an_independent_icp(seed):
    """Two views, two different boxes per object (their extents differ by up to 0.24): the env's
    rot_can_deg of every valid object equals the independent ICP on the two boxes' canonical samples.
    Both boxes are axis-aligned in their canonical frames, so the exact rotation between the frames is the
    identity (up to the box's symmetry); what remains is ICP's bias between unequal boxes (0.01-2.8 deg)."""
    env = make_env(gar=False)
    try:
        obs0, _ = env.reset(seed=seed)
        n = len(env.source.scene.objects)
        ref = _boxes_from_obs(obs0, n)
        checked = 0
        for axis, deg in VIEWS:
            obs, _, _, _, info = env.step(axis_action(axis, deg))
            cur = _boxes_from_obs(obs, n)
            for i in np.flatnonzero(info["valid"]):
                # the rebuilt boxes are the env's (its layout), so the samples are the env's too
                np.testing.assert_allclose(cur[i].R, info["layout_R"][i], atol=1e-12)
                want = _rot_can_independent(ref[i].canonical_mesh, cur[i].canonical_mesh, i)
                assert abs(info["rot_can_deg"][i] - want) < ROT_CAN_TOL_DEG, (axis, i, info["rot_can_deg"][i], want)
                assert want < 5.0  # axis-aligned boxes: only ICP's bias, no frame rotation
                checked += 1
        assert checked >= 10
    finally:
        env.close()


class TurnedGeometric:
    """``geometric`` whose canonical box is turned by ``Q`` (``turn_deg`` about ``axis``) in every view but
    the reference one, with the layout compensating (``R' = R Q^T``): the placed box is unchanged, the
    canonical frames of the two views differ by exactly ``Q``. Reads the camera motion to tell the views."""

    name = "turned_geometric"
    uses_privileged = True

    def __init__(self, turn_deg: float = 12.0, axis=(1.0, 2.0, 3.0)) -> None:
        u = np.asarray(axis, float) / np.linalg.norm(axis)
        self.Q = Rotation.from_rotvec(np.radians(turn_deg) * u).as_matrix()
        self.inner = Geometric()

    def reconstruct(self, observation, i, privileged):
        rec = self.inner.reconstruct(observation, i)
        if np.allclose(privileged.R_cur_ref, np.eye(3), atol=0, rtol=0):
            return rec
        T = np.eye(4)
        T[:3, :3] = self.Q
        return ObjectRecon(rec.canonical_mesh.copy().apply_transform(T), rec.R @ self.Q.T, rec.t, rec.s)


@pytest.fixture
def turned_geometric():
    RECONSTRUCTORS.register("turned_geometric", TurnedGeometric)
    yield "turned_geometric"
    RECONSTRUCTORS.unregister("turned_geometric")


def test_rot_can_deg_sees_a_known_turn_of_the_canonical_frame(turned_geometric):
    """The canonical box of the rotated view turned by a known Q = 12 deg (placement unchanged): rot_can_deg
    equals the independent ICP on the two views' canonical samples, and is Q's angle up to ICP's bias
    between the unequal boxes (measured |rot_can - 12| <= 2.34 deg, limit 4)."""
    turn = 12.0
    env = make_env(reconstructor=turned_geometric, reconstructor_kwargs={"turn_deg": turn}, gar=False)
    try:
        obs0, _ = env.reset(seed=0)
        n = len(env.source.scene.objects)
        ref = _boxes_from_obs(obs0, n)
        Q = TurnedGeometric(turn).Q
        T = np.eye(4)
        T[:3, :3] = Q
        checked = 0
        for axis, deg in VIEWS[:2]:
            obs, _, _, _, info = env.step(axis_action(axis, deg))
            cur = _boxes_from_obs(obs, n)
            for i in np.flatnonzero(info["valid"]):
                np.testing.assert_allclose(cur[i].R @ Q.T, info["layout_R"][i], atol=1e-12)
                want = _rot_can_independent(ref[i].canonical_mesh, cur[i].canonical_mesh.copy().apply_transform(T), i)
                assert abs(info["rot_can_deg"][i] - want) < ROT_CAN_TOL_DEG, (axis, i, info["rot_can_deg"][i], want)
                assert abs(info["rot_can_deg"][i] - turn) < 4.0, (axis, i, info["rot_can_deg"][i])
                checked += 1
        assert checked >= 6
    finally:
        env.close()
