"""depth="learned" (rotenv.depth.learned): the shipped weights load and are verified, they are accurate on
held-out scenes, the canonical-focal scaling holds, bad input is refused, and the component sees only the
Observation."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from helpers import make_env
from rotenv.depth.learned import LearnedDepth
from rotenv.errors import RotenvInputError
from rotenv.learned import weights as W
from rotenv.metrics.mde import abs_rel
from rotenv.observation import Observation, PointMap, uses_privileged
from rotenv.registry import DEPTH_SOURCES


SHIPPED = W.WEIGHTS_DIR / "depth_upright" / W.FILE
#: measured with the shipped weights at seeds 11 / 12 (640x480, angle 0): AbsRel 0.0135 / 0.0118, a
#: margin of ~3.7x to the target bound (the card's 40 validation scenes: 0.0127 pooled, 0.0208 worst)
ABS_REL_MAX = 0.05


@pytest.fixture(scope="module")
def source() -> LearnedDepth:
    return LearnedDepth("upright")


@pytest.fixture(scope="module")
def held_out_views():
    """Reference views (angle 0, 640x480) of env seeds 11 and 12, which training never used (seeds < 1e6)."""
    env = make_env(width=640, height=480)  # depth="gt": obs["depth"] is the simulator's true depth
    views = []
    try:
        for seed in (11, 12):
            obs, _ = env.reset(seed=seed)
            o = Observation(rgb=obs["rgb"], instance=obs["segmentation"], K=env.intrinsics.K.copy(),
                            n_objects=len(env.source.scene.objects))
            views.append((seed, o, obs["depth"].copy()))
    finally:
        env.close()
    return views


def test_shipped_weights_load_and_match_their_checksum(source):
    assert SHIPPED.is_file() and SHIPPED.stat().st_size <= 10 * 2**20
    assert W.sha256(SHIPPED) == W.shipped_checksums()["depth_upright/model.safetensors"]
    assert source.weights_path.resolve() == SHIPPED.resolve()
    assert "upright" in W.shipped_names("depth")
    n = sum(p.numel() for p in source.model.parameters())
    assert 100_000 <= n <= 3_000_000
    assert not source.model.training


def test_a_truncated_or_replaced_file_is_refused_naming_it(tmp_path, monkeypatch):
    cut = tmp_path / "cut" / W.FILE
    cut.parent.mkdir()
    cut.write_bytes(SHIPPED.read_bytes()[: SHIPPED.stat().st_size // 2])
    with pytest.raises(W.WeightsError, match=str(cut)):
        LearnedDepth(weights=str(cut))
    # a shipped file that no longer matches SHA256SUMS (a flipped byte)
    shipped = tmp_path / "weights" / "depth_upright" / W.FILE
    shipped.parent.mkdir(parents=True)
    data = bytearray(SHIPPED.read_bytes())
    (tmp_path / "weights" / "SHA256SUMS").write_text(f"{W.sha256(SHIPPED)}  depth_upright/{W.FILE}\n")
    data[-1] ^= 0xFF
    shipped.write_bytes(bytes(data))
    monkeypatch.setattr(W, "WEIGHTS_DIR", tmp_path / "weights")
    monkeypatch.setattr(W, "CHECKSUMS", tmp_path / "weights" / "SHA256SUMS")
    with pytest.raises(W.WeightsError, match="does not match"):
        LearnedDepth(weights="upright")


def test_a_wrong_file_is_refused_naming_it(tmp_path):
    text = tmp_path / "notes.safetensors"
    text.write_text("these are not weights\n")
    with pytest.raises(W.WeightsError, match=f"{text}.*not a readable safetensors"):
        LearnedDepth(weights=str(text))
    recon = tmp_path / "recon" / W.FILE
    W.save_weights({"w": torch.zeros(3)}, "recon", {"width": 8}, recon)
    with pytest.raises(W.WeightsError, match=f"{recon}.*'recon' weights, expected 'depth'"):
        LearnedDepth(weights=str(recon.parent))


def test_accurate_metric_depth_on_held_out_scenes(source, held_out_views):
    for seed, obs, depth_gt in held_out_views:
        pm = source(obs, np.random.default_rng(0))
        assert isinstance(pm, PointMap) and pm.is_metric
        assert pm.points_cam.shape == (480, 640, 3) and pm.valid.all()
        np.testing.assert_array_equal(pm.K_used, obs.K)
        err = abs_rel(pm.depth_m, depth_gt)
        assert err <= ABS_REL_MAX, f"seed {seed}: AbsRel {err:.4f} > {ABS_REL_MAX}"


def test_canonical_focal_scaling_doubles_depth_with_the_focal_length(source, held_out_views):
    _, obs, _ = held_out_views[0]
    K2 = obs.K.copy()
    K2[0, 0] *= 2
    K2[1, 1] *= 2
    d1 = source.predict_depth(obs.rgb, obs.K)
    d2 = source.predict_depth(obs.rgb, K2)
    np.testing.assert_array_equal(d2, 2 * d1)
    # the same image at another resolution: the focal in pixels scales with it, the depth stays metric
    half = Observation(rgb=obs.rgb[::2, ::2].copy(), instance=obs.instance[::2, ::2].copy(),
                       K=np.diag([0.5, 0.5, 1.0]) @ obs.K, n_objects=obs.n_objects)
    d_half = source(half, np.random.default_rng(0)).depth_m
    assert abs(float(np.median(d_half)) / float(np.median(d1)) - 1) < 0.02


def test_bad_input_is_refused_with_what_was_given(source, held_out_views):
    _, obs, _ = held_out_views[0]
    with pytest.raises(RotenvInputError, match=r"\(H, W, 3\) uint8.*float"):
        source.predict_depth(obs.rgb.astype(np.float32), obs.K)
    with pytest.raises(RotenvInputError, match="fx > 0"):
        source.predict_depth(obs.rgb, np.zeros((3, 3)))


def test_it_sees_only_the_observation_and_runs_in_the_env():
    assert not hasattr(LearnedDepth, "uses_privileged") and not uses_privileged(LearnedDepth)
    src = DEPTH_SOURCES.make("learned")
    assert isinstance(src, LearnedDepth) and not uses_privileged(src)
    env = make_env(depth="learned", reconstructor="geometric", width=160, height=120)
    try:
        assert not uses_privileged(env.pipeline.depth_source)
        obs, info = env.reset(seed=11)
        obs, _, _, _, info = env.step(np.radians([5.0, 0.0, 0.0]))
        assert not any("depth source" in e for e in info["errors"]), info["errors"]
        assert np.isfinite(info["abs_rel"]) and info["abs_rel"] < 0.2
        assert obs["depth"].shape == (120, 160) and (obs["depth"] > 0).all()
    finally:
        env.close()
