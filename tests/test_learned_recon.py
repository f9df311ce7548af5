"""``reconstructor="learned"`` (rotenv/learned/recon_net.py, train_recon.py): shipped weights, accuracy on
held-out scenes, canonical meshes, the symmetry-aware loss, batching, training end to end.

Accuracy: env seeds 11 and 12 (small seeds: training and validation use seeds >= 1,000,000 only, so these are
scenes the model never saw; chosen before looking at the results), angle 0, true depth, 640x480 (the training
resolution). The targets are the component's contract: median tilt <= 5 deg, median symmetry-aware rotation
error <= 10 deg, median translation error <= 1 cm, median scale error <= 10 %. The shipped upright model's
measured values on these two scenes and the margin to each target are in ``MEASURED`` below; the test asserts
the targets themselves.
"""
from __future__ import annotations

import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

torch = pytest.importorskip("torch")

from helpers import make_env  # noqa: E402
from rotenv import so3  # noqa: E402
from rotenv.learned import recon_net  # noqa: E402
from rotenv.recon.learned import LearnedReconstructor
from rotenv.learned.recon_net import rotation_loss, scaled_template, template_mesh  # noqa: E402
from rotenv.learned.train_recon import ReconTrainConfig, train  # noqa: E402
from rotenv.learned.weights import (WEIGHTS_DIR, WeightsError, load_weights, save_weights, sha256,  # noqa: E402
                                    shipped_checksums)
from rotenv.metrics.layout import angle_modulo_revolution_deg  # noqa: E402
from rotenv.observation import Observation, PointMap, uses_privileged  # noqa: E402
from rotenv.registry import RECONSTRUCTORS  # noqa: E402
from rotenv.sim.canonical import symmetric_yaw_angles_rad  # noqa: E402

SEEDS = (11, 12)
TARGETS = {"tilt_deg": 5.0, "rot_deg": 10.0, "trans_cm": 1.0, "scale_pct": 10.0}
#: the shipped upright model on SEEDS, 8 valid objects pooled, medians from this test's own computation
#: (recorded when the weights were shipped; margin = target / measured: 13x, 11x, 7x, 2.9x)
MEASURED = {"tilt_deg": 0.37, "rot_deg": 0.89, "trans_cm": 0.14, "scale_pct": 3.5}


def _rz(phi: float) -> np.ndarray:
    return so3.exp(np.array([0.0, 0.0, phi]))


@pytest.fixture(scope="module")
def upright() -> LearnedReconstructor:
    return LearnedReconstructor("upright", threads=2)


def _observation(obs: dict) -> Observation:
    """What the pipeline gives a reconstructor, rebuilt from the env's observation (true depth)."""
    K = np.asarray(obs["intrinsics"], dtype=np.float64)
    o = Observation(rgb=obs["rgb"], instance=obs["segmentation"], K=K, n_objects=int(obs["segmentation"].max()))
    return o.with_point_map(PointMap.from_depth(obs["depth"], K))


@pytest.fixture(scope="module")
def views():
    """(env observation, info, truth) for the held-out seeds at angle 0, learned reconstructor, no GAR."""
    env = make_env(reconstructor="learned", gar=False, width=640, height=480)
    out = []
    try:
        for seed in SEEDS:
            obs, info = env.reset(seed=seed)
            out.append((obs, info, env.last_truth))
        _, _, _, _, step_info = env.step(np.zeros(3))
        out.append(step_info)
        out.append(env.pipeline.reconstructor)
    finally:
        env.close()
    return out


# ----------------------------------------------------------------------------------------- weights


@pytest.mark.parametrize("name", ["upright", "augmented"])
def test_shipped_weights_load_with_matching_checksums(name):
    state, arch, path = load_weights("recon", name)
    rel = path.resolve().relative_to(WEIGHTS_DIR).as_posix()
    assert rel == f"recon_{name}/model.safetensors"
    assert shipped_checksums()[rel] == sha256(path)
    assert path.stat().st_size <= 10 * 2**20
    rec = LearnedReconstructor(name)
    assert rec.labels == arch["labels"] and "example_drill" in rec.labels
    for f in ("model_card.json", "model_card.md", "loss.png"):
        assert (path.parent / f).is_file()


def test_truncated_and_wrong_family_files_are_refused_by_name(tmp_path):
    src = WEIGHTS_DIR / "recon_upright" / "model.safetensors"
    bad = tmp_path / "truncated.safetensors"
    bad.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    for load in (lambda: load_weights("recon", bad), lambda: LearnedReconstructor(str(bad))):
        with pytest.raises(WeightsError, match="truncated.safetensors"):
            load()
    other = tmp_path / "depth_model.safetensors"
    save_weights({"w": torch.zeros(2)}, "depth", {"x": 1}, other)
    with pytest.raises(WeightsError, match=r"depth_model\.safetensors.*'depth' weights, expected 'recon'"):
        LearnedReconstructor(str(other))
    # a copy outside the package is not checksum-bound and loads
    copy = tmp_path / "copy"
    shutil.copytree(src.parent, copy)
    assert set(load_weights("recon", copy)[0]) == set(load_weights("recon", "upright")[0])


def test_shipped_file_with_another_checksum_is_refused(monkeypatch):
    import rotenv.learned.weights as weights_mod

    rel = "recon_upright/model.safetensors"
    monkeypatch.setattr(weights_mod, "shipped_checksums", lambda: {rel: "0" * 64})
    with pytest.raises(WeightsError, match=r"recon_upright/model\.safetensors: SHA-256"):
        LearnedReconstructor("upright")


# ---------------------------------------------------------------------------------------- accuracy


def _errors(info: dict, truth) -> dict[str, list[float]]:
    """Per valid object: tilt, symmetry-aware rotation error (from the truth's symmetry, independently of
    the training code), translation (cm), scale (%)."""
    err = {k: [] for k in TARGETS}
    for i, tr in enumerate(truth):
        if not info["valid"][i]:
            continue
        R, t, s = info["layout_R"][i], info["layout_t"][i], info["layout_s"][i]
        Rt = tr.R_cam_obj
        err["tilt_deg"].append(so3.vector_angle_deg(R[:, 2], Rt[:, 2]))
        yaws = symmetric_yaw_angles_rad(tr.symmetry)
        if yaws is None:  # solid of revolution about canonical Z: only Z counts
            rot = angle_modulo_revolution_deg(R.T @ Rt, np.array([0.0, 0.0, 1.0]))
        else:
            rot = min(so3.relative_angle_deg(R, Rt @ _rz(a)) for a in yaws)
        err["rot_deg"].append(rot)
        err["trans_cm"].append(100.0 * np.linalg.norm(t - tr.t_cam_obj))
        err["scale_pct"].append(100.0 * abs(s - tr.scale_m) / tr.scale_m)
    return err


def test_upright_model_meets_the_targets_on_held_out_scenes(views):
    pooled = {k: [] for k in TARGETS}
    n_valid = 0
    for obs, info, truth in views[:2]:
        assert np.count_nonzero(info["valid"]) >= 2
        n_valid += int(np.count_nonzero(info["valid"]))
        for k, v in _errors(info, truth).items():
            pooled[k] += v
    medians = {k: float(np.median(v)) for k, v in pooled.items()}
    assert n_valid >= 6, medians
    for k, target in TARGETS.items():
        assert medians[k] <= target, (k, medians)


def test_component_sees_only_the_observation(views, upright):
    rec = views[-1]
    assert isinstance(rec, LearnedReconstructor)
    assert not uses_privileged(rec) and not uses_privileged(LearnedReconstructor)
    assert RECONSTRUCTORS.entry("learned").target == "rotenv.recon.learned:LearnedReconstructor"
    step_info = views[-2]
    errs = [e for e, v in zip(step_info["errors"], step_info["valid"]) if v]
    assert errs and all(e == "" for e in errs)


# ----------------------------------------------------------------------------------- meshes, batching


def _check_canonical(mesh) -> None:
    assert mesh.is_watertight
    v = np.asarray(mesh.vertices)
    assert np.all(np.abs(v) <= 0.5 + 1e-9)
    assert abs(mesh.extents.max() - 1.0) < 1e-9
    np.testing.assert_allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-9)


def test_templates_are_closed_canonical_meshes(upright):
    rng = np.random.default_rng(0)
    for label in upright.labels:
        _check_canonical(template_mesh(label))
        ext = rng.uniform(0.1, 1.0, 3)
        m = scaled_template(label, ext)
        _check_canonical(m)
        np.testing.assert_allclose(m.extents, ext / ext.max(), atol=1e-9)


def test_view_equals_per_object_and_every_recon_checks(views, upright):
    for obs, info, _ in views[:2]:
        o = _observation(obs)
        idx = [i for i in range(o.n_objects) if info["valid"][i]]
        batch = upright.reconstruct_view(o, idx)
        assert sorted(batch) == idx
        for i in idx:
            b, one = batch[i], upright.reconstruct(o, i)
            assert not isinstance(b, Exception)
            b.check()
            _check_canonical(b.canonical_mesh)
            # one forward of all objects vs one per object: same inputs, float32 BLAS rounding only
            np.testing.assert_allclose(b.R, one.R, atol=1e-5)
            np.testing.assert_allclose(b.t, one.t, atol=1e-6)
            assert abs(b.s - one.s) < 1e-6
            assert b.canonical_mesh.vertices.shape == one.canonical_mesh.vertices.shape
            np.testing.assert_allclose(b.canonical_mesh.vertices, one.canonical_mesh.vertices, atol=1e-5)
        # deterministic: the same view twice gives the same result
        again = upright.reconstruct_view(o, idx)
        assert all(np.array_equal(again[i].R, batch[i].R) and np.array_equal(again[i].t, batch[i].t) for i in idx)


def test_too_few_points_fail_that_object_only(upright):
    K = np.array([[300.0, 0, 40], [0, 300.0, 30], [0, 0, 1]])
    depth = np.full((60, 80), 0.5, np.float32)
    inst = np.zeros((60, 80), np.int32)
    inst[10:40, 10:40] = 1
    inst[50, 50:60] = 2  # 10 pixels
    o = Observation(rgb=np.full((60, 80, 3), 128, np.uint8), instance=inst, K=K, n_objects=2)
    o = o.with_point_map(PointMap.from_depth(depth, K))
    out = upright.reconstruct_view(o, [0, 1])
    assert not isinstance(out[0], Exception)
    assert isinstance(out[1], Exception) and "10 valid points" in str(out[1])


# ------------------------------------------------------------------------------------------- loss


def test_symmetric_loss_is_invariant_under_the_symmetry():
    rots = Rotation.random(6, random_state=3).as_matrix()
    preds = Rotation.random(6, random_state=4).as_matrix()
    T = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731

    def loss(P, R, sym):
        return rotation_loss(T(P), T(R), torch.full((len(P),), sym, dtype=torch.int64)).numpy()

    base = {s: loss(preds, rots, s) for s in (0, 1, 2)}
    np.testing.assert_allclose(loss(preds, rots @ _rz(np.pi), 1), base[1], rtol=1e-12, atol=1e-12)
    for phi in (0.3, 1.7, -2.5, np.pi):
        np.testing.assert_allclose(loss(preds, rots @ _rz(phi), 2), base[2], rtol=1e-12, atol=1e-12)
    # the true rotation itself and its symmetric twins cost nothing; for "none" a half turn does cost
    assert np.allclose(loss(rots, rots, 0), 0) and np.allclose(loss(rots @ _rz(np.pi), rots, 1), 0)
    assert np.allclose(loss(rots @ _rz(1.1), rots, 2), 0)
    assert np.all(loss(rots @ _rz(np.pi), rots, 0) > 1.0)
    assert np.all(loss(rots @ _rz(0.5), rots, 1) > 0.1)
    # tilt always counts
    tilt = so3.exp(np.array([0.2, 0.0, 0.0]))
    assert np.all(loss(rots @ tilt, rots, 2) > 0.01)


def test_rot6d_gives_rotations():
    x = torch.randn(50, 6, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    R = recon_net.rot6d_to_matrix(x).numpy()
    np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(recon_net.rot6d_to_matrix_np(x.numpy()), R, atol=1e-12)


# --------------------------------------------------------------------------------------- training


def test_tiny_training_runs_learns_and_is_reproducible(tmp_path):
    cfg = ReconTrainConfig.tiny()
    data = tmp_path / "data"
    a = train(cfg, tmp_path / "a", data_dir=data, progress=False)
    b = train(cfg, tmp_path / "b", data_dir=data, progress=False)
    for f in ("model.safetensors", "model_card.json", "model_card.md", "loss.png"):
        assert (tmp_path / "a" / f).is_file()
    hist = a["losses"]["train"]
    assert len(hist) == cfg.epochs and hist[-1] < hist[0]
    sa, _, _ = load_weights("recon", tmp_path / "a")
    sb, _, _ = load_weights("recon", tmp_path / "b")
    assert set(sa) == set(sb) and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a["validation"]["overall"]["objects"] > 0 and a["model"]["parameters"] > 0
    rec = LearnedReconstructor(str(tmp_path / "a"))
    assert rec.labels == a["data"]["labels"]


def test_config_errors_are_clear():
    from rotenv.errors import InvalidConfigError, UnknownNameError

    with pytest.raises(UnknownNameError, match="camera"):
        ReconTrainConfig(camera="sideways")
    with pytest.raises(InvalidConfigError, match="n_points"):
        ReconTrainConfig(n_points=1024)
    with pytest.raises(InvalidConfigError, match="min_points"):
        LearnedReconstructor("upright", min_points=0)
