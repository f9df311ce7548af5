"""Depth adapter ``moge`` on tiny random-weight checkpoints loaded through the adapter's own loading path:
the known field of view used (v2, metric), a relative prediction scaled to a planted truth (v1), and the
errors without weights."""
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


# ---------------------------------------------------------------- MoGe
@pytest.fixture(scope="module")
def moge_ckpts(tmp_path_factory):
    pytest.importorskip("moge")
    root = tmp_path_factory.mktemp("moge")
    return {"v2": tiny_models.moge(root / "v2" / "model.pt", "v2"), "v1": tiny_models.moge(root / "v1.pt", "v1")}


def _moge_reference(path, version, obs, fov_x):
    """MoGe's own output, from its own loader and ``infer`` (keyword arguments, no fp16 on CPU)."""
    import warnings
    from importlib import import_module

    import torch

    m = import_module(f"moge.model.{version}").MoGeModel.from_pretrained(str(path)).eval()
    img = torch.from_numpy(obs.rgb).permute(2, 0, 1).float() / 255
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="In CPU autocast")
        return {k: v.numpy() for k, v in m.infer(image=img, fov_x=fov_x, use_fp16=False).items()}


def test_moge_v2_metric_uses_the_known_fov_and_returns_its_points(moge_ckpts):
    path = moge_ckpts["v2"]
    src = DEPTH_SOURCES.make("moge", model=str(path.parent))  # a folder holding model.pt
    assert src.version == "v2" and src.is_metric and src.align == "none" and not uses_privileged(src)
    obs = _obs()
    pm = src(obs, np.random.default_rng(0))
    assert pm.points_cam.shape == (H, W, 3) and pm.is_metric and pm.valid.mean() > 0.9
    # the FOV passed is the observation's, so MoGe's intrinsics are K (principal point at the image centre)
    assert np.abs(pm.K_used - K).max() < 1e-3
    fov_x = np.degrees(2 * np.arctan(W / (2 * K[0, 0])))
    ref = _moge_reference(path, "v2", obs, fov_x)
    ok = pm.valid
    assert np.array_equal(ok, ref["mask"] & np.isfinite(ref["depth"]))
    # metres as MoGe returns them, and the same points as MoGe's (force_projection) from depth and K_used
    assert np.abs(pm.points_cam[ok] - ref["points"][ok]).max() < 1e-4 * np.abs(ref["points"][ok]).max()
    _check_backprojection(pm, pm.K_used)


def test_moge_v1_is_relative_and_scaled_to_a_planted_truth(moge_ckpts):
    src = DEPTH_SOURCES.make("moge", model=str(moge_ckpts["v1"]))
    assert src.version == "v1" and not src.is_metric and src.aligned_to_truth == "scale" and uses_privileged(src)
    obs = _obs()
    d = src.infer(obs)["depth"].astype(np.float64)
    gt = np.where(np.isfinite(d), 3.2 * d, 0.0)
    pm = src(obs, np.random.default_rng(0), privileged=_priv(gt))
    a = fit_alignment(np.where(np.isfinite(d), d, np.nan), gt, "scale")
    assert abs(a.scale - 3.2) < 1e-9 * 3.2
    ok = pm.valid
    assert ok.mean() > 0.9 and np.abs(pm.depth_m[ok] / gt[ok] - 1).max() < 1e-6
    est = DEPTH_SOURCES.make("moge", model=str(moge_ckpts["v1"]), fov="estimate", align="none")
    pm2 = est(obs, np.random.default_rng(0))
    assert not pm2.is_metric and pm2.aligned_to_truth == ""
    _check_backprojection(pm2, pm2.K_used)  # its own estimated intrinsics, in pixels


def test_moge_errors_name_the_path_extra_and_variable(tmp_path):
    pytest.importorskip("moge")
    with pytest.raises(MissingWeightsError) as e:
        DEPTH_SOURCES.make("moge", model=str(tmp_path / "missing.pt"))
    msg = str(e.value)
    assert "missing.pt" in msg and "ROTENV_MOGE_MODEL" in msg and "rotenv[moge]" in msg
    with pytest.raises(InvalidConfigError, match="fov"):
        DEPTH_SOURCES.make("moge", model=str(tmp_path / "missing.pt"), fov="guess")
