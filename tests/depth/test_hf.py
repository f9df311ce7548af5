"""Depth adapter ``hf`` on tiny random-weight models saved as checkpoints and loaded through the adapter's own
loading path (``from_pretrained(local folder)``): output shape, metric units, the intrinsics used, alignment to
the true depth (planted scale / shift recovered), its declaration as privileged, the errors without weights,
and an env episode with ``depth="hf"``."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("transformers")

import tiny_models  # noqa: E402
from helpers import DEPTH_H, DEPTH_K, DEPTH_W  # noqa: E402
from helpers import depth_observation as _obs  # noqa: E402
from helpers import privileged_depth as _priv  # noqa: E402
from rotenv.depth.align import fit_alignment  # noqa: E402
from rotenv.errors import InvalidConfigError, MissingWeightsError  # noqa: E402
from rotenv.observation import uses_privileged  # noqa: E402
from rotenv.registry import DEPTH_SOURCES  # noqa: E402


H, W, K = DEPTH_H, DEPTH_W, DEPTH_K


def _hf_reference(folder, obs, **extra):
    """The prediction computed with transformers directly (the documented inference recipe), on as many threads
    as the adapter's forward pass (``threads.pool(None)``): torch's sums differ in the last bit between thread
    counts."""
    import torch
    from transformers import AutoImageProcessor, AutoModelForDepthEstimation

    from rotenv import threads

    model = AutoModelForDepthEstimation.from_pretrained(folder).eval()
    proc = AutoImageProcessor.from_pretrained(folder)
    with threads.pool(None), torch.inference_mode():
        out = model(**proc(images=obs.rgb, return_tensors="pt", **extra))
    return proc.post_process_depth_estimation(out, target_sizes=[(H, W)])[0]["predicted_depth"].numpy()


def _check_backprojection(pm, K_used):
    """Points are the planar depth back-projected with K_used (pixel centres at integers)."""
    v, u = np.mgrid[0:H, 0:W]
    z = pm.points_cam[..., 2].astype(np.float64)
    ok = pm.valid
    assert ok.mean() > 0.9
    x_ref = (u - K_used[0, 2]) * z / K_used[0, 0]
    y_ref = (v - K_used[1, 2]) * z / K_used[1, 1]
    assert np.abs(pm.points_cam[..., 0][ok] - x_ref[ok]).max() < 1e-5 * z[ok].max()
    assert np.abs(pm.points_cam[..., 1][ok] - y_ref[ok]).max() < 1e-5 * z[ok].max()


@pytest.fixture(scope="module")
def hf_models(tmp_path_factory):
    root = tmp_path_factory.mktemp("hf")
    return {"da": tiny_models.depth_anything(root / "da"), "da_metric": tiny_models.depth_anything(root / "dam", metric=True),
            "dpt": tiny_models.dpt(root / "dpt"), "pda": tiny_models.prompt_depth_anything(root / "pda")}


def test_hf_relative_depth_anything_aligns_a_planted_disparity_map_exactly(hf_models):
    src = DEPTH_SOURCES.make("hf", model=str(hf_models["da"]))
    assert (src.output_kind, src.align, src.aligned_to_truth) == ("relative_disparity",) + ("disparity_affine",) * 2
    assert uses_privileged(src)  # alignment reads the true depth
    obs = _obs()
    q, K_used = src.predict(obs)
    assert q.shape == (H, W) and np.array_equal(K_used, K)
    assert np.array_equal(q.astype(np.float32), _hf_reference(hf_models["da"], obs))  # the model's own output
    assert q.std() > 1e-3 * q.mean() > 0  # not a constant: the fit below means something
    gt = 1.0 / (2.5 * q + 0.3)  # a planted affine map in disparity space (metres)
    a = fit_alignment(q, gt, "disparity_affine", pred_kind="disparity")
    assert abs(a.scale - 2.5) < 1e-9 * 2.5 and abs(a.shift - 0.3) < 1e-9
    pm = src(obs, np.random.default_rng(0), privileged=_priv(gt))
    assert pm.points_cam.shape == (H, W, 3) and pm.is_metric and pm.aligned_to_truth == "disparity_affine"
    assert np.abs(pm.depth_m[pm.valid] / gt[pm.valid] - 1).max() < 1e-6  # metres (float32 points)
    _check_backprojection(pm, K)
    with pytest.raises(ValueError, match="true depth"):
        src(obs, np.random.default_rng(0), privileged=None)


def test_hf_metric_depth_anything_is_metres_as_predicted_and_reads_no_truth(hf_models):
    src = DEPTH_SOURCES.make("hf", model=str(hf_models["da_metric"]))
    assert (src.output_kind, src.align, src.aligned_to_truth) == ("metric_depth", "none", "")
    assert not uses_privileged(src)
    obs = _obs()
    pm = src(obs, np.random.default_rng(0))
    ref = _hf_reference(hf_models["da_metric"], obs)
    assert pm.is_metric and pm.valid.all() and pm.aligned_to_truth == ""
    assert np.abs(pm.depth_m - ref).max() < 1e-6 * ref.max()  # metres as the model says (sigmoid * max_depth)
    assert 0 < pm.depth_m.min() and pm.depth_m.max() < 2.0 and pm.depth_m.std() > 1e-3
    assert np.array_equal(pm.K_used, K)
    _check_backprojection(pm, K)


def test_hf_dpt_relative_inverse_depth_with_scale_shift(hf_models):
    src = DEPTH_SOURCES.make("hf", model=str(hf_models["dpt"]), align="scale_shift")
    assert src.output_kind == "relative_disparity" and src.aligned_to_truth == "scale_shift"
    obs = _obs()
    q, _ = src.predict(obs)
    rel = 1.0 / q  # the relative depth the scale-shift fit works on
    gt = 1.7 * rel + 0.05
    pm = src(obs, np.random.default_rng(0), privileged=_priv(gt))
    a = fit_alignment(q, gt, "scale_shift", pred_kind="disparity")
    assert abs(a.scale - 1.7) < 1e-9 * 1.7 and abs(a.shift - 0.05) < 1e-9
    assert np.abs(pm.depth_m[pm.valid] / gt[pm.valid] - 1).max() < 1e-6 and pm.valid.mean() > 0.9


def test_hf_prompt_depth_anything_takes_the_measured_depth_as_prompt(hf_models):
    folder = hf_models["pda"]
    depth = np.full((H, W), 0.6, np.float32)
    depth[:, W // 2:] = 0.9
    depth[5:9, 5:9] = 0.0  # holes: filled with the nearest reading
    obs = _obs(depth_m=depth)
    src = DEPTH_SOURCES.make("hf", model=str(folder), prompt="observation")
    assert src.output_kind == "metric_depth" and not uses_privileged(src)
    pm = src(obs, np.random.default_rng(0))
    filled = depth.copy()
    filled[5:9, 5:9] = 0.6
    ref = _hf_reference(folder, obs, prompt_depth=filled, prompt_scale_to_meter=1.0)
    assert np.abs(pm.depth_m[pm.valid] - ref[pm.valid]).max() < 1e-6 and pm.valid.mean() > 0.9
    # no measured depth: the simulated sensor's depth from the truth is the prompt, so it reads privileged truth
    auto = DEPTH_SOURCES.make("hf", model=str(folder))
    assert uses_privileged(auto) and auto.aligned_to_truth == ""
    pm2 = auto(_obs(), np.random.default_rng(0), privileged=_priv(depth))
    assert pm2.is_metric and pm2.valid.mean() > 0.9
    with pytest.raises(ValueError, match="no measured depth"):
        src(_obs(), np.random.default_rng(0))


def test_hf_errors_name_the_model_the_extra_and_the_variable(tmp_path, hf_models):
    missing = tmp_path / "no_such_model"
    with pytest.raises(MissingWeightsError) as e:
        DEPTH_SOURCES.make("hf", model=str(missing), local_files_only=True)
    msg = str(e.value)
    assert str(missing) in msg and "rotenv[hf]" in msg and "ROTENV_HF_DEPTH_MODEL" in msg and "HF_HOME" in msg
    with pytest.raises(MissingWeightsError, match="depth-anything/not-cached-here"):
        DEPTH_SOURCES.make("hf", model="depth-anything/not-cached-here", local_files_only=True)
    import torch

    if not torch.cuda.is_available():
        with pytest.raises(InvalidConfigError, match="cuda"):
            DEPTH_SOURCES.make("hf", model=str(hf_models["da"]), device="cuda")
    with pytest.raises(InvalidConfigError, match="align"):
        DEPTH_SOURCES.make("hf", model=str(hf_models["da"]), align="affine")
    with pytest.raises(InvalidConfigError, match="Prompt Depth Anything"):
        DEPTH_SOURCES.make("hf", model=str(hf_models["da"]), prompt="sensor")


@pytest.mark.slow
def test_env_episode_with_hf_depth_records_the_alignment(hf_models):
    from helpers import axis_action, make_env

    from rotenv.io.records import rows_from_info

    env = make_env(depth="hf", depth_kwargs={"model": str(hf_models["da"])}, width=160, height=120)
    try:
        obs, info0 = env.reset(seed=0)
        _, _, _, _, info = env.step(axis_action("yaw", 10))
    finally:
        env.close()
    assert info0["depth_aligned_to_truth"] == info["depth_aligned_to_truth"] == "disparity_affine"
    assert obs["depth"].shape == (120, 160) and np.isfinite(info["abs_rel"])
    rows = rows_from_info(info, {"scene": "tabletop"})
    assert rows and all(r["depth_aligned_to_truth"] == "disparity_affine" for r in rows)
    # a source that does not align adds no such key
    env = make_env(depth="hf", depth_kwargs={"model": str(hf_models["da_metric"])}, width=160, height=120)
    try:
        _, info0 = env.reset(seed=0)
    finally:
        env.close()
    assert "depth_aligned_to_truth" not in info0
