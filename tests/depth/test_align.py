"""rotenv.depth.align: least-squares alignment recovers planted scales, shifts and disparity affine maps
exactly, agrees with an independent fit (numpy.polyfit) on noisy data, and refuses degenerate input."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv.errors import InvalidConfigError
from rotenv.depth.align import align_depth, apply_alignment, fit_alignment


def _depth(seed: int = 0, shape=(48, 64)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.3, 1.5, shape)
    z[rng.random(shape) < 0.1] = 0.0  # pixels without a true depth
    return z


def test_planted_scale_is_recovered_exactly():
    z = _depth()
    pred = np.where(z > 0, z / 2.7, 5.0)  # where z is 0 the prediction is anything: it must be ignored
    d, a = align_depth(pred, z, "scale")
    assert a.mode == "scale" and a.n_pixels == int((z > 0).sum())
    assert abs(a.scale - 2.7) < 1e-12 * 2.7 and a.shift == 0.0
    ok = z > 0
    assert np.abs(d[ok] / z[ok] - 1).max() < 1e-12


def test_planted_scale_and_shift_are_recovered_exactly():
    z = _depth(1)
    pred = (z - 0.25) / 1.9
    d, a = align_depth(pred, z, "scale_shift")
    assert abs(a.scale - 1.9) < 1e-9 * 1.9 and abs(a.shift - 0.25) < 1e-9
    ok = z > 0
    assert np.abs(d[ok] / z[ok] - 1).max() < 1e-9


def test_planted_disparity_affine_is_recovered_exactly_and_inverts():
    z = _depth(2)
    s, b = 3.5, -0.4
    disp = np.where(z > 0, (1.0 / np.where(z > 0, z, 1.0) - b) / s, 0.0)  # 1/z = s q + b
    d, a = align_depth(disp, z, "disparity_affine", pred_kind="disparity")
    assert abs(a.scale - s) < 1e-9 * s and abs(a.shift - b) < 1e-9
    ok = z > 0
    assert np.abs(d[ok] / z[ok] - 1).max() < 1e-9
    # the same planted map given as relative depth (its reciprocal) is fitted in disparity space too
    rel_depth = np.where(disp > 0, 1.0 / np.where(disp > 0, disp, 1.0), np.nan)
    d2, a2 = align_depth(rel_depth, z, "disparity_affine", pred_kind="depth")
    assert abs(a2.scale - s) < 1e-9 * s and abs(a2.shift - b) < 1e-9


def test_disparity_prediction_scaled_in_depth_space():
    z = _depth(3)
    disp = np.where(z > 0, 1.0 / (np.where(z > 0, z, 1.0) / 4.0), 0.0)  # relative depth z / 4
    _, a = align_depth(disp, z, "scale", pred_kind="disparity")
    assert abs(a.scale - 4.0) < 1e-12 * 4.0


def test_noisy_fit_matches_an_independent_least_squares_fit():
    rng = np.random.default_rng(4)
    z = _depth(4)
    pred = (z - 0.1) / 1.3 + rng.normal(0, 0.02, z.shape)
    a = fit_alignment(pred, z, "scale_shift")
    ok = z > 0
    s_ref, b_ref = np.polyfit(pred[ok], z[ok], 1)
    assert abs(a.scale - s_ref) < 1e-9 * abs(s_ref) and abs(a.shift - b_ref) < 1e-9
    a1 = fit_alignment(pred, z, "scale")
    # scale-only normal equation: the residual is orthogonal to the prediction
    r = z[ok] - a1.scale * pred[ok]
    assert abs(r @ pred[ok]) < 1e-9 * np.abs(pred[ok]).sum()
    qa = fit_alignment(1 / np.where(pred > 0, pred, np.nan), z, "disparity_affine", pred_kind="disparity")
    keep = ok & (pred > 0)
    s2, b2 = np.polyfit(1 / pred[keep], 1 / z[keep], 1)  # the fit in disparity space, independently
    assert abs(qa.scale - s2) < 1e-9 * abs(s2) and abs(qa.shift - b2) < 1e-9 * max(1.0, abs(b2))


def test_valid_mask_and_invalid_results():
    z = _depth(5)
    pred = z.copy()
    pred[:10] = 100.0  # outliers, masked out by valid
    valid = np.ones_like(z, bool)
    valid[:10] = False
    a = fit_alignment(pred, z, "scale", valid=valid)
    assert abs(a.scale - 1.0) < 1e-12
    # a disparity affine map that goes non-positive gives invalid (NaN) depth there, never a negative one
    q = np.linspace(-1, 1, 12).reshape(3, 4)
    from rotenv.depth.align import Alignment

    d = apply_alignment(q, Alignment("disparity_affine", 1.0, 0.0), pred_kind="disparity")
    assert np.isnan(d[q <= 0]).all() and (d[q > 0] > 0).all()


def test_degenerate_and_bad_input_is_refused():
    z = _depth(6)
    with pytest.raises(ValueError, match="constant"):
        fit_alignment(np.full_like(z, 2.0), z, "scale_shift")
    with pytest.raises(ValueError, match="0 pixels"):
        fit_alignment(np.full_like(z, np.nan), z, "scale")
    with pytest.raises(InvalidConfigError, match="'scale_shift'"):
        fit_alignment(z, z, "affine")
    with pytest.raises(ValueError, match="shape"):
        fit_alignment(z[:5], z, "scale")
    assert fit_alignment(z, z, "none").mode == "none"
