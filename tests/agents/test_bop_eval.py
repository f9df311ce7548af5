"""rotenv.agents.bop_eval: BOP's errors of a results table on an export -- the true poses are correct under
every threshold, a known shift gives its closed forms, a missing estimate is not correct, the targets are
the export's test_targets_bop19.json."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from helpers import SMALL
from rotenv.agents import bop_eval
from rotenv.agents.bop_export import export_bop
from rotenv.agents.bop_score import ImportedResult
from rotenv.agents.sweep import SweepConfig
from rotenv.io.bop import read_models


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    root = tmp_path_factory.mktemp("bop_eval") / "views"
    cfg = SweepConfig(axes=("yaw",), step_deg=20.0, seeds=(3,),
                      env_kwargs={**SMALL, "num_objects": 3, "reconstructor": "oracle"})
    export_bop(cfg, root, progress=False)
    return root


def _truth(export, shift_mm=(0.0, 0.0, 0.0), skip=()):
    gts = json.loads((export / "test" / "000000" / "scene_gt.json").read_text())
    table = {}
    for im, objs in gts.items():
        for o in objs:
            key = (0, int(im), o["obj_id"])
            if key in skip:
                continue
            t = (np.asarray(o["cam_t_m2c"]) + shift_mm) / 1000.0
            table[key] = ImportedResult(np.asarray(o["cam_R_m2c"]).reshape(3, 3), t, 0.5)
    return table


def _scenes(export):
    return json.loads((export / "rotenv_export.json").read_text())["scenes"]


def test_true_poses_are_correct_everywhere(export):
    rows = bop_eval.bop_errors(_truth(export), export, _scenes(export))
    assert len(rows) == 4 * 3 and all(r["estimated"] for r in rows)
    for c in ("re_deg", "te_mm", "add_mm", "adi_mm", "mssd_mm", "mspd_px"):
        assert max(abs(r[c]) for r in rows) < 1e-5, c  # re: acos near 1
    for c in ("vsd_0.05", "vsd_0.50"):
        assert max(r[c] for r in rows if r["target"]) == 0.0
    # objects the view turned away from (not targets): VSD 1 as in BOP (nothing rendered), boxes [-1]*4
    infos = json.loads((export / "test" / "000000" / "scene_gt_info.json").read_text())
    gone = [r for r in rows if r["visib_fract"] == 0.0]
    assert gone and all(not r["target"] and r["vsd_0.05"] == 1.0 for r in gone)
    assert all(infos[str(r["im_id"])][r["gt_idx"]]["bbox_obj"] == [-1, -1, -1, -1] for r in gone)
    s = bop_eval.bop19_scores(rows, read_models(export / "models"), 320)
    targets = json.loads((export / "test_targets_bop19.json").read_text())
    assert s["n_targets"] == len(targets) == sum(r["target"] for r in rows)
    assert s["ar"] == s["ar_vsd"] == s["ar_mssd"] == s["ar_mspd"] == s["add_s_recall_0.1d"] == 1.0
    assert "| 1.000 | 1.000 | 1.000 | 1.000 | 1.000 |" in bop_eval.markdown(s)


def test_a_shift_gives_the_closed_forms_and_a_missing_estimate_is_wrong(export):
    shift = np.array([3.0, -4.0, 0.0])  # 5 mm sideways
    first = (0, 1, json.loads((export / "test" / "000000" / "scene_gt.json").read_text())["1"][0]["obj_id"])
    rows = bop_eval.bop_errors(_truth(export, shift, skip={first}), export, _scenes(export), vsd=False)
    models = read_models(export / "models")
    for r in rows:
        if not r["estimated"]:
            assert (r["scene_id"], r["im_id"], r["obj_id"]) == first and math.isnan(r["mssd_mm"])
            continue
        # a pure translation: te = MSSD = ADD = |shift|, re = 0, MSPD = the largest projected shift
        assert r["te_mm"] == pytest.approx(5.0, rel=1e-9) and r["add_mm"] == pytest.approx(5.0, rel=1e-9)
        assert r["mssd_mm"] == pytest.approx(5.0, rel=1e-9) and r["re_deg"] < 1e-5
        assert 0 < r["mspd_px"] and r["adi_mm"] <= 5.0 + 1e-9
    s = bop_eval.bop19_scores(rows, models, 320)
    assert s["ar"] is None and s["ar_vsd"] is None  # no VSD: no BOP 2019 mean
    # 5 mm against 0.05..0.50 x diameter: recall by hand over the targets
    t = [r for r in rows if r["target"]]
    want = [np.mean([r["estimated"] and 5.0 < th * models[r["obj_id"]].info["diameter"] for r in t])
            for th in np.arange(0.05, 0.51, 0.05)]
    np.testing.assert_allclose(s["recalls_mssd"], want)
    assert s["n_estimated"] == len(t) - (1 if any((r["scene_id"], r["im_id"], r["obj_id"]) == first for r in t) else 0)
    assert s["recalls_mspd"][-1] <= s["n_estimated"] / len(t)
