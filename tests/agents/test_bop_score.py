"""rotenv.agents.bop_score (`rotenv score`): scoring a method's BOP results CSV or a rotenv reconstruction
JSON on an exported scene gives the oracle sweep's metrics; missing results and bad files are named."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from helpers import bop_scene_files, bop_sweep_config
from rotenv.agents.bop_score import ResultsFormatError, score_results
from rotenv.agents.sweep import run_sweep
from rotenv.io.bop import BopFormatError, read_scene
from rotenv.reporting.grouping import SETTING_COLUMNS

#: slow: an export and an oracle sweep
pytestmark = pytest.mark.slow


# scoring loads the models from their PLY files (float32 mm): GAR then sees canonical samples ~1e-7
# relative off, measured max 3.1e-6 deg on the GAR metrics and 2e-14 elsewhere (GAR is built to move by
# <= 0.005 deg under such rounding: tests/pipeline/test_gar_stability.py)
METRIC_TOL = 2e-5


def _oracle_csv(bop_export, path: Path) -> Path:
    """A pose-only method that is perfect: the exported truth, as a BOP results CSV."""
    _, _, gts, _, _ = bop_scene_files(bop_export)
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
    return pd.read_parquet(run_sweep(bop_sweep_config(), out, progress=False)["records_parquet"])


def test_score_of_an_oracle_csv_equals_the_oracle_sweep(bop_export, oracle_sweep, tmp_path):
    paths = score_results(_oracle_csv(bop_export, tmp_path / "oracle.csv"), bop_export / "views", tmp_path / "score",
                          progress=False)
    a = pd.read_parquet(paths["records_parquet"])
    _compare(a, oracle_sweep)
    assert (a["reconstructor"] == "imported").all()
    # the scored records carry every setting of the sweep they score, as the sweep's own records do
    settings = list(SETTING_COLUMNS)
    assert a[settings].notna().all().all()
    pd.testing.assert_frame_equal(a[settings].astype(str), oracle_sweep[settings].astype(str))
    score = json.loads(paths["score"].read_text())
    assert score["n_unused"] == 0  # every exported image and object was scored
    assert paths["summary"].read_text().startswith("# rotenv sweep") and paths["plot"].exists()
    # BOP's own errors next to rotenv's: the true poses are correct under every BOP 2019 threshold
    b = score["bop19"]
    assert b["n_targets"] == len(json.loads((bop_export / "views" / "test_targets_bop19.json").read_text())) > 0
    assert b["ar"] == b["ar_vsd"] == b["ar_mssd"] == b["ar_mspd"] == 1.0
    assert "## BOP 2019 pose errors" in paths["summary"].read_text()
    errs = pd.read_csv(paths["bop_errors"])
    assert len(errs) == 6 * 4 and errs["mssd_mm"].abs().max() < 1e-6 and errs["te_mm"].abs().max() < 1e-6


def test_score_of_a_reconstruction_json_equals_the_oracle_sweep(bop_export, oracle_sweep, tmp_path):
    _, _, gts, _, views = bop_scene_files(bop_export)
    scale = {o["obj_id"]: o["scale_m"] for o in views["objects"]}
    (tmp_path / "meshes").mkdir()
    results = []
    for oid, s in scale.items():  # the canonical mesh: the model in rotenv's canonical units
        m = trimesh.load(bop_export / "views" / "models" / f"obj_{oid:06d}.ply", process=False)
        m.vertices = np.asarray(m.vertices) / (1000 * s)
        m.export(tmp_path / "meshes" / f"{oid}.ply")
    for im, objs in gts.items():
        for o in objs:
            results.append({"scene_id": 0, "im_id": int(im), "obj_id": o["obj_id"], "mesh": f"meshes/{o['obj_id']}.ply",
                            "R": o["cam_R_m2c"], "t_m": [x / 1000 for x in o["cam_t_m2c"]], "s_m": scale[o["obj_id"]]})
    res = tmp_path / "recon.json"
    res.write_text(json.dumps({"format": "rotenv-recon-results/1", "results": results}))
    paths = score_results(res, bop_export / "views", tmp_path / "score", progress=False)
    _compare(pd.read_parquet(paths["records_parquet"]), oracle_sweep)
    # a reconstruction's pose (R, t_m) is the model's: the truth is correct everywhere
    assert json.loads(paths["score"].read_text())["bop19"]["ar"] == 1.0


def test_missing_results_and_bad_files_are_named(bop_export, tmp_path):
    csv = _oracle_csv(bop_export, tmp_path / "o.csv")
    lines = csv.read_text().splitlines()
    partial = tmp_path / "partial.csv"
    partial.write_text("\n".join(l for l in lines if not l.startswith("0,2,")) + "\n")  # noqa: E741
    with pytest.warns(UserWarning, match=r"the score in .* has pairs that failed: .*reconstruction failed"):
        paths = score_results(partial, bop_export / "views", tmp_path / "s", progress=False)
    a = pd.read_parquet(paths["records_parquet"])
    b = json.loads(paths["score"].read_text())["bop19"]  # image 2's targets have no estimate: not correct
    assert b["n_estimated"] < b["n_targets"] and b["ar_mssd"] == pytest.approx(b["n_estimated"] / b["n_targets"])
    bad = a[a["error"].str.contains("no result for scene_id=0, im_id=2, obj_id=")]  # image 2 = the 2nd view
    assert set(bad["view"]) == {"roll=-15,pitch=+0,yaw=+0"} and not bad["valid"].any()
    assert a.loc[a["view"] != "roll=-15,pitch=+0,yaw=+0", "error"].str.contains("no result").sum() == 0
    broken = tmp_path / "broken.csv"
    broken.write_text("scene_id,im_id,obj_id,score,R,t\n")
    with pytest.raises(ResultsFormatError, match="header lacks time"):
        score_results(broken, bop_export / "views", tmp_path / "s2", progress=False)
    short = tmp_path / "short.csv"
    short.write_text(lines[0] + "\n0,1,1,1,1 0 0 0 1 0,0 0 1,0\n")
    with pytest.raises(ResultsFormatError, match=r"line 2: field 'R' has 6 numbers, expected 9"):
        score_results(short, bop_export / "views", tmp_path / "s3", progress=False)
    with pytest.raises(BopFormatError, match="rotenv_export.json: missing"):
        score_results(csv, bop_export / "views" / "test", tmp_path / "s4", progress=False)
    with pytest.raises(BopFormatError, match="scene_camera.json: missing"):
        read_scene(bop_export / "views" / "models")


def test_results_that_match_nothing_fail_loudly_and_some_unmatched_warn(bop_export, tmp_path, capsys):
    from helpers import run_main
    from rotenv.errors import NothingMeasuredError

    lines = _oracle_csv(bop_export, tmp_path / "o.csv").read_text().splitlines()
    # another export's results: every obj_id shifted, so none matches an exported object
    other = tmp_path / "other.csv"
    other.write_text("\n".join([lines[0]] + [",".join([*l.split(",")[:2], str(int(l.split(",")[2]) + 100),
                                                        *l.split(",")[3:]]) for l in lines[1:]]) + "\n")  # noqa: E741
    with pytest.raises(NothingMeasuredError, match=r"none of the \d+ results in .*other.csv matches an exported"):
        score_results(other, bop_export / "views", tmp_path / "s", progress=False)
    assert (tmp_path / "s" / "score.json").is_file()  # written before the error, as a sweep's records are
    rc, _, err = run_main(["score", other, "--views", bop_export / "views", "--out", tmp_path / "s_cli", "--quiet", "--no-vsd"],
                          capsys)
    assert rc == 1 and "rotenv score: error: none of the" in err and "Traceback" not in err
    # one stray result beside the right ones: scored, with a warning naming it
    stray = tmp_path / "stray.csv"
    stray.write_text("\n".join(lines + ["0,1,999,0.5,1 0 0 0 1 0 0 0 1,0 0 500,0.1"]) + "\n")
    with pytest.warns(UserWarning, match=r"1 of the \d+ results .* match no exported image and object "
                                         r"\(e.g. \(scene_id=0, im_id=1, obj_id=999\)\)"):
        paths = score_results(stray, bop_export / "views", tmp_path / "s2", progress=False)
    assert json.loads(paths["score"].read_text())["n_unused"] == 1
