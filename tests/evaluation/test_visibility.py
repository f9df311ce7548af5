"""The visibility filter (``rotenv.evaluation.visibility.mask_visibility``) on hand-built masks. The expected
verdicts are computed independently of the implementation:

* documented rule (``VisibilityConfig``): an object is visible iff it has >= ``min_pixels`` mask pixels and
  no mask pixel "within ``border_px`` of the image border", i.e. in rows/columns ``0..border_px`` (or the
  mirror ones) -- a pixel at distance ``d = min(r, c, H-1-r, W-1-c)`` from the border is truncated iff
  ``d <= border_px``;
* ``valid_px`` (synthesised views): pixels without source data act like the outside of the image. The
  outside of the image is at Chebyshev distance 1 from row/column 0, so the rule above reads "no mask pixel
  within Chebyshev distance ``border_px + 1`` of a pixel outside the shared field of view"; the brute-force
  reference below applies exactly that to the image padded with an invalid ring."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv.evaluation.visibility import VisibilityConfig, mask_visibility


H, W = 60, 80


def _square(r0: int, c0: int, size: int, ident: int = 1, shape=(H, W)) -> np.ndarray:
    inst = np.zeros(shape, dtype=np.int32)
    inst[r0 : r0 + size, c0 : c0 + size] = ident
    return inst


def _reference_visibility(instance, n_objects, min_pixels, border_px, valid_px=None):
    """Brute force: Chebyshev distance of every pixel to the nearest invalid pixel (outside the image counts
    as invalid), then the documented rule."""
    h, w = instance.shape
    valid = np.ones((h, w), bool) if valid_px is None else np.asarray(valid_px, bool)
    padded = np.zeros((h + 2, w + 2), bool)
    padded[1:-1, 1:-1] = valid
    bad_r, bad_c = np.nonzero(~padded)
    rr, cc = np.mgrid[0:h, 0:w]
    dist = np.full((h, w), np.inf)
    for r, c in zip(bad_r - 1, bad_c - 1):  # back to image coordinates (-1 .. h / w)
        dist = np.minimum(dist, np.maximum(np.abs(rr - r), np.abs(cc - c)))
    truncated_px = dist <= border_px + 1
    out = []
    for i in range(1, n_objects + 1):
        m = instance == i
        out.append(bool(m.sum() >= min_pixels and not (m & truncated_px).any()))
    return np.array(out)


# ------------------------------------------------------------------------------------------ image border
@pytest.mark.parametrize("border_px", [0, 2, 5])
@pytest.mark.parametrize("side", ["top", "bottom", "left", "right"])
def test_border_band_is_exactly_border_px_wide(border_px: int, side: str) -> None:
    """A 10x10 square whose nearest pixel is at distance d from one border: rejected iff d <= border_px."""
    cfg = VisibilityConfig(min_pixels=50, border_px=border_px)
    size = 10
    for d in range(0, border_px + 4):
        r0, c0 = (H - size) // 2, (W - size) // 2
        if side == "top":
            r0 = d
        elif side == "bottom":
            r0 = H - size - d
        elif side == "left":
            c0 = d
        else:
            c0 = W - size - d
        ok, reasons = mask_visibility(_square(r0, c0, size), 1, cfg)
        assert ok.shape == (1,) and ok.dtype == bool
        expect = d > border_px
        assert bool(ok[0]) == expect, (side, border_px, d, reasons)
        if expect:
            assert reasons == [""]
        else:
            assert "truncated" in reasons[0]


def test_object_partly_outside_the_image_is_rejected_despite_many_pixels() -> None:
    """A disk centred outside the image: what is left in the image is large but cut by the border."""
    rr, cc = np.mgrid[0:H, 0:W]
    inst = np.zeros((H, W), np.int32)
    inst[(rr - 30) ** 2 + (cc + 10) ** 2 <= 30 ** 2] = 1  # centre 10 px left of the image
    inst[(rr - 30) ** 2 + (cc - 55) ** 2 <= 12 ** 2] = 2  # fully inside
    assert (inst == 1).sum() > 500 and (inst == 1)[:, 0].any()
    ok, reasons = mask_visibility(inst, 2, VisibilityConfig(min_pixels=150, border_px=2))
    assert ok.tolist() == [False, True]
    assert "truncated" in reasons[0] and reasons[1] == ""


def test_single_pixel_on_the_border_truncates_a_large_object() -> None:
    inst = _square(20, 20, 20)
    cfg = VisibilityConfig(min_pixels=100, border_px=2)
    assert mask_visibility(inst, 1, cfg)[0].tolist() == [True]
    inst[H - 1, W - 1] = 1  # one stray pixel in the corner (e.g. a thin part of the object)
    assert mask_visibility(inst, 1, cfg)[0].tolist() == [False]


# ------------------------------------------------------------------------------------------ min pixels
def test_minimum_pixel_rule_is_inclusive() -> None:
    cfg = VisibilityConfig(min_pixels=150, border_px=2)
    inst = np.zeros((H, W), np.int32)
    inst[20:30, 10:25] = 1  # exactly 150 pixels
    inst[20:30, 40:55] = 2
    inst[29, 54] = 0  # 149 pixels
    assert (inst == 1).sum() == 150 and (inst == 2).sum() == 149
    ok, reasons = mask_visibility(inst, 3, cfg)  # object 3 is absent (fully occluded / out of view)
    assert ok.tolist() == [True, False, False]
    assert reasons[0] == ""
    assert "149" in reasons[1] and "150" in reasons[1]
    assert reasons[2].startswith("only 0 ")


def test_too_small_is_reported_before_truncation() -> None:
    """Both rules fail: the reason names the pixel count (the first rule of the two)."""
    inst = _square(0, 0, 5)
    ok, reasons = mask_visibility(inst, 1, VisibilityConfig(min_pixels=150, border_px=2))
    assert not ok[0] and reasons[0].startswith("only 25 mask pixels")


def test_ids_beyond_n_objects_and_background_are_ignored() -> None:
    inst = _square(20, 20, 15, ident=1)
    inst[0, :] = 7  # something else (another instance id, not one of the N objects) on the border
    ok, _ = mask_visibility(inst, 2, VisibilityConfig(min_pixels=100, border_px=2))
    assert ok.tolist() == [True, False]


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        VisibilityConfig(min_pixels=0)
    with pytest.raises(ValueError):
        VisibilityConfig(border_px=-1)
    VisibilityConfig(min_pixels=1, border_px=0)


# ------------------------------------------------------------------------------------------ valid_px
@pytest.mark.parametrize("border_px", [0, 2])
def test_invalid_stripe_acts_like_an_image_border(border_px: int) -> None:
    """Columns 0..19 have no source data: the shared field of view starts at column 20, so a square whose
    first column is 20 + d is rejected iff d <= border_px, exactly as at the real image border."""
    cfg = VisibilityConfig(min_pixels=50, border_px=border_px)
    valid = np.ones((H, W), bool)
    valid[:, :20] = False
    for d in range(0, border_px + 4):
        inst = _square(25, 20 + d, 10)
        ok, reasons = mask_visibility(inst, 1, cfg, valid)
        assert bool(ok[0]) == (d > border_px), (border_px, d, reasons)
        # without the valid mask the same square is far from any border
        assert mask_visibility(inst, 1, cfg)[0].tolist() == [True]


def test_object_over_pixels_without_source_data_is_rejected() -> None:
    """Pixels outside the shared FOV never make an object visible: a square lying on an invalid hole, with
    plenty of pixels, is rejected; one far from the hole is not affected by it."""
    valid = np.ones((H, W), bool)
    valid[25:35, 30:40] = False  # a hole in the middle (e.g. the rotated source does not cover it)
    inst = _square(22, 27, 16, ident=1)  # covers the hole
    inst[40:55, 60:75] = 2
    ok, reasons = mask_visibility(inst, 2, VisibilityConfig(min_pixels=100, border_px=2), valid)
    assert ok.tolist() == [False, True]
    assert "shared field of view" in reasons[0]


def test_all_valid_mask_equals_no_mask() -> None:
    rng = np.random.default_rng(0)
    inst = rng.integers(0, 4, size=(H, W)).astype(np.int32)
    inst[10:30, 10:30] = 4
    cfg = VisibilityConfig(min_pixels=100, border_px=2)
    a = mask_visibility(inst, 4, cfg)
    b = mask_visibility(inst, 4, cfg, np.ones((H, W), bool))
    assert a[0].tolist() == b[0].tolist() and a[1] == b[1]


def test_random_scenes_match_the_brute_force_rule() -> None:
    """Random rectangles and random invalid regions against the independent Chebyshev-distance reference."""
    rng = np.random.default_rng(42)
    n_checked = {True: 0, False: 0}
    for trial in range(60):
        n = int(rng.integers(1, 5))
        inst = np.zeros((H, W), np.int32)
        for i in range(1, n + 1):
            h, w = rng.integers(3, 25, size=2)
            r0, c0 = rng.integers(-5, H - 2), rng.integers(-5, W - 2)
            inst[max(r0, 0) : max(r0 + h, 0), max(c0, 0) : max(c0 + w, 0)] = i
        valid = None
        if trial % 2:
            valid = np.ones((H, W), bool)
            for _ in range(int(rng.integers(1, 3))):
                r, c = rng.integers(0, H), rng.integers(0, W)
                valid[r : r + int(rng.integers(1, 15)), c : c + int(rng.integers(1, 15))] = False
        cfg = VisibilityConfig(min_pixels=int(rng.integers(1, 120)), border_px=int(rng.integers(0, 4)))
        ok, reasons = mask_visibility(inst, n, cfg, valid)
        expect = _reference_visibility(inst, n, cfg.min_pixels, cfg.border_px, valid)
        assert ok.tolist() == expect.tolist(), (trial, cfg, reasons)
        assert all((r == "") == bool(v) for r, v in zip(reasons, ok))
        for v in expect:
            n_checked[bool(v)] += 1
    assert min(n_checked.values()) >= 20, n_checked  # both outcomes are exercised
