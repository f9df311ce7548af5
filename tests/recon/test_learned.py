"""``reconstructor="learned"`` (rotenv.recon.learned): shipped weights, accuracy on held-out scenes,
batching, what the component sees.

Accuracy: env seeds 11 and 12 (small seeds: training and validation use seeds >= 1,000,000 only, so these are
scenes the model never saw; chosen before looking at the results), angle 0, true depth, 640x480 (the training
resolution). The targets are the component's contract: median tilt <= 5 deg, median symmetry-aware rotation
error <= 10 deg, median translation error <= 1 cm, median scale error <= 10 %. The shipped upright model's
measured values on these two scenes and the margin to each target are in ``MEASURED`` below; the test asserts
the targets themselves."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from helpers import make_env  # noqa: E402
from rotenv import so3  # noqa: E402
from rotenv.learned.weights import (WEIGHTS_DIR, WeightsError, load_weights, save_weights, sha256,  # noqa: E402
                                    shipped_checksums)
from rotenv.metrics.layout import angle_modulo_revolution_deg  # noqa: E402
from rotenv.observation import Observation, PointMap, uses_privileged  # noqa: E402
from rotenv.recon.learned import LearnedReconstructor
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


def _check_canonical(mesh) -> None:
    assert mesh.is_watertight
    v = np.asarray(mesh.vertices)
    assert np.all(np.abs(v) <= 0.5 + 1e-9)
    assert abs(mesh.extents.max() - 1.0) < 1e-9
    np.testing.assert_allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-9)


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
