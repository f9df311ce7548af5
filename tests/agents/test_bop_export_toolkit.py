"""rotenv export read as BOP's toolkit reads it, with an independent reader written here (json, cv2, a PLY
parser of its own, a ray caster of its own): file names and padding, field names and dtypes, and the
conventions of issue 22 -- boxes as ``misc.calc_2d_bbox``, empty boxes ``[-1]*4``, the whole silhouette
counted on ``calc_gt_info.py``'s enlarged canvas, masks at pixel centres, PLY models with vertex normals and
``models_eval/``, the root files (``camera.json``, ``test_targets_bop19.json``, ``dataset_info.md``) and
``scene_gt_coco.json`` (``calc_gt_coco.py``)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from helpers import SMALL
from rotenv.agents.bop_export import export_bop
from rotenv.agents.sweep import SweepConfig
from rotenv.io.bop import gt_info_entry

# measured on this export (seed 4, 4 objects, 6 images, 24 instances, 2 cut by the border): the exported masks
# equal the ray-cast pixel-centre silhouettes exactly (0 px differ; 2 allowed for a centre on an edge); the
# renderer's segmentation lies inside mask/ but for at most 1 px; the 11 unoccluded instances inside the
# image have visib_fract >= 0.99968 (1 px of the renderer's segmentation off; BOP's depth test gives 1.0)
MAX_PX_DIFF = 2
MIN_UNOCCLUDED_VISIB = 0.999


@pytest.fixture(scope="module")
def export(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bop_tk") / "views"
    cfg = SweepConfig(axes=("roll",), step_deg=15.0, seeds=(4,),
                      env_kwargs={**SMALL, "num_objects": 4, "reconstructor": "oracle"})
    export_bop(cfg, root, progress=False)
    return root


def _json(p: Path):
    return json.loads(p.read_text())


def read_ply(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(header lines, vertex rows (V, n_props), faces (F, 3)) of an ASCII PLY with triangles."""
    lines = path.read_text().splitlines()
    end = lines.index("end_header")
    header = lines[:end + 1]
    n_v = int(next(h for h in header if h.startswith("element vertex")).split()[-1])
    n_f = int(next(h for h in header if h.startswith("element face")).split()[-1])
    rows = np.array([[float(x) for x in ln.split()] for ln in lines[end + 1:end + 1 + n_v]])
    faces = np.array([[int(x) for x in ln.split()] for ln in lines[end + 1 + n_v:end + 1 + n_v + n_f]])
    assert np.all(faces[:, 0] == 3)
    return header, rows, faces[:, 1:]


def toolkit_bbox(ys: np.ndarray, xs: np.ndarray) -> list[int]:
    """bop_toolkit_lib/misc.py calc_2d_bbox: [xmin, ymin, xmax - xmin, ymax - ymin]."""
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def ray_cast_silhouette(V: np.ndarray, F: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, int, int]:
    """The pixels whose centre rays (K^-1 [u, v, 1], pixel centres at integer (u, v)) hit the mesh
    (Moller-Trumbore), over the projected vertices' box, which may extend past the image: (mask, u0, v0)."""
    uv = (V[:, :2] / V[:, 2:]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    u0, v0 = np.floor(uv.min(0)).astype(int) - 1
    u1, v1 = np.ceil(uv.max(0)).astype(int) + 1
    vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    d = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones(uu.shape)], -1).reshape(-1, 3)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = b - a, c - a
    hit = np.zeros(len(d), bool)
    for i in range(0, len(d), 1500):
        D = d[i:i + 1500, None, :]
        p = np.cross(D, e2[None])
        det = np.einsum("tk,rtk->rt", e1, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = -a[None]
            bu = np.einsum("rtk,rtk->rt", np.broadcast_to(s, p.shape), p) * inv
            q = np.cross(np.broadcast_to(s, p.shape), e1[None])
            bv = np.einsum("rtk,rtk->rt", np.broadcast_to(D, q.shape), q) * inv
            t = np.einsum("tk,rtk->rt", e2, q) * inv
        ok = (np.abs(det) > 1e-12) & (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (t > 0)
        hit[i:i + 1500] = ok.any(axis=1)
    return hit.reshape(uu.shape), int(u0), int(v0)


def test_files_fields_dtypes_and_padding(export):
    d = export / "test" / "000000"
    assert sorted(p.name for p in (export / "test").iterdir()) == ["000000"]
    for sub, pat in (("rgb", r"\d{6}\.png"), ("depth", r"\d{6}\.png"), ("mask", r"\d{6}_\d{6}\.png"),
                     ("mask_visib", r"\d{6}_\d{6}\.png")):
        names = sorted(p.name for p in (d / sub).iterdir())
        assert names and all(re.fullmatch(pat, n) for n in names), (sub, names[:3])
    assert sorted(p.name for p in (d / "rgb").iterdir()) == [f"{i:06d}.png" for i in range(6)]
    cams, gts, infos = (_json(d / f) for f in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"))
    assert sorted(cams, key=int) == sorted(gts, key=int) == sorted(infos, key=int) == [str(i) for i in range(6)]
    for im in cams:
        c = cams[im]
        assert set(c) == {"cam_K", "depth_scale", "cam_R_w2c", "cam_t_w2c"}
        assert len(c["cam_K"]) == 9 and len(c["cam_R_w2c"]) == 9 and len(c["cam_t_w2c"]) == 3
        assert isinstance(c["depth_scale"], float)
        rgb = cv2.imread(str(d / "rgb" / f"{int(im):06d}.png"), cv2.IMREAD_UNCHANGED)
        depth = cv2.imread(str(d / "depth" / f"{int(im):06d}.png"), cv2.IMREAD_UNCHANGED)
        assert rgb.dtype == np.uint8 and rgb.shape == (240, 320, 3)
        assert depth.dtype == np.uint16 and depth.shape == (240, 320)
        for j, (g, gi) in enumerate(zip(gts[im], infos[im], strict=True)):
            assert set(g) == {"obj_id", "cam_R_m2c", "cam_t_m2c"} and isinstance(g["obj_id"], int)
            assert len(g["cam_R_m2c"]) == 9 and len(g["cam_t_m2c"]) == 3
            assert set(gi) == {"bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib",
                               "visib_fract"}
            assert all(isinstance(x, int) for x in gi["bbox_obj"] + gi["bbox_visib"])
            assert all(isinstance(gi[k], int) for k in ("px_count_all", "px_count_valid", "px_count_visib"))
            assert isinstance(gi["visib_fract"], float) and 0.0 <= gi["visib_fract"] <= 1.0
            for sub in ("mask", "mask_visib"):
                m = cv2.imread(str(d / sub / f"{int(im):06d}_{j:06d}.png"), cv2.IMREAD_UNCHANGED)
                assert m.dtype == np.uint8 and m.shape == (240, 320) and set(np.unique(m)) <= {0, 255}
    info = _json(export / "models" / "models_info.json")
    assert sorted(p.name for p in (export / "models").iterdir()) == \
        ["models_info.json"] + [f"obj_{int(k):06d}.ply" for k in sorted(info, key=int)]
    for e in info.values():
        assert {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"} <= set(e)
        for s in e.get("symmetries_discrete", []):
            assert len(s) == 16 and s[12:] == [0.0, 0.0, 0.0, 1.0]


def test_gt_info_is_calc_gt_info_of_the_pixel_centre_silhouette(export):
    # items 1, 3 and 4 of issue 22: toolkit boxes, the whole silhouette counted, masks at pixel centres
    d = export / "test" / "000000"
    cams, gts, infos = (_json(d / f) for f in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"))
    models = {}
    n_cut = worst_diff = 0
    unoccluded = []
    for im in gts:
        K = np.asarray(cams[im]["cam_K"]).reshape(3, 3)
        depth = cv2.imread(str(d / "depth" / f"{int(im):06d}.png"), cv2.IMREAD_UNCHANGED)
        masks = [cv2.imread(str(d / "mask" / f"{int(im):06d}_{j:06d}.png"), 0) > 0 for j in range(len(gts[im]))]
        for j, g in enumerate(gts[im]):
            oid = g["obj_id"]
            if oid not in models:
                _, rows, faces = read_ply(export / "models" / f"obj_{oid:06d}.ply")
                models[oid] = (rows[:, :3], faces)
            V = models[oid][0] @ np.asarray(g["cam_R_m2c"]).reshape(3, 3).T + np.asarray(g["cam_t_m2c"])
            full, u0, v0 = ray_cast_silhouette(V, models[oid][1], K)
            gi = infos[im][j]
            visib = cv2.imread(str(d / "mask_visib" / f"{int(im):06d}_{j:06d}.png"), 0) > 0
            # the in-image part of the full silhouette is mask/
            in_img = np.zeros((240, 320), bool)
            ys, xs = np.nonzero(full)
            ys, xs = ys + v0, xs + u0
            keep = (xs >= 0) & (xs < 320) & (ys >= 0) & (ys < 240)
            in_img[ys[keep], xs[keep]] = True
            diff = int((in_img ^ masks[j]).sum())
            worst_diff = max(worst_diff, diff)
            assert diff <= MAX_PX_DIFF, (im, j, diff)
            assert abs(gi["px_count_all"] - int(full.sum())) <= MAX_PX_DIFF
            assert gi["px_count_visib"] == int(visib.sum())
            assert gi["px_count_valid"] == int((masks[j] & (depth > 0)).sum())
            assert gi["visib_fract"] == pytest.approx(gi["px_count_visib"] / gi["px_count_all"], rel=1e-12)
            if gi["px_count_visib"]:
                assert gi["bbox_obj"] == toolkit_bbox(ys, xs)  # unclipped, width xmax - xmin
                assert gi["bbox_visib"] == toolkit_bbox(*np.nonzero(visib))
            else:
                assert gi["bbox_obj"] == gi["bbox_visib"] == [-1, -1, -1, -1]
            if not keep.all():  # cut by the image border: counted outside too
                n_cut += 1
                assert gi["px_count_all"] > masks[j].sum()
                x, y, w, h = gi["bbox_obj"]
                assert x < 0 or y < 0 or x + w > 319 or y + h > 239
            assert (visib & ~masks[j]).sum() <= 1
            others = np.any([m for k, m in enumerate(masks) if k != j], axis=0)
            if keep.all() and not (masks[j] & others).any():
                unoccluded.append(gi["visib_fract"])
    assert n_cut >= 1 and len(unoccluded) >= 5
    assert min(unoccluded) >= MIN_UNOCCLUDED_VISIB, min(unoccluded)
    assert worst_diff <= MAX_PX_DIFF


def test_empty_boxes_are_the_toolkits():
    # item 2: nothing visible -> [-1, -1, -1, -1] for both boxes (calc_gt_info.py), the counts still counted
    large = np.zeros((30, 30), bool)
    large[12:15, 12:16] = True  # in the middle third: the image
    e = gt_info_entry(large, np.zeros((10, 10), bool), np.ones((10, 10)))
    assert e["bbox_obj"] == e["bbox_visib"] == [-1, -1, -1, -1]
    assert e["px_count_all"] == 12 and e["px_count_visib"] == 0 and e["visib_fract"] == 0.0
    e = gt_info_entry(large, large[10:20, 10:20], np.ones((10, 10)))
    assert e["bbox_obj"] == e["bbox_visib"] == [2, 2, 3, 2] and e["visib_fract"] == 1.0


def test_models_are_ascii_ply_with_vertex_normals_and_have_an_eval_set(export):
    # item 5
    info = _json(export / "models" / "models_info.json")
    assert _json(export / "models_eval" / "models_info.json") == info
    for k, e in info.items():
        header, rows, faces = read_ply(export / "models" / f"obj_{int(k):06d}.ply")
        assert header[:2] == ["ply", "format ascii 1.0"]
        assert [h for h in header if h.startswith("property")] == [
            "property float x", "property float y", "property float z", "property float nx", "property float ny",
            "property float nz", "property list uchar int vertex_indices"]
        v, n = rows[:, :3], rows[:, 3:6]
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-8)
        # angle-weighted face normals (the format document's MeshLab normals), as trimesh computes them
        ref = trimesh.Trimesh(v, faces, process=False).vertex_normals
        np.testing.assert_allclose(n, ref, atol=1e-8)  # the file's 10 significant digits
        np.testing.assert_allclose([e["min_x"], e["min_y"], e["min_z"]], v.min(0), atol=1e-6)
        np.testing.assert_allclose([e["size_x"], e["size_y"], e["size_z"]], np.ptp(v, 0), atol=1e-6)
        diam = max(np.linalg.norm(v - p, axis=1).max() for p in v)  # misc.calc_pts_diameter
        assert e["diameter"] == pytest.approx(diam, abs=1e-6)
        # models_eval: the same surface, subdivided
        _, rows_e, faces_e = read_ply(export / "models_eval" / f"obj_{int(k):06d}.ply")
        m, m_e = trimesh.Trimesh(v, faces, process=False), trimesh.Trimesh(rows_e[:, :3], faces_e, process=False)
        np.testing.assert_allclose(m_e.bounds, m.bounds, atol=1e-6)
        assert m_e.area == pytest.approx(m.area, rel=1e-7) and len(m_e.vertices) >= len(m.vertices)
        assert m_e.edges_unique_length.max() <= 0.05 * e["diameter"] + 1e-9


def test_root_files_and_coco(export):
    # item 6
    cam = _json(export / "camera.json")
    assert set(cam) == {"cx", "cy", "depth_scale", "fx", "fy", "height", "width"}
    assert (cam["width"], cam["height"]) == (320, 240)
    d = export / "test" / "000000"
    cams, gts, infos = (_json(d / f) for f in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"))
    K = np.asarray(cams["0"]["cam_K"]).reshape(3, 3)
    assert [cam["fx"], cam["fy"], cam["cx"], cam["cy"]] == [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    assert cam["depth_scale"] == cams["0"]["depth_scale"]
    assert (export / "dataset_info.md").read_text().startswith("# ")
    # scripts/enumerate_test_targets.py: per image and obj_id the instances with visib_fract >= 0.1
    want = []
    for im in sorted(gts, key=int):
        for g, gi in zip(gts[im], infos[im]):
            if gi["visib_fract"] >= 0.1:
                want.append({"im_id": int(im), "inst_count": 1, "obj_id": g["obj_id"], "scene_id": 0})
    targets = _json(export / "test_targets_bop19.json")
    assert targets == want and len(targets) > 0
    # scene_gt_coco.json: RLE (column-major runs from background) of mask_visib, COCO box of mask
    coco = _json(d / "scene_gt_coco.json")
    assert {c["id"] for c in coco["categories"]} == {g["obj_id"] for g in gts["0"]}
    assert sorted(i["id"] for i in coco["images"]) == sorted({t["im_id"] for t in targets})
    by_im = {}
    for a in coco["annotations"]:
        by_im.setdefault(a["image_id"], []).append(a)
    for im, anns in by_im.items():
        for a, (j, g) in zip(anns, enumerate(gts[str(im)])):
            assert a["category_id"] == g["obj_id"] and a["iscrowd"] == 0
            flat = np.zeros(240 * 320, bool)
            pos, val = 0, False
            for n in a["segmentation"]["counts"]:
                flat[pos:pos + n] = val
                pos, val = pos + n, not val
            assert pos == 240 * 320 and a["segmentation"]["size"] == [240, 320]
            visib = cv2.imread(str(d / "mask_visib" / f"{im:06d}_{j:06d}.png"), 0) > 0
            mask = cv2.imread(str(d / "mask" / f"{im:06d}_{j:06d}.png"), 0) > 0
            np.testing.assert_array_equal(flat.reshape(240, 320, order="F"), visib)
            ys, xs = np.nonzero(mask)
            assert a["bbox"] == [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
            assert a["area"] == visib.sum() and a["ignore"] == (infos[str(im)][j]["visib_fract"] < 0.1)
