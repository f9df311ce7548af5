"""Segmenter ``hf_mask`` (rotenv.segment.hf_mask): the class-agnostic reading of per-query classes and masks on
hand-made queries with a known answer, and the adapter on a tiny random-weight Mask2Former saved as a checkpoint
and loaded through the adapter's own path (objectness and mask probabilities as transformers computes them,
masks through `rotenv frames masks --segmenter hf_mask` with the options recorded, clear errors)."""
from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("transformers")

import tiny_models  # noqa: E402
from helpers import import_real_rgbd  # noqa: E402
from rotenv.cli.main import main  # noqa: E402
from rotenv.errors import InvalidConfigError, MissingWeightsError  # noqa: E402
from rotenv.io.frames import read_frame_folder  # noqa: E402
from rotenv.registry import SEGMENTERS  # noqa: E402
from rotenv.segment.hf_mask import HFMaskConfig, instances_from_queries  # noqa: E402


def _box(h, w, v0, v1, u0, u1, p=0.9):
    m = np.full((h, w), 0.1)
    m[v0:v1, u0:u1] = p
    return m


def test_queries_become_one_instance_map_by_score_whatever_their_class():
    h, w = 20, 30
    prob = np.stack([_box(h, w, 10, 18, 2, 10),           # lower-left object
                     _box(h, w, 2, 8, 15, 25),            # upper-right object
                     _box(h, w, 2, 8, 16, 25, p=0.8),     # a near-duplicate of it with a lower score
                     _box(h, w, 12, 16, 20, 28),          # an object the model is unsure of
                     np.full((h, w), 0.1)])               # a query without a mask
    objectness = np.array([0.9, 0.95, 0.9, 0.3, 0.99])
    inst = instances_from_queries(objectness, prob, HFMaskConfig(model="m", threshold=0.5, min_area_px=10))
    # numbered in reading order: the upper-right box is 1, the lower-left 2; the duplicate and the unsure go
    want = np.zeros((h, w), np.int32)
    want[2:8, 15:25], want[10:18, 2:10] = 1, 2
    assert np.array_equal(inst, want)
    # with a lower threshold the unsure one is kept; the duplicate still goes (0 of its pixels are its own)
    inst = instances_from_queries(objectness, prob, HFMaskConfig(model="m", threshold=0.2, min_area_px=10))
    assert inst.max() == 3 and (inst[12:16, 20:28] == 3).all()
    # a duplicate with most of its mask its own survives when overlap_fraction allows it
    prob[2] = _box(h, w, 2, 8, 20, 30, p=0.8)  # half of it under the upper-right object
    assert instances_from_queries(objectness, prob, HFMaskConfig(model="m", min_area_px=10)).max() == 2  # 0.8
    inst = instances_from_queries(objectness, prob, HFMaskConfig(model="m", threshold=0.5, min_area_px=10,
                                                                 overlap_fraction=0.4))
    assert inst.max() == 3 and (inst[2:8, 25:30] == 2).all()


def test_instances_are_numbered_as_the_geometric_segmenters():
    """Both segmenters number their instances in one reading order (rotenv.segment.numbering): rows in 8-pixel
    bands, then columns. Two objects whose centres are 3 rows apart in one band are numbered left to right (a
    rule on rounded rows would put the upper, right one first)."""
    h, w = 24, 60
    prob = np.stack([_box(h, w, 8, 13, 45, 56),    # centre row 10, column 50
                     _box(h, w, 11, 16, 15, 26)])  # centre row 13, column 20: the same 8-pixel band
    inst = instances_from_queries(np.array([0.9, 0.9]), prob, HFMaskConfig(model="m", min_area_px=10))
    assert inst[13, 20] == 1 and inst[10, 50] == 2, inst


@pytest.fixture(scope="module")
def m2f(tmp_path_factory):
    return tiny_models.mask2former(tmp_path_factory.mktemp("m2f") / "model")


def test_objectness_and_masks_are_the_models_own(m2f):
    import torch
    from transformers import AutoImageProcessor, AutoModelForUniversalSegmentation

    seg = SEGMENTERS.make("hf_mask", model=str(m2f), drop_labels=["dining table"])
    rgb = np.random.default_rng(0).integers(0, 256, (64, 96, 3), dtype=np.uint8)  # the processed size: no resize
    objectness, prob = seg.query_outputs(rgb)
    model = AutoModelForUniversalSegmentation.from_pretrained(m2f).eval()
    x = AutoImageProcessor.from_pretrained(m2f)(images=rgb, return_tensors="pt")
    assert tuple(x["pixel_values"].shape[-2:]) == (64, 96)
    with torch.inference_mode():
        out = model(pixel_values=x["pixel_values"])
    p = torch.softmax(out.class_queries_logits[0], -1).numpy()
    assert np.abs(objectness - (p[:, 0] + p[:, 1])).max() < 1e-5  # cup + box; not the table, not "no object"
    ref = torch.sigmoid(torch.nn.functional.interpolate(out.masks_queries_logits, size=(64, 96), mode="bilinear",
                                                        align_corners=False))[0].numpy()
    assert prob.shape == (8, 64, 96) and np.abs(prob - ref).max() < 1e-5
    assert prob.std() > 1e-3  # random masks that vary: the comparison means something


def test_masks_through_the_cli_with_the_options_recorded(m2f, tmp_path, capsys):
    import_real_rgbd("tum_desk", tmp_path / "f")
    kw = {"model": str(m2f), "threshold": 0.0, "min_area_px": 20}
    assert main(["frames", "masks", str(tmp_path / "f"), "--segmenter", "hf_mask",
                 "--segmenter-kwargs", json.dumps(kw)]) == 0
    fr = read_frame_folder(tmp_path / "f").load(0)
    k = len(fr.objects)
    assert k >= 1 and sorted(np.unique(fr.instance)) == list(range(k + 1))  # ids 1..k, each used
    assert min((fr.instance == i).sum() for i in range(1, k + 1)) >= 20
    masks = json.loads((tmp_path / "f/frames.json").read_text())["source"]["masks"]
    assert masks["method"] == "hf_mask" and masks["settings"]["model"] == str(m2f)
    assert masks["settings"]["threshold"] == 0.0 and masks["settings"]["mask_threshold"] == 0.5  # defaults too


def test_errors_without_a_model_or_with_a_bad_one(m2f, tmp_path):
    with pytest.raises(InvalidConfigError, match="needs model="):
        SEGMENTERS.make("hf_mask")
    with pytest.raises(MissingWeightsError, match="no model at"):
        SEGMENTERS.make("hf_mask", model=str(tmp_path / "none"), local_files_only=True)
    with pytest.raises(InvalidConfigError, match=r"drop_labels \['table'\] are not classes"):
        SEGMENTERS.make("hf_mask", model=str(m2f), drop_labels=["table"])


class _RedChannelModel:
    """A stand-in for the network with Mask2Former's output format whose every query's mask logits are the
    processed image's normalised red channel at a quarter of its resolution (as Mask2Former's masks are), so that
    the mask in image pixels is known: where the image is red."""

    def __call__(self, pixel_values):
        import types

        import torch

        logits = 10 * torch.nn.functional.avg_pool2d(pixel_values[:, :1], 4)
        return types.SimpleNamespace(class_queries_logits=torch.zeros(1, 8, 4),
                                     masks_queries_logits=logits.repeat(1, 8, 1, 1))


@pytest.mark.parametrize("pad", [False, True], ids=["stretched", "padded"])
@pytest.mark.parametrize("shape", [(50, 70), (120, 100), (480, 640)])
def test_masks_land_on_the_image_pixels_through_resize_and_padding(m2f, tmp_path, shape, pad):
    """The processor resizes the image to sides of multiples of 32 (stretching it) and, with ``pad_size``, pads it
    on the bottom and right; the masks come back on the image's own pixels: the red box's mask is the box within
    half a mask-logit cell on every side (the logits are at a quarter of the processed size: 30 x 26.7 image
    pixels a cell at 480 x 640; the edges were seen off by at most 0.16 of a cell)."""
    from transformers import AutoImageProcessor, Mask2FormerImageProcessorPil

    model = m2f
    if pad:
        model = tmp_path / "padded"
        AutoImageProcessor.from_pretrained(m2f).save_pretrained(model)
        for f in m2f.iterdir():
            if not (model / f.name).exists():
                (model / f.name).symlink_to(f)
        Mask2FormerImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 128}, size_divisor=32,
                                     pad_size={"height": 128, "width": 128}).save_pretrained(model)
    seg = SEGMENTERS.make("hf_mask", model=str(model))
    x = seg.processor(images=np.zeros(shape + (3,), np.uint8), return_tensors="pt")
    assert (tuple(x["pixel_values"].shape[-2:]) == (128, 128)) == pad  # the padding is really there
    seg.model = _RedChannelModel()
    H, W = shape
    v0, v1, u0, u1 = H // 5, 3 * H // 4, W // 3, 9 * W // 10
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[v0:v1, u0:u1, 0] = 255
    _, prob = seg.query_outputs(rgb)
    assert prob.shape == (8, H, W)
    rows, cols = np.nonzero((prob[0] > 0.5).any(1))[0], np.nonzero((prob[0] > 0.5).any(0))[0]
    edges = np.array([rows.min(), rows.max() + 1, cols.min(), cols.max() + 1])
    valid = x["pixel_mask"][0].numpy()
    cell = np.array([H / (valid.any(1).sum() / 4)] * 2 + [W / (valid.any(0).sum() / 4)] * 2)  # image px a cell
    err = np.abs(edges - [v0, v1, u0, u1]) / cell
    assert err.max() <= 0.5, (edges, [v0, v1, u0, u1], err)
