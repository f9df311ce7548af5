"""Pose stage ``icp`` (rotenv.pose.icp; docs/models.md, the two-stage pipeline): from a wrong stage-1 rotation
the stage recovers the true camera-space pose, on a synthetic asymmetric mesh and on real rotenv scenes.

Error conventions (stated bounds: rotation < 3 deg, translation < 5 mm):
- symmetry "none": geodesic angle between predicted and true rotation;
- "z2" (boxes): the minimum over the box's rotation group {I, 180 deg about canonical x, y, z}; a cuboid with
  distinct sides is also symmetric under the half turns about x and y, which no point-based stage can see
  (``symmetry`` names only the turns about z);
- "axial_z": the angle between the canonical z axes (a can, which is also symmetric top-bottom: up to sign);
- a mug whose handle shows in under 5 % of its segment is axial_z in effect (only the handle fixes its turn
  about z, and the stage must then keep stage 1's turn): it is scored on the z axis and its body axis.
Objects of which more than 10 % of the truly seen surface is hidden behind anything else (objects, the
robot) or cut off by the image border are not scored (the stage sees their segment only and cannot tell
the hidden part from absence; the env's visibility filter drops truncated objects anyway); they must still
give a valid layout."""
from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from helpers import make_env
from rotenv.camera import backproject, project
from rotenv.errors import InvalidConfigError, ReconstructionFailed, UnknownNameError
from rotenv.pose.icp import IcpPoseConfig, IcpPoseStage
from rotenv.recon.base import ObjectRecon
from rotenv.registry import POSE_STAGES


ROT_BOUND_DEG = 3.0
TRANS_BOUND_M = 0.005
D2 = [np.eye(3)] + [Rotation.from_rotvec(np.pi * e).as_matrix() for e in np.eye(3)]


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0))))


def _axis_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def _wrong_stage1(R: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The truth rotated by 40-90 deg about a random axis, and moved by 2 cm in a random direction."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    dt = rng.normal(size=3)
    dt *= 0.02 / np.linalg.norm(dt)
    return Rotation.from_rotvec(np.radians(rng.uniform(40.0, 90.0)) * axis).as_matrix() @ R, t + dt


def _scene(mesh_cam: trimesh.Trimesh) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(mesh_cam.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(mesh_cam.faces, np.uint32)))
    return scene


def _render_points(mesh_cam: trimesh.Trimesh, K: np.ndarray, w: int, h: int) -> np.ndarray:
    """The point map of a pinhole camera at the origin looking down +z, hits on the mesh only (M, 3)."""
    u, v = np.meshgrid(np.arange(w) + 0.0, np.arange(h) + 0.0)
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rays = np.hstack([np.zeros_like(d), d]).astype(np.float32)
    hit = _scene(mesh_cam).cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    ok = np.isfinite(hit)
    return d[ok] * hit[ok, None]


def _canonical(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Bbox-centred, largest extent 1 (the canonical frame of docs/conventions.md)."""
    lo, hi = mesh.bounds
    return mesh.copy().apply_translation(-(lo + hi) / 2).apply_scale(1.0 / float((hi - lo).max()))


def _asymmetric_mesh() -> trimesh.Trimesh:
    """A slab with a post off one corner and a wedge of a different size off another: no rotation but the
    identity maps it onto itself."""
    slab = trimesh.creation.box(extents=(1.0, 0.6, 0.25))
    post = trimesh.creation.box(extents=(0.2, 0.2, 0.5))
    post.apply_translation((0.35, 0.15, 0.35))
    nub = trimesh.creation.box(extents=(0.3, 0.15, 0.15))
    nub.apply_translation((-0.3, -0.3, 0.2))
    return _canonical(trimesh.util.concatenate([slab, post, nub]))


def _look(rng: np.random.Generator) -> np.ndarray:
    """A random rotation that keeps the slab's top (canonical +z) towards the camera (-z in camera)."""
    R = Rotation.random(random_state=rng).as_matrix()
    if (R @ np.array([0.0, 0.0, 1.0]))[2] > 0:  # top faces away: turn it over
        R = R @ Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix()
    return R


K_SYN = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])


def _synthetic_view(mesh: trimesh.Trimesh, s: float, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = s * R, t
    return _render_points(mesh.copy().apply_transform(T), K_SYN, 320, 240)


def test_synthetic_asymmetric_mesh_recovers_pose_from_wrong_stage1() -> None:
    mesh = _asymmetric_mesh()
    s = 0.12
    stage = IcpPoseStage()
    rng = np.random.default_rng(7)
    for _ in range(3):
        R, t = _look(rng), np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.5])
        pts = _synthetic_view(mesh, s, R, t)
        assert len(pts) > 500
        R0, t0 = _wrong_stage1(R, t, rng)
        assert _angle_deg(R0, R) > 39.0
        out = stage.register(ObjectRecon(mesh, R0, t0, s), pts)
        assert out.canonical_mesh is mesh and out.s == s  # stage-1 mesh and scale are kept
        out.check()
        assert _angle_deg(out.R, R) < ROT_BOUND_DEG
        assert np.linalg.norm(out.t - t) < TRANS_BOUND_M


def test_refine_is_deterministic_and_keeps_a_correct_pose() -> None:
    mesh = _asymmetric_mesh()
    R, t = _look(np.random.default_rng(3)), np.array([0.02, -0.01, 0.55])
    pts = _synthetic_view(mesh, 0.1, R, t)
    a = IcpPoseStage().register(ObjectRecon(mesh, R, t, 0.1), pts)
    b = IcpPoseStage().register(ObjectRecon(mesh, R, t, 0.1), pts)
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.t, b.t)
    assert _angle_deg(a.R, R) < 1.0 and np.linalg.norm(a.t - t) < 0.002


def test_register_runs_on_one_thread_and_restores_the_callers_pools(monkeypatch) -> None:
    """Called on its own (not inside an env step's thread policy), the stage still runs open3d's ICP and every
    other pool on one thread (rotenv.threads.limit) and gives the caller's 2 threads back; its answer is the
    one it gives a caller on 1 thread, bit for bit."""
    import cv2  # noqa: F401  (the pools rotenv caps, loaded before they are read)

    from rotenv import threads

    mesh = _asymmetric_mesh()
    R, t = _look(np.random.default_rng(5)), np.array([0.01, 0.02, 0.5])
    pts = _synthetic_view(mesh, 0.1, R, t)
    stage = IcpPoseStage()
    seen, refine = [], stage._refine
    monkeypatch.setattr(stage, "_refine", lambda *a: (seen.append(threads.pool_sizes()), refine(*a))[1])
    R0, t0 = _wrong_stage1(R, t, np.random.default_rng(6))
    with threads.pool(2):
        before = threads.pool_sizes()
        a = stage.register(ObjectRecon(mesh, R0, t0, 0.1), pts)
        after = threads.pool_sizes()
    with threads.pool(1):
        b = stage.register(ObjectRecon(mesh, R0, t0, 0.1), pts)
    assert {"open3d", "blas", "opencv"} <= set(seen[0]) and set(seen[0].values()) == {1}, seen[0]
    assert before == after and set(before.values()) == {2}, (before, after)
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.t, b.t)


def test_symmetric_shape_keeps_stage1_choice_among_equivalent_poses() -> None:
    """A cuboid's half turns are indistinguishable: the stage returns the equivalent closest to stage 1."""
    mesh = _canonical(trimesh.creation.box(extents=(1.0, 0.7, 0.4)))
    rng = np.random.default_rng(11)
    R, t = _look(rng), np.array([0.0, 0.03, 0.5])
    pts = _synthetic_view(mesh, 0.1, R, t)
    Rz = D2[3]
    for truth in (R, R @ Rz):  # stage 1 near the truth, or near its half turn about z
        R0 = Rotation.from_rotvec(np.radians(20.0) * np.array([0.6, 0.0, 0.8])).as_matrix() @ truth
        out = IcpPoseStage().register(ObjectRecon(mesh, R0, t, 0.1), pts)
        assert min(_angle_deg(out.R, R @ G) for G in D2) < ROT_BOUND_DEG
        assert _angle_deg(out.R, truth) < ROT_BOUND_DEG
        assert np.linalg.norm(out.t - t) < TRANS_BOUND_M


def _hidden_fraction(truth, seg: np.ndarray, depth: np.ndarray, K: np.ndarray, i: int) -> float:
    """Fraction of the object's truly seen surface that other objects hide, or the image border cuts off."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = truth.scale_m * truth.R_cam_obj, truth.t_cam_obj
    mesh = truth.canonical_mesh.copy().apply_transform(T)
    p, f = trimesh.sample.sample_surface(mesh, 3000, seed=0)
    n = mesh.face_normals[f]
    facing = np.einsum("ij,ij->i", p, n) < 0
    L = np.linalg.norm(p, axis=1)
    rays = np.hstack([np.zeros_like(p), p / L[:, None]]).astype(np.float32)
    hit = _scene(mesh).cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    p = p[facing & (hit >= L - 1e-4)]
    if len(p) == 0:
        return 1.0
    uv = np.round(project(p, K)).astype(int)
    h, w = seg.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    hidden = ~inside  # outside the image counts as hidden (a truncated object)
    u, v = uv[inside, 0], uv[inside, 1]
    other = seg[v, u]
    d = depth[v, u]
    hidden[inside] = (other != i + 1) & (d > 0) & (d < p[inside, 2] - 1e-3)  # something nearer covers it
    return float(hidden.mean())


def _mug_handle_fraction(truth, pts: np.ndarray) -> tuple[float, np.ndarray]:
    """Fraction of a mug's segment on its handle, and the body axis centre in the canonical frame (the
    body is a solid of revolution about canonical z; the handle sticks out along canonical +x)."""
    v = np.asarray(truth.canonical_mesh.vertices)
    r_body = np.abs(v[:, 1]).max()
    centre = np.array([v[:, 0].min() + r_body, 0.0, 0.0])
    q = (pts - truth.t_cam_obj) @ truth.R_cam_obj / truth.scale_m
    return float((np.hypot(q[:, 0] - centre[0], q[:, 1]) > 1.03 * r_body).mean()), centre


@pytest.fixture(scope="module")
def scene_results():
    """The two-stage pipeline (oracle's canonical mesh and scale, wrong stage-1 pose, icp) on every object
    of three scenes. One stage serves all, as in the env."""
    env = make_env(reconstructor="oracle", gar=False)
    stage = POSE_STAGES.make("icp")
    rng = np.random.default_rng(2024)
    rows = []
    try:
        for seed in (0, 1, 2):
            obs, _ = env.reset(seed=seed)
            truths = env.last_truth
            K = obs["intrinsics"].astype(np.float64)
            depth = obs["depth"].astype(np.float64)
            pm = backproject(depth, K)
            for i, tr in enumerate(truths):
                m = (obs["segmentation"] == i + 1) & (pm[..., 2] > 0)
                pts = pm[m].astype(np.float64)
                if len(pts) > 1500:  # the pipeline's n_observed_points
                    pts = pts[np.sort(np.random.default_rng(i).choice(len(pts), 1500, replace=False))]
                R0, t0 = _wrong_stage1(tr.R_cam_obj, tr.t_cam_obj, rng)
                out = stage.register(ObjectRecon(tr.canonical_mesh, R0, t0, tr.scale_m), pts)
                rows.append(dict(seed=seed, i=i, truth=tr, asset=env.source.scene.objects[i], out=out, pts=pts,
                                 hidden=_hidden_fraction(tr, obs["segmentation"], depth, K, i),
                                 stage1_deg=_angle_deg(R0, tr.R_cam_obj)))
    finally:
        env.close()
    return rows


def _errors(row) -> tuple[str, float, float | None]:
    """(rule, rotation error deg, translation error m or None) by the conventions of the module docstring."""
    tr, out = row["truth"], row["out"]
    R, Rg = out.R, tr.R_cam_obj
    dt = float(np.linalg.norm(out.t - tr.t_cam_obj))
    sym = row["asset"].symmetry
    if sym == "none" and tr.kind == "mug":
        frac, centre = _mug_handle_fraction(tr, row["pts"])
        if frac < 0.05:
            body = (out.t + tr.scale_m * R @ centre) - (tr.t_cam_obj + tr.scale_m * Rg @ centre)
            return "mug, handle hidden: z axis", _axis_deg(R[:, 2], Rg[:, 2]), float(np.linalg.norm(body))
    if sym == "none":
        return "full rotation", _angle_deg(R, Rg), dt
    if sym == "z2":
        return "box group", min(_angle_deg(R, Rg @ G) for G in D2), dt
    if sym == "axial_z":
        e = _axis_deg(R[:, 2], Rg[:, 2])
        return "z axis", (min(e, 180.0 - e) if tr.kind == "can" else e), dt
    raise AssertionError(f"unknown symmetry {sym!r}")


@pytest.mark.slow
def test_two_stage_recovers_pose_on_real_scenes(scene_results) -> None:
    scored = 0
    kinds = set()
    for row in scene_results:
        row["out"].check()
        assert row["out"].canonical_mesh is row["truth"].canonical_mesh
        assert row["out"].s == row["truth"].scale_m
        assert row["stage1_deg"] >= 39.9
        if row["hidden"] > 0.10:
            continue
        rule, rot, trans = _errors(row)
        where = f"seed {row['seed']} object {row['i']} ({row['truth'].kind}, {rule})"
        assert rot < ROT_BOUND_DEG, f"{where}: rotation error {rot:.2f} deg"
        assert trans < TRANS_BOUND_M, f"{where}: translation error {1e3 * trans:.2f} mm"
        scored += 1
        kinds.add(row["asset"].symmetry)
    assert scored >= 12 and kinds == {"none", "z2", "axial_z"}


@pytest.mark.slow
def test_asymmetric_objects_are_scored_on_the_full_rotation(scene_results) -> None:
    full = [r for r in scene_results if r["hidden"] <= 0.10 and _errors(r)[0] == "full rotation"]
    assert len(full) >= 4  # wedges, l_block, the drill mesh, mugs with a visible handle
    assert {r["truth"].kind for r in full} >= {"wedge", "mug"}


def test_too_few_points_raise_reconstruction_failed() -> None:
    mesh = _asymmetric_mesh()
    recon = ObjectRecon(mesh, np.eye(3), np.array([0.0, 0.0, 0.5]), 0.1)
    stage = IcpPoseStage()
    with pytest.raises(ReconstructionFailed, match="29 valid points"):
        stage.register(recon, np.random.default_rng(0).normal(size=(29, 3)) * 0.01 + [0, 0, 0.5])
    pts = np.zeros((100, 3))  # zero depth: no valid point
    pts[:5] = [0.0, 0.0, 0.5]
    with pytest.raises(ReconstructionFailed, match="5 valid points"):
        stage.register(recon, pts)
    with pytest.raises(ReconstructionFailed):
        stage.register(recon, np.empty((0, 3)))


def test_registry_unknown_name_and_bad_kwargs() -> None:
    assert "icp" in POSE_STAGES.names() and POSE_STAGES.load("icp") is IcpPoseStage
    assert POSE_STAGES.make("icp").name == "icp"
    assert POSE_STAGES.make("icp", top_k=2).config.top_k == 2
    with pytest.raises(UnknownNameError, match="icp") as e:
        POSE_STAGES.make("no_such_stage")
    assert isinstance(e.value, ValueError) and "icp" in e.value.known
    with pytest.raises(InvalidConfigError, match="n_model_points") as e:
        POSE_STAGES.make("icp", n_modle_points=10)
    assert isinstance(e.value, ValueError) and "allowed" in str(e.value)
    with pytest.raises(InvalidConfigError, match="scoring"):
        POSE_STAGES.make("icp", scoring="best")


@pytest.mark.parametrize("kwargs, field", [
    (dict(hypotheses="octahedral"), "hypotheses"),
    (dict(hypotheses="uniform"), "n_hypotheses"),
    (dict(hypotheses="cube", n_hypotheses=30), "n_hypotheses"),
    (dict(top_k=0), "top_k"),
    (dict(n_model_points=5), "n_model_points"),
    (dict(n_coarse_model_points=900), "n_coarse_model_points"),
    (dict(max_corr=(0.1, 0.2, 0.03)), "max_corr"),
    (dict(max_corr=(0.25, -0.08, 0.03)), "max_corr"),
    (dict(iterations=(8, 6)), "iterations"),
    (dict(methods=("bidirectional", "nearest")), "methods"),
    (dict(scoring="fitness_only"), "scoring"),
    (dict(score_radius=0.0), "score_radius"),
    (dict(screen_keep=1.5), "screen_keep"),
    (dict(tie_tol=float("nan")), "tie_tol"),
    (dict(seed=1.5), "seed"),
])
def test_config_validation_names_field_value_and_expected(kwargs, field) -> None:
    with pytest.raises(ValueError, match=rf"IcpPoseConfig\.{field} = .*: expected"):
        IcpPoseConfig(**kwargs)
