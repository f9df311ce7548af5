"""BOP export and `rotenv score`, checked with an independent reader of the BOP conventions written here
(json + cv2 + trimesh only: mm units, row-wise cam_R_m2c, x_cam = R x_model + t, depth_mm = png * depth_scale)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import trimesh
from helpers import SMALL

from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.io.bop import BopFormatError, read_scene
from rotenv.agents.bop_export import export_bop
from rotenv.agents.bop_score import ResultsFormatError, score_results

# measured on this export (seed 4, 4 objects, 6 images), worst object of all: 0.9967 of the projected
# model points in `mask` (points on the outline rounded to the pixel beside it), 0.984 of the points the
# depth image sees in `mask_visib` (edge pixels of the renderer's segmentation)
MIN_IN_MASK = 0.99
MIN_VISIBLE_IN_MASK_VISIB = 0.95
# scoring loads the models from their PLY files (float32 mm): GAR then sees canonical samples ~1e-7
# relative off, measured max 1.8e-6 deg on the GAR metrics and 2e-14 elsewhere
METRIC_TOL = 2e-5


def _cfg() -> SweepConfig:
    return SweepConfig(axes=("roll",), step_deg=15.0, seeds=(4,),
                       env_kwargs={**SMALL, "num_objects": 4, "reconstructor": "oracle"})


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    root = tmp_path_factory.mktemp("bop")
    export_bop(_cfg(), root / "views", progress=False)
    return root


def _scene(export):
    d = export / "views" / "test" / "000000"
    load = lambda name: json.loads((d / name).read_text())  # noqa: E731
    return d, load("scene_camera.json"), load("scene_gt.json"), load("scene_gt_info.json"), load("rotenv_views.json")


def test_export_follows_the_bop_conventions(export):
    d, cams, gts, infos, views = _scene(export)
    models_info = json.loads((export / "views" / "models" / "models_info.json").read_text())
    assert sorted(cams) == sorted(gts) == sorted(infos) == [str(i) for i in range(6)]  # reference + 5 views
    rng = np.random.default_rng(0)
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
                model = trimesh.load(export / "views" / "models" / f"obj_{oid:06d}.ply", process=False)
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
            assert gi["px_count_all"] == mask.sum() and gi["px_count_visib"] == visib.sum()
            if inside.sum() < 100:
                continue
            p = px[inside]
            worst_mask = min(worst_mask, mask[p[:, 1], p[:, 0]].mean())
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


def test_rotenv_reader_reads_what_the_independent_reader_does(export):
    d, cams, gts, _, _ = _scene(export)
    scene = read_scene(d, export / "views" / "models")
    assert [im.im_id for im in scene.images] == list(range(6))
    im = scene.by_im_id[3]
    np.testing.assert_array_equal(im.K, np.asarray(cams["3"]["cam_K"]).reshape(3, 3))
    np.testing.assert_allclose(im.objects[1].t_m2c_m * 1000, gts["3"][1]["cam_t_m2c"])
    assert im.rgb.shape == (240, 320, 3) and im.depth_m.max() < 5 and im.objects[0].mask.dtype == bool
    assert scene.models[im.objects[0].obj_id].mesh_m().extents.max() < 0.4  # metres


def _oracle_csv(export, path: Path) -> Path:
    """A pose-only method that is perfect: the exported truth, as a BOP results CSV."""
    _, _, gts, _, _ = _scene(export)
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for im, objs in gts.items():
        for o in objs:
            lines.append(f"0,{im},{o['obj_id']},0.9,{' '.join(map(repr, o['cam_R_m2c']))},"
                         f"{' '.join(map(repr, o['cam_t_m2c']))},0.1")
            lines.append(f"0,{im},{o['obj_id']},0.1,1 0 0 0 1 0 0 0 1,0 0 500,0.1")  # a worse hypothesis
    path.write_text("\n".join(lines) + "\n")
    return path


def _compare(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert len(a) == len(b) == 20 and a["valid"].sum() >= 10
    assert a["valid"].tolist() == b["valid"].tolist() and a["error"].tolist() == b["error"].tolist()
    for c in ("object", "view", "angle_deg"):
        assert a[c].tolist() == b[c].tolist()
    num = [c for c in b.columns if b[c].dtype.kind == "f" and c != "step_ms"]
    assert "icp_c_deg" in num and "gar_icp_c_deg" in num
    for c in num:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        assert (np.isnan(x) == np.isnan(y)).all(), c
        assert np.nanmax(np.abs(x - y), initial=0) <= METRIC_TOL, c


@pytest.fixture(scope="module")
def oracle_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    return pd.read_parquet(run_sweep(_cfg(), out, progress=False)["records_parquet"])


def test_score_of_an_oracle_csv_equals_the_oracle_sweep(export, oracle_sweep, tmp_path):
    paths = score_results(_oracle_csv(export, tmp_path / "oracle.csv"), export / "views", tmp_path / "score",
                          progress=False)
    a = pd.read_parquet(paths["records_parquet"])
    _compare(a, oracle_sweep)
    assert (a["reconstructor"] == "imported").all()
    assert json.loads(paths["score"].read_text())["n_unused"] == 0  # every exported image and object was scored
    assert paths["summary"].read_text().startswith("# rotenv sweep") and paths["plot"].exists()


def test_score_of_a_reconstruction_json_equals_the_oracle_sweep(export, oracle_sweep, tmp_path):
    _, _, gts, _, views = _scene(export)
    scale = {o["obj_id"]: o["scale_m"] for o in views["objects"]}
    (tmp_path / "meshes").mkdir()
    results = []
    for oid, s in scale.items():  # the canonical mesh: the model in rotenv's canonical units
        m = trimesh.load(export / "views" / "models" / f"obj_{oid:06d}.ply", process=False)
        m.vertices = np.asarray(m.vertices) / (1000 * s)
        m.export(tmp_path / "meshes" / f"{oid}.ply")
    for im, objs in gts.items():
        for o in objs:
            results.append({"scene_id": 0, "im_id": int(im), "obj_id": o["obj_id"], "mesh": f"meshes/{o['obj_id']}.ply",
                            "R": o["cam_R_m2c"], "t_m": [x / 1000 for x in o["cam_t_m2c"]], "s_m": scale[o["obj_id"]]})
    res = tmp_path / "recon.json"
    res.write_text(json.dumps({"format": "rotenv-recon-results/1", "results": results}))
    a = pd.read_parquet(score_results(res, export / "views", tmp_path / "score", progress=False)["records_parquet"])
    _compare(a, oracle_sweep)


def test_missing_results_and_bad_files_are_named(export, tmp_path):
    csv = _oracle_csv(export, tmp_path / "o.csv")
    lines = csv.read_text().splitlines()
    partial = tmp_path / "partial.csv"
    partial.write_text("\n".join(l for l in lines if not l.startswith("0,2,")) + "\n")  # noqa: E741
    a = pd.read_parquet(score_results(partial, export / "views", tmp_path / "s", progress=False)["records_parquet"])
    bad = a[a["error"].str.contains("no result for scene_id=0, im_id=2, obj_id=")]  # image 2 = the 2nd view
    assert set(bad["view"]) == {"roll=-15,pitch=+0,yaw=+0"} and not bad["valid"].any()
    assert a.loc[a["view"] != "roll=-15,pitch=+0,yaw=+0", "error"].str.contains("no result").sum() == 0
    broken = tmp_path / "broken.csv"
    broken.write_text("scene_id,im_id,obj_id,score,R,t\n")
    with pytest.raises(ResultsFormatError, match="header lacks time"):
        score_results(broken, export / "views", tmp_path / "s2", progress=False)
    short = tmp_path / "short.csv"
    short.write_text(lines[0] + "\n0,1,1,1,1 0 0 0 1 0,0 0 1,0\n")
    with pytest.raises(ResultsFormatError, match=r"line 2: field 'R' has 6 numbers, expected 9"):
        score_results(short, export / "views", tmp_path / "s3", progress=False)
    with pytest.raises(BopFormatError, match="rotenv_export.json: missing"):
        score_results(csv, export / "views" / "test", tmp_path / "s4", progress=False)
    with pytest.raises(BopFormatError, match="scene_camera.json: missing"):
        read_scene(export / "views" / "models")


def test_cli_export_and_score(tmp_path, capsys):
    from rotenv.cli.main import main

    views = tmp_path / "views"
    flags = ["--axes", "pitch", "--step-deg", "20", "--seeds", "7", "--num-objects", "3", "--width", "320",
             "--height", "240", "--reconstructor", "oracle", "--quiet"]
    assert main(["export", str(views), "--format", "bop", *flags]) == 0
    gts = json.loads((views / "test" / "000000" / "scene_gt.json").read_text())
    assert sorted(gts, key=int) == ["0", "1", "2", "3"]  # reference + pitch -20, 0, +20
    res = tmp_path / "r.csv"
    res.write_text("scene_id,im_id,obj_id,score,R,t,time\n" + "".join(
        f"0,{im},{o['obj_id']},1,{' '.join(map(repr, o['cam_R_m2c']))},{' '.join(map(repr, o['cam_t_m2c']))},-1\n"
        for im, objs in gts.items() for o in objs))
    assert main(["score", str(res), "--views", str(views), "--out", str(tmp_path / "s"), "--quiet"]) == 0
    df = pd.read_parquet(tmp_path / "s" / "records.parquet")
    assert len(df) == 9 and df.loc[df["valid"], "icp_c_deg"].abs().max() < 1e-6
    capsys.readouterr()
    # clear errors: a folder that is not empty, results that do not exist, views that are not an export
    assert main(["export", str(views), *flags]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert main(["score", str(tmp_path / "none.csv"), "--views", str(views)]) == 2
    assert "none.csv not found" in capsys.readouterr().err
    assert main(["score", str(res), "--views", str(tmp_path)]) == 2
    assert "rotenv_export.json: missing" in capsys.readouterr().err
