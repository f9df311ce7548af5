"""Depth adapter ``da3`` (Depth Anything 3's bare network) on a random-weight ``da3-small`` saved as
``DepthAnything3.save_pretrained`` writes it and loaded through the adapter's own loading path (a local folder):
output shape and intrinsics, the prediction against the network called directly, a planted scale and shift
recovered, the metric preset's focal conversion, the errors without weights, and an env step with ``depth="da3"``."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("depth_anything_3")
pytest.importorskip("omegaconf")

import tiny_models  # noqa: E402
from helpers import privileged_depth as _priv  # noqa: E402
from rotenv.errors import (
    InvalidConfigError,  # noqa: E402
    MissingWeightsError,  # noqa: E402
)
from rotenv.observation import Observation, uses_privileged  # noqa: E402
from rotenv.registry import DEPTH_SOURCES  # noqa: E402

#: slow: a Depth Anything 3 network built and run
pytestmark = pytest.mark.slow

H, W = 120, 160
K = np.array([[150.0, 0.0, (W - 1) / 2], [0.0, 140.0, (H - 1) / 2], [0.0, 0.0, 1.0]])
RES = 112  # processing resolution of the tests: 112 x 84 px


@pytest.fixture(scope="module")
def da3_folder(tmp_path_factory):
    return tiny_models.da3(tmp_path_factory.mktemp("da3") / "da3-small")


@pytest.fixture(scope="module")
def src(da3_folder):
    return DEPTH_SOURCES.make("da3", model=str(da3_folder), process_res=RES, threads=1)


def _obs() -> Observation:
    rng = np.random.default_rng(7)
    rgb = (rng.random((H, W, 3)) * 255).astype(np.uint8)
    rgb[:, : W // 2] //= 3
    return Observation(rgb=rgb, instance=np.zeros((H, W), np.int32), K=K, n_objects=0)


def test_da3_loads_the_folder_and_matches_the_network_called_directly(src, da3_folder):
    import torch
    import torch.nn.functional as F
    from safetensors.torch import load_model

    from depth_anything_3.cfg import create_object, load_config
    from depth_anything_3.registry import MODEL_REGISTRY
    from depth_anything_3.utils.io.output_processor import OutputProcessor

    assert (src.model_name, src.output_kind, src.align) == ("da3-small", "relative_depth", "scale_shift")
    assert uses_privileged(src) and src.aligned_to_truth == "scale_shift"
    obs = _obs()
    pred, K_used = src.predict(obs)
    assert pred.shape == (H, W) and np.isfinite(pred).all() and (pred > 0).all()
    assert np.array_equal(K_used, K)
    # the reference: da3's network built and loaded independently, fed an independently preprocessed image
    net = create_object(load_config(MODEL_REGISTRY["da3-small"])).eval()
    holder = torch.nn.Module()
    holder.model = net
    load_model(holder, str(da3_folder / "model.safetensors"), strict=True)
    x = torch.from_numpy(obs.rgb).permute(2, 0, 1)[None].float() / 255
    x = F.interpolate(x, size=(84, 112), mode="bilinear", align_corners=False, antialias=True)
    mean, std = torch.tensor([0.485, 0.456, 0.406]), torch.tensor([0.229, 0.224, 0.225])
    x = (x - mean.view(1, 3, 1, 1)) / std.view(1, 3, 1, 1)
    with torch.inference_mode():
        ref = OutputProcessor()(net(x[None]))
    raw = src.raw(obs)
    assert raw.depth.shape == ref.depth.shape == (1, 84, 112) and not raw.is_metric  # {} (addict) or 0
    assert np.abs(raw.depth - ref.depth).max() <= 1e-5 * np.abs(ref.depth).max()
    up = F.interpolate(torch.from_numpy(ref.depth[None]), size=(H, W), mode="bilinear", align_corners=False)[0, 0]
    assert np.abs(pred - up.numpy()).max() <= 1e-5 * np.abs(pred).max()
    # a different seed is a different model: the comparison can fail
    other = DEPTH_SOURCES.make("da3", model=str(tiny_models.da3(da3_folder.parent / "seed1", seed=1)), process_res=RES)
    assert np.abs(other.predict(obs)[0] - pred).max() > 1e-3 * np.abs(pred).max()


def test_da3_alignment_recovers_a_planted_scale_and_shift(src):
    obs = _obs()
    pred, _ = src.predict(obs)
    gt = 0.37 * pred + 0.21
    pm = src(obs, np.random.default_rng(0), privileged=_priv(gt))
    assert pm.points_cam.shape == (H, W, 3) and pm.is_metric and pm.aligned_to_truth == "scale_shift"
    assert pm.valid.mean() > 0.99
    assert np.abs(pm.depth_m[pm.valid] / gt[pm.valid] - 1).max() < 1e-6
    # back-projected with the observation's K: x = (u - cx) z / fx
    v, u = 30, 100
    assert np.allclose(pm.points_cam[v, u], [(u - K[0, 2]) * gt[v, u] / K[0, 0], (v - K[1, 2]) * gt[v, u] / K[1, 1],
                                             gt[v, u]], rtol=1e-6)
    scale_only = DEPTH_SOURCES.make("da3", model=src.model_id, process_res=RES, align="scale")
    pm2 = scale_only(obs, np.random.default_rng(0), privileged=_priv(2.5 * pred))
    assert np.abs(pm2.depth_m[pm2.valid] / (2.5 * pred[pm2.valid]) - 1).max() < 1e-6
    with pytest.raises(ValueError, match="true depth"):
        src(obs, np.random.default_rng(0), privileged=None)


def test_da3_metric_preset_converts_with_the_known_focal(da3_folder, src):
    from rotenv.depth.da3 import output_kind_of, process_size

    assert output_kind_of("da3metric-large") == output_kind_of("da3nested-giant-large") == "metric_depth"
    assert output_kind_of("da3mono-large") == output_kind_of("da3-giant") == "relative_depth"
    assert process_size(120, 160, 112) == (84, 112) and process_size(480, 640, 504) == (378, 504)
    assert process_size(100, 1000, 504) == (56, 504)
    # da3metric-large is ViT-L (too big for a test): the small network under the metric preset's name checks
    # the conversion depth * focal / 300 with the observation's focal length at the processing resolution
    metric = DEPTH_SOURCES.make("da3", model=str(da3_folder), process_res=RES)
    metric.model_name, metric.output_kind = "da3metric-large", "metric_depth"
    metric.align, metric.aligned_to_truth = "none", ""
    obs = _obs()
    rel, _ = src.predict(obs)
    met, K_used = metric.predict(obs)
    f = 0.5 * (K[0, 0] * 112 / W + K[1, 1] * 84 / H)
    assert np.allclose(met, rel * f / 300.0, rtol=1e-6) and np.array_equal(K_used, K)
    pm = metric(obs, np.random.default_rng(0))
    assert pm.is_metric and pm.aligned_to_truth == "" and np.allclose(pm.depth_m, met, rtol=1e-6)


def test_da3_errors_name_the_model_the_extra_and_the_variable(tmp_path, da3_folder):
    missing = tmp_path / "no_such_model"
    with pytest.raises(MissingWeightsError) as e:
        DEPTH_SOURCES.make("da3", model=str(missing))
    msg = str(e.value)
    assert "local folder" in msg and str(missing) in msg and "rotenv[da3]" in msg and "ROTENV_DA3_MODEL" in msg and "depth-anything-3" in msg
    with pytest.raises(MissingWeightsError, match="hub id 'depth-anything/not-cached-here'"):
        DEPTH_SOURCES.make("da3", model="depth-anything/not-cached-here", local_files_only=True)
    bad = tmp_path / "wrong_preset"
    bad.mkdir()
    (bad / "config.json").write_text('{"model_name": "da3-base"}')  # ViT-B: the small weights do not fit
    (bad / "model.safetensors").write_bytes((da3_folder / "model.safetensors").read_bytes())
    with pytest.raises(MissingWeightsError, match="do not fit the preset 'da3-base'"):
        DEPTH_SOURCES.make("da3", model=str(bad))
    (bad / "config.json").write_text('{"model_name": "da3-tiny"}')
    with pytest.raises(InvalidConfigError, match="da3-tiny"):
        DEPTH_SOURCES.make("da3", model=str(bad))
    with pytest.raises(InvalidConfigError, match="align"):
        DEPTH_SOURCES.make("da3", model=str(da3_folder), align="affine")
    import torch

    if not torch.cuda.is_available():
        with pytest.raises(InvalidConfigError, match="cuda"):
            DEPTH_SOURCES.make("da3", model=str(da3_folder), device="cuda")


def test_env_step_with_da3_depth_records_the_alignment(da3_folder):
    from helpers import axis_action, make_env

    from rotenv.io.records import rows_from_info

    env = make_env(depth="da3", depth_kwargs={"model": str(da3_folder), "process_res": RES}, width=160, height=120)
    try:
        obs, info0 = env.reset(seed=0)
        _, _, _, _, info = env.step(axis_action("yaw", 10))
    finally:
        env.close()
    assert info0["depth_aligned_to_truth"] == info["depth_aligned_to_truth"] == "scale_shift"
    assert obs["depth"].shape == (120, 160) and np.isfinite(info["abs_rel"])
    rows = rows_from_info(info, {"scene": "tabletop"})
    assert rows and all(r["depth_aligned_to_truth"] == "scale_shift" for r in rows)
