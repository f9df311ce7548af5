"""rotenv.io.bop_coco: COCO's uncompressed RLE (column-major runs, background first) against a naive loop,
and COCO boxes (w = xmax - xmin + 1)."""
from __future__ import annotations

import numpy as np

from rotenv.io.bop_coco import coco_bbox, mask_to_rle, rle_to_mask, scene_coco


def _naive_rle(mask):
    runs, cur, n = [], False, 0
    for x in mask.T.reshape(-1):  # column by column
        if bool(x) != cur:
            runs.append(n)
            cur, n = bool(x), 0
        n += 1
    runs.append(n)
    return runs


def test_rle_round_trip_and_naive_runs():
    rng = np.random.default_rng(0)
    for _ in range(20):
        m = rng.random((7, 9)) < rng.uniform(0.1, 0.9)
        rle = mask_to_rle(m)
        assert rle["counts"] == _naive_rle(m) and rle["size"] == [7, 9]
        np.testing.assert_array_equal(rle_to_mask(rle), m)
    m = np.zeros((3, 4), bool)
    m[0, 0] = True
    assert mask_to_rle(m)["counts"][:2] == [0, 1]  # set first pixel: an empty background run first
    m = np.zeros((5, 6), bool)
    m[1:3, 2:5] = True
    assert coco_bbox(m) == [2, 1, 3, 2]
    c = scene_coco([{"im_id": 3, "file_name": "rgb/000003.png", "width": 6, "height": 5,
                     "instances": [{"obj_id": 7, "mask": m, "mask_visib": m, "visib_fract": 0.05},
                                   {"obj_id": 8, "mask": m, "mask_visib": np.zeros_like(m), "visib_fract": 0.0}]}],
                   [7, 8], "t")
    assert len(c["annotations"]) == 1 and c["annotations"][0]["ignore"] is True and c["annotations"][0]["id"] == 1
