"""A frame folder's ``objects`` list is optional: absent, it is ``object_1`` .. ``object_k`` for the mask PNG's
ids 1..k (the largest id, gaps included); ``[]`` still means none, so a mask with ids and ``[]`` is refused."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from helpers import import_real_rgbd
from rotenv.io.frame_images import FrameFolderError
from rotenv.io.frames import read_frame_folder


@pytest.fixture
def folder(tmp_path):
    import_real_rgbd("tum_desk", tmp_path / "f")
    root = tmp_path / "f"
    mask = np.zeros((480, 640), np.uint16)
    mask[100:150, 200:260], mask[300:340, 400:420] = 1, 3  # ids 1 and 3, no 2
    cv2.imwrite(str(root / "mask/0000.png"), mask)
    return root, mask


def _set_objects(root, objects):
    d = json.loads((root / "frames.json").read_text())
    d["frames"][0].pop("objects", None)
    if objects is not None:
        d["frames"][0]["objects"] = objects
    (root / "frames.json").write_text(json.dumps(d))


def test_absent_objects_come_from_the_mask_ids(folder):
    root, mask = folder
    _set_objects(root, None)
    ff = read_frame_folder(root)
    assert [o.name for o in ff.entries[0].objects] == ["object_1", "object_2", "object_3"]
    fr = ff.load(0)
    assert np.array_equal(fr.instance, mask) and len(fr.objects) == 3


def test_an_empty_list_still_means_no_objects(folder):
    root, _ = folder
    _set_objects(root, [])
    with pytest.raises(FrameFolderError, match=r"instance ids must be in \[0, 0\]"):
        read_frame_folder(root).load(0)


def test_absent_objects_and_no_mask_file_is_one_clear_error(folder):
    root, _ = folder
    _set_objects(root, None)
    (root / "mask/0000.png").unlink()
    with pytest.raises(FrameFolderError, match=r"frames\[0\]\.mask \(no 'objects' given: made from its ids\): file .*"
                                               r"0000.png not found"):
        read_frame_folder(root)
