"""`rotenv frames masks`'s edits file (rotenv.segment.frame_masks): merges and drops applied, the rest renumbered
in order, bad edits one clear error; a rerun with an edit on a real frame applies it."""
from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import import_real_rgbd
from rotenv.io.frame_images import FrameFolderError
from rotenv.io.frames import read_frame_folder
from rotenv.segment.frame_masks import EDITS_FILE, apply_edits, make_frame_masks, read_edits


def test_edits_merge_drop_and_renumber():
    inst = np.array([[1, 1, 2, 3], [4, 4, 5, 0]])
    out = apply_edits(inst, {"merge": [[1, 2]], "drop": [4]}, "t")
    # 1 takes 2's pixels, 4 goes, 3 and 5 become 2 and 3
    assert out.tolist() == [[1, 1, 1, 2], [0, 0, 3, 0]]
    with pytest.raises(FrameFolderError, match="drop 9: the frame has masks 1..5"):
        apply_edits(inst, {"drop": [9]}, "t")


def test_a_bad_edits_file_is_one_clear_error(tmp_path):
    (tmp_path / EDITS_FILE).write_text(json.dumps({"0000": {"drop": [0]}}))
    with pytest.raises(FrameFolderError, match=r"drop: expected a list of mask ids >= 1, got \[0\]"):
        read_edits(tmp_path)


@pytest.mark.slow
def test_a_rerun_applies_the_edits(tmp_path):
    import_real_rgbd("graspnet_kinect", tmp_path / "f")
    (k, n), = make_frame_masks(tmp_path / "f")
    before = read_frame_folder(tmp_path / "f").load(0).instance
    (tmp_path / "f" / EDITS_FILE).write_text(json.dumps({k: {"drop": [n], "merge": [[1, 2]]}}))
    (_, m), = make_frame_masks(tmp_path / "f", overwrite=True)
    after = read_frame_folder(tmp_path / "f").load(0)
    assert m == n - 2 and len(after.objects) == m
    assert ((after.instance == 1) == ((before == 1) | (before == 2))).all() and not after.instance[before == n].any()
    assert json.loads((tmp_path / "f/frames.json").read_text())["source"]["masks"]["edits"] == EDITS_FILE
