"""rotenv.depth.adapter: the depth adapters' shared helpers (the alignment a prediction kind gets, true
depth only with ground truth, the torch device) and the adapters' option checks."""
from __future__ import annotations

import pytest

from rotenv.depth import adapter as depth_base
from rotenv.depth import hf as hf_depth
from rotenv.depth import moge
from rotenv.errors import InvalidConfigError


def test_resolve_align_follows_the_prediction_kind() -> None:
    assert depth_base.resolve_align("auto", "metric_depth") == "none"
    assert depth_base.resolve_align("auto", "relative_depth") == "scale_shift"
    assert depth_base.resolve_align("auto", "relative_depth", relative_default="scale") == "scale"
    assert depth_base.resolve_align("auto", "relative_disparity") == "disparity_affine"
    assert depth_base.resolve_align("scale", "metric_depth") == "scale"  # an explicit mode wins
    with pytest.raises(Exception, match="bogus"):
        depth_base.resolve_align("bogus", "metric_depth")


def test_true_depth_is_refused_without_ground_truth() -> None:
    with pytest.raises(ValueError, match="align='none'"):
        depth_base.true_depth(None, "depth='hf'", "aligns its prediction to", "use align='none'")
    with pytest.raises(InvalidConfigError, match="not a torch device"):
        depth_base.torch_device("not-a-device", "depth='hf'")


def test_adapter_options_are_checked_when_built() -> None:
    assert hf_depth.HFDepthConfig().align == "auto" and moge.MoGeConfig().device == "cpu"
    for cls in (hf_depth.HFDepthConfig, moge.MoGeConfig):
        with pytest.raises((InvalidConfigError, ValueError)):
            cls(align="sideways")
