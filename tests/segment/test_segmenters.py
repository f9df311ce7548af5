"""The segmenter family (rotenv.registry.SEGMENTERS, entry-point group rotenv.segmenters): listed with the other
families, a registered plugin replaces the geometric segmenter in `rotenv frames masks` (its masks written, its
name and every option recorded in frames.json's source.masks), unknown names and bad options refused before
the folder is touched, and no folder mixing two segmenters' masks."""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from helpers import import_real_rgbd
from rotenv.cli.main import main
from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.io.frames import read_frame_folder
from rotenv.registry import SEGMENTERS, describe_all, format_listing
from rotenv.segment.frame_masks import make_frame_masks


@dataclass(frozen=True)
class BandsOptions:
    bands: int = 2


class Bands:
    """Horizontal bands of the pixels with depth, one mask each (a stand-in for a learned segmenter)."""

    options = BandsOptions

    def __init__(self, bands: int = 2) -> None:
        self.bands = bands

    def __call__(self, rgb, depth_m, K):
        v = np.arange(depth_m.shape[0])[:, None] * self.bands // depth_m.shape[0] + 1
        return np.where(depth_m > 0, v, 0)


@pytest.fixture
def bands_as_geometric():
    """`Bands` registered under the built-in's name; the entry points restored afterwards."""
    SEGMENTERS.register("geometric", Bands, source="tests")
    yield
    SEGMENTERS.unregister("geometric")
    SEGMENTERS.rescan()


@pytest.fixture
def folder(tmp_path):
    import_real_rgbd("tum_desk", tmp_path / "f")
    return tmp_path / "f"


def test_the_family_is_listed_with_its_built_ins(capsys):
    rows = [r for r in describe_all() if r["family"] == "segmenter"]
    assert {r["name"] for r in rows} >= {"geometric", "hf_mask"} and all(r["available"] for r in rows)
    assert "band_max_m" in dict(next(r for r in rows if r["name"] == "geometric")["options"])
    assert "segmenters (entry-point group rotenv.segmenters):" in format_listing(rows)
    assert main(["list", "--family", "segmenter"]) == 0
    out = capsys.readouterr().out
    assert "geometric" in out and "hf_mask" in out and "reconstructors (entry-point" not in out


def test_a_registered_plugin_replaces_the_geometric_segmenter(folder, bands_as_geometric, capsys):
    assert main(["frames", "masks", str(folder), "--segmenter-kwargs", '{"bands": 3}']) == 0
    assert "3 mask(s)" in capsys.readouterr().out
    fr = read_frame_folder(folder).load(0)
    v = np.arange(fr.depth_m.shape[0])[:, None] * 3 // fr.depth_m.shape[0] + 1
    assert np.array_equal(fr.instance, np.where(fr.depth_m > 0, v, 0)) and len(fr.objects) == 3
    masks = json.loads((folder / "frames.json").read_text())["source"]["masks"]
    assert masks == {"method": "geometric", "settings": {"bands": 3}, "edits": None}


def test_the_record_holds_every_option_with_its_default(folder):
    SEGMENTERS.register("bands", Bands, source="tests")
    try:
        make_frame_masks(folder, "bands")
    finally:
        SEGMENTERS.unregister("bands")
    assert json.loads((folder / "frames.json").read_text())["source"]["masks"]["settings"] == {"bands": 2}


def test_unknown_names_and_bad_options_are_refused_before_the_folder_is_touched(folder, capsys):
    index = (folder / "frames.json").read_text()
    with pytest.raises(UnknownNameError, match=r"unknown segmenter 'sam9'; known segmenters: .*geometric.*hf_mask"):
        make_frame_masks(folder, "sam9")
    assert main(["frames", "masks", str(folder), "--segmenter", "sam9"]) == 2
    assert "rotenv.segmenters" in capsys.readouterr().err  # where a third-party one registers
    with pytest.raises(InvalidConfigError, match=r"unknown keys \['band_max'\].*band_max_m"):
        make_frame_masks(folder, "geometric", {"band_max": 0.2})
    assert (folder / "frames.json").read_text() == index and not (folder / "mask_review").exists()


def test_two_segmenters_masks_are_not_mixed_in_one_folder(folder):
    import shutil

    d = json.loads((folder / "frames.json").read_text())
    shutil.copy(folder / "mask/0000.png", folder / "mask/0001.png")
    d["frames"].append(dict(d["frames"][0], id="0001", mask="mask/0001.png"))  # a second frame, same images
    d["frames"][0]["objects"] = [{"name": "object_1", "kind": "", "symmetry": ""}]  # masked before, by geometric
    d["source"] = dict(d.get("source") or {}, masks={"method": "geometric", "settings": {}, "edits": None})
    (folder / "frames.json").write_text(json.dumps(d))
    SEGMENTERS.register("bands", Bands, source="tests")
    try:
        with pytest.raises(InvalidConfigError, match=r"\['0000'\] have masks from segmenter 'geometric'.*--overwrite"):
            make_frame_masks(folder, "bands")
        assert make_frame_masks(folder, "bands", overwrite=True) == [("0000", 2), ("0001", 2)]
    finally:
        SEGMENTERS.unregister("bands")


def test_a_segmenter_returning_no_id_map_is_one_clear_error(folder):
    SEGMENTERS.register("floats", lambda: (lambda rgb, depth_m, K: depth_m), source="tests")
    try:
        with pytest.raises(InvalidConfigError, match=r"segmenter 'floats' on frame '0000': a segmenter must return "
                                                     r"\(H, W\) = \(480, 640\) non-negative integer ids, got shape "
                                                     r"\(480, 640\), dtype float32"):
            make_frame_masks(folder, "floats")
    finally:
        SEGMENTERS.unregister("floats")
