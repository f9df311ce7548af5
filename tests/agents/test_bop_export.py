"""rotenv.agents.bop_export: a sweep's views as a BOP scene, checked with an independent reader of the BOP
conventions written here (json + cv2 + trimesh only: mm units, row-wise cam_R_m2c, x_cam = R x_model + t,
depth_mm = png * depth_scale)."""
from __future__ import annotations

import json

import cv2
import numpy as np
import trimesh

from helpers import bop_scene_files


# measured on this export (seed 4, 4 objects, 6 images), worst object of all: 1.0 of the projected
# model points in `mask` or a pixel beside it (mask/ holds the pixels whose centres the silhouette covers:
# points on the outline round to a pixel just outside), 0.984 of the points the depth image sees in
# `mask_visib` (edge pixels of the renderer's segmentation)
MIN_IN_MASK = 0.99
MIN_VISIBLE_IN_MASK_VISIB = 0.95


def test_export_follows_the_bop_conventions(bop_export):
    d, cams, gts, infos, views = bop_scene_files(bop_export)
    models_info = json.loads((bop_export / "views" / "models" / "models_info.json").read_text())
    assert sorted(cams) == sorted(gts) == sorted(infos) == [str(i) for i in range(6)]  # reference + 5 views
    samples, worst_mask, worst_visib, world = {}, 1.0, 1.0, {}
    for im, objs in gts.items():
        cam = cams[im]
        K = np.asarray(cam["cam_K"], dtype=np.float64).reshape(3, 3)  # row-wise
        depth_mm = cv2.imread(str(d / "depth" / f"{int(im):06d}.png"), cv2.IMREAD_UNCHANGED).astype(np.float64) \
            * cam["depth_scale"]
        assert depth_mm.dtype == np.float64 and cv2.imread(str(d / "depth" / f"{int(im):06d}.png"),
                                                           cv2.IMREAD_UNCHANGED).dtype == np.uint16
        h, w = depth_mm.shape
        R_w2c = np.asarray(cam["cam_R_w2c"]).reshape(3, 3)
        t_w2c = np.asarray(cam["cam_t_w2c"])
        for gt_idx, o in enumerate(objs):
            oid = o["obj_id"]
            if oid not in samples:
                model = trimesh.load(bop_export / "views" / "models" / f"obj_{oid:06d}.ply", process=False)
                v = np.asarray(model.vertices)
                info = models_info[str(oid)]
                np.testing.assert_allclose([info["min_x"], info["min_y"], info["min_z"]], v.min(0), atol=1e-3)
                np.testing.assert_allclose([info["size_x"], info["size_y"], info["size_z"]], np.ptp(v, axis=0), atol=1e-3)
                assert max(info["size_x"], info["size_y"], info["size_z"]) <= info["diameter"] <= np.linalg.norm(np.ptp(v, 0)) + 1e-3
                assert 20 < info["diameter"] < 400  # mm: tabletop objects
                samples[oid] = trimesh.sample.sample_surface(model, 3000, seed=int(oid))[0]
            R = np.asarray(o["cam_R_m2c"]).reshape(3, 3)  # row-wise
            t = np.asarray(o["cam_t_m2c"])                 # mm
            x = samples[oid] @ R.T + t
            # the object does not move in the world between the views
            X_w = (x - t_w2c) @ R_w2c  # R_w2c^T (x - t)
            world.setdefault(oid, X_w)
            np.testing.assert_allclose(X_w, world[oid], atol=1e-3)
            uv = x[:, :2] / x[:, 2:] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
            px = np.round(uv).astype(int)
            inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
            stem = f"{int(im):06d}_{gt_idx:06d}.png"
            mask = cv2.imread(str(d / "mask" / stem), cv2.IMREAD_GRAYSCALE) > 127
            visib = cv2.imread(str(d / "mask_visib" / stem), cv2.IMREAD_GRAYSCALE) > 127
            gi = infos[im][gt_idx]
            # px_count_all counts the silhouette outside the image too (calc_gt_info.py's enlarged canvas)
            bx, by, bw, bh = gi["bbox_obj"]
            in_image = bx >= 0 and by >= 0 and bx + bw < w and by + bh < h
            assert gi["px_count_all"] >= mask.sum() and gi["px_count_visib"] == visib.sum()
            assert gi["px_count_all"] == mask.sum() or not in_image
            if inside.sum() < 100:
                continue
            p = px[inside]
            near_mask = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # outline points round out
            worst_mask = min(worst_mask, near_mask[p[:, 1], p[:, 0]].mean())
            # the points the depth image sees (within 3 mm) are the visible part: inside mask_visib
            seen = np.abs(depth_mm[p[:, 1], p[:, 0]] - x[inside, 2]) < 3.0
            if gi["px_count_visib"] >= 150:
                assert seen.sum() >= 50, (im, gt_idx)
                worst_visib = min(worst_visib, visib[p[seen, 1], p[seen, 0]].mean())
            assert (visib & ~mask).sum() <= 0.02 * max(1, visib.sum())
    assert worst_mask >= MIN_IN_MASK, worst_mask
    assert worst_visib >= MIN_VISIBLE_IN_MASK_VISIB, worst_visib
    # the rotation of each image relative to its reference
    ref = {o["obj_id"]: o for o in gts["0"]}
    for im, e in views["images"].items():
        Rcr = np.asarray(e["R_cur_ref"]).reshape(3, 3)
        for o in gts[im]:
            R0, t0 = np.asarray(ref[o["obj_id"]]["cam_R_m2c"]).reshape(3, 3), np.asarray(ref[o["obj_id"]]["cam_t_m2c"])
            np.testing.assert_allclose(np.asarray(o["cam_R_m2c"]).reshape(3, 3), Rcr @ R0, atol=1e-9)
            np.testing.assert_allclose(o["cam_t_m2c"], Rcr @ t0 + np.asarray(e["t_cur_ref"]), atol=1e-6)
        if e["axis"] == "roll":
            ang = np.degrees(np.arccos(np.clip((np.trace(Rcr) - 1) / 2, -1, 1)))
            assert abs(ang - abs(e["rpy_deg"][0])) < 1e-6
