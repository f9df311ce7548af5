"""A BOP scene's ``scene_gt_coco.json``: its instance masks as COCO annotations for 2D detectors.

As bop_toolkit's ``scripts/calc_gt_coco.py`` (defaults: ``bbox_type="amodal"``, targets
``test_targets_bop19.json``) with ``bop_toolkit_lib/pycoco_utils.py``: one file per scene; images of the target
list only; per instance with a visible pixel an annotation whose ``segmentation`` is the uncompressed COCO RLE
of ``mask_visib`` (column-major runs, starting with the background run), ``area`` its pixel count, ``bbox``
the COCO box ``[x, y, w, h]`` of the in-image silhouette ``mask`` (``w = xmax - xmin + 1``: COCO's convention,
not ``misc.calc_2d_bbox``'s), ``category_id`` the ``obj_id`` and ``ignore`` = ``visib_fract < 0.1``.
Annotation ids count from 1 within a scene.
"""
from __future__ import annotations

import numpy as np


def mask_to_rle(mask: np.ndarray) -> dict:
    """Uncompressed COCO RLE of an (H, W) bool mask: ``{"counts": [...], "size": [H, W]}``, runs over the
    column-major pixels, the first run counting background (0 when the first pixel is set)."""
    m = np.asarray(mask, dtype=bool).ravel(order="F")
    counts: list[int] = []
    if m.size and m[0]:
        counts.append(0)
    if m.size:
        change = np.flatnonzero(np.concatenate(([True], m[:-1] != m[1:], [True])))
        counts.extend(np.diff(change).tolist())
    return {"counts": counts, "size": [int(s) for s in np.shape(mask)]}


def rle_to_mask(rle: dict) -> np.ndarray:
    """The (H, W) bool mask of an uncompressed COCO RLE."""
    h, w = rle["size"]
    flat = np.zeros(h * w, dtype=bool)
    pos, value = 0, False
    for n in rle["counts"]:
        flat[pos:pos + n] = value
        pos, value = pos + n, not value
    return flat.reshape((h, w), order="F")


def coco_bbox(mask: np.ndarray) -> list[int]:
    """COCO ``[x, y, w, h]`` of a non-empty mask, ``w = xmax - xmin + 1`` (``pycoco_utils.bbox_from_binary_mask``)."""
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


def scene_coco(images: list[dict], obj_ids: list[int], description: str) -> dict:
    """The ``scene_gt_coco.json`` of one scene. ``images``: per target image ``{"im_id", "file_name"
    (relative to the scene folder), "width", "height", "instances": [{"obj_id", "mask" (H, W) bool,
    "mask_visib" (H, W) bool, "visib_fract"}]}`` in ``gt_idx`` order."""
    out = {"info": {"description": description, "url": "https://github.com/thodan/bop_toolkit", "version": "0.1.0"},
           "licenses": [], "categories": [{"id": int(o), "name": str(o), "supercategory": "rotenv"} for o in obj_ids],
           "images": [], "annotations": []}
    ann_id = 1
    for im in images:
        out["images"].append({"id": int(im["im_id"]), "file_name": im["file_name"], "width": int(im["width"]),
                              "height": int(im["height"]), "license": 1, "coco_url": "", "flickr_url": ""})
        for inst in im["instances"]:
            visib, full = np.asarray(inst["mask_visib"], bool), np.asarray(inst["mask"], bool)
            if visib.sum() < 1 or full.sum() < 1:
                continue
            out["annotations"].append({"id": ann_id, "image_id": int(im["im_id"]), "category_id": int(inst["obj_id"]),
                                       "iscrowd": 0, "area": int(visib.sum()), "bbox": coco_bbox(full),
                                       "segmentation": mask_to_rle(visib), "width": int(visib.shape[1]),
                                       "height": int(visib.shape[0]), "ignore": bool(inst["visib_fract"] < 0.1)})
            ann_id += 1
    return out


__all__ = ["coco_bbox", "mask_to_rle", "rle_to_mask", "scene_coco"]
