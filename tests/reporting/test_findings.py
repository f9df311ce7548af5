"""The findings table on records whose answers are known by construction (each direction both ways), and the
upright- vs augmented-training table."""
from __future__ import annotations

import itertools
import json

import numpy as np
import pandas as pd
import pytest

from rotenv.reporting.findings import FINDINGS_COLUMNS, findings_table, training_comparison

ANGLES = (-20.0, -10.0, 0.0, 10.0, 20.0)


#: scenes (episodes) of the records; scene e scales every value by SCENE_SCALE[e], so scenes differ but every
#: change between two pipelines has one sign on all of them
SCENE_SCALE = (0.8, 0.85, 0.9, 0.95, 1.0, 1.0, 1.05, 1.1, 1.15, 1.25)


def _records(values: dict, sc_niod_slope: float = 1e-3, rot_can: float = 0.5, kwargs: dict | None = None,
             scales=SCENE_SCALE):
    """Records of the learned pipelines: ``values[(depth, stage)] = (icp_c, gar_icp_c, trans, scale)`` times a
    scene's scale on every valid rotated pair (0 at the reference view); SC-nIoD = slope * |angle| for the
    learned depth."""
    rows = []
    for (depth, stage), base in values.items():
        for episode, f in enumerate(scales):
            icp, gar_icp, trans, scale = (f * x for x in base)
            for axis, angle, obj in itertools.product(("roll", "pitch", "yaw"), ANGLES, range(3)):
                rot = angle != 0
                rows.append({
                    "scene": "tabletop", "seed": episode, "episode": episode, "axis": axis, "view": f"{axis}{angle}",
                    "angle_deg": angle, "object": f"o{obj}", "valid": True, "depth": depth,
                    "reconstructor": "learned", "reconstructor_kwargs": json.dumps(kwargs or {}),
                    "pose_stage": stage,
                    "icp_c_deg": icp * rot, "gar_icp_c_deg": gar_icp * rot, "rot_err_deg": icp * rot,
                    "gar_rot_err_deg": gar_icp * rot, "trans_drift": trans * rot, "gar_trans_drift": trans * rot,
                    "scale_drift": scale * rot, "gar_scale_drift": scale * rot, "pen_rate_delta": 0.0,
                    "gar_pen_rate_delta": 0.0, "rot_can_deg": rot_can * rot, "tilt_err_deg": 1.0 + abs(angle) / 10,
                    "sc_niod": sc_niod_slope * abs(angle) + 1e-4 * obj if depth == "learned" else 0.003,
                })
    return pd.DataFrame(rows)


STUDY_LIKE = {("gt", None): (4.0, 2.0, 0.03, 0.02), ("learned", None): (5.0, 2.5, 0.08, 0.06),
              ("gt", "icp"): (2.0, 5.0, 0.02, 0.02), ("learned", "icp"): (3.0, 7.0, 0.04, 0.06)}
OPPOSITE = {("gt", None): (4.0, 6.0, 0.08, 0.06), ("learned", None): (3.0, 6.0, 0.03, 0.02),
            ("gt", "icp"): (5.0, 2.0, 0.02, 0.02), ("learned", "icp"): (4.0, 1.0, 0.01, 0.01)}


def test_every_finding_reproduces_on_study_like_records():
    t = findings_table(_records(STUDY_LIKE))
    assert list(t.columns) == list(FINDINGS_COLUMNS)
    assert len(t) == 1 + 2 + 2 + 4 + 2
    assert (t["reproduces"] == "yes").all(), t[["comparison", "rotenv", "reproduces"]].to_string()
    row = t[t["comparison"].str.startswith("gt depth: ICP-C one-stage")].iloc[0]
    assert row["rotenv"] == "4.000 -> 2.000" and row["study"] == "4.148 -> 2.404"
    # the change per scene is -2 x its scale: mean -2.01 over the ten scenes, an interval inside the scales' range
    lo, hi = (float(x) for x in row["change_95ci"].split("[")[1].split("]")[0].split(","))
    assert row["change_95ci"].startswith("-2.010 [") and -2.5 <= lo < -2.01 < hi <= -1.6 and "(n=10)" in row["change_95ci"]


def test_a_change_whose_interval_holds_zero_is_inconclusive():
    # scene by scene the two-stage pipeline is better on some scenes and worse on others (by 1 deg either way)
    df = _records(STUDY_LIKE)
    two = (df["depth"] == "gt") & (df["pose_stage"] == "icp") & (df["angle_deg"] != 0)
    one = df[(df["depth"] == "gt") & df["pose_stage"].isna()].set_index(["episode", "axis", "view", "object"])
    flip = df.loc[two, "episode"].map(lambda e: (1.0, -1.0)[e % 2])
    key = pd.MultiIndex.from_frame(df.loc[two, ["episode", "axis", "view", "object"]])
    df.loc[two, "icp_c_deg"] = one.loc[key, "icp_c_deg"].to_numpy() + flip.to_numpy()
    t = findings_table(df)
    row = t[t["comparison"] == "gt depth: ICP-C one-stage -> two-stage (deg)"].iloc[0]
    assert row["reproduces"] == "inconclusive", row.to_dict()
    # few scenes: an interval over them covers less than its level, so no verdict on the direction
    t1 = findings_table(_records(STUDY_LIKE, scales=(1.0,)))
    assert (t1["reproduces"] == "inconclusive (1 scene; a verdict needs >= 10)").all(), t1.to_string()
    t2 = findings_table(_records(STUDY_LIKE, scales=SCENE_SCALE[:9]))
    assert (t2["reproduces"] == "inconclusive (9 scenes; a verdict needs >= 10)").all(), t2.to_string()


def test_every_finding_fails_on_opposite_records():
    t = findings_table(_records(OPPOSITE, sc_niod_slope=-1e-4, rot_can=10.0))
    verdict = dict(zip(t["comparison"], t["reproduces"]))
    assert all(v == "no" for v in verdict.values()), t[["comparison", "rotenv", "reproduces"]].to_string()


def test_mixed_layout_metrics_are_partly():
    mixed = dict(STUDY_LIKE)
    mixed[("learned", None)] = (5.0, 2.5, 0.01, 0.06)  # worse rotation and scale, better translation
    t = findings_table(_records(mixed))
    row = t[t["comparison"] == "one-stage: gt -> learned depth"].iloc[0]
    assert row["reproduces"] == "partly (2/3)"


def test_missing_pipelines_say_no_data():
    only_gt = {k: v for k, v in STUDY_LIKE.items() if k == ("gt", None)}
    t = findings_table(_records(only_gt))
    verdict = dict(zip(t["comparison"], t["reproduces"]))
    assert verdict["gt depth: ICP-C one-stage -> two-stage (deg)"] == "no data"
    assert verdict["learned depth: Spearman rho(abs(angle), SC-nIoD)"] == "no data"
    assert verdict["gt depth, one-stage: ICP-C without -> with GAR (deg), GAR helps"] == "yes"
    empty = findings_table(_records(STUDY_LIKE).iloc[:0])
    assert (empty["reproduces"] == "no data").all()


def test_other_reconstructors_and_options_are_not_mixed_in():
    df = _records(STUDY_LIKE)
    other = _records(OPPOSITE, kwargs={"weights": "augmented"})
    t = findings_table(pd.concat([df, other], ignore_index=True))
    assert (t["reproduces"] == "yes").all()


def test_training_comparison_medians():
    up = _records(STUDY_LIKE)
    aug = _records({k: (1.0, 0.5, 0.01, 0.01) for k in STUDY_LIKE}, kwargs={"weights": "augmented"})
    t = training_comparison(pd.concat([up, aug], ignore_index=True))
    assert len(t) == 8
    r = t[(t["weights"] == "augmented") & (t["depth"] == "gt") & (t["stage"] == "one-stage")].iloc[0]
    assert r["icp_c_deg"] == pytest.approx(1.0) and r["gar_icp_c_deg"] == pytest.approx(0.5)
    assert r["tilt_err_deg_at_0"] == pytest.approx(1.0)
    assert r["tilt_err_deg_rotated"] == pytest.approx(np.median([3.0, 2.0, 2.0, 3.0]))
    assert r["valid_pairs"] == 3 * 4 * 3 * len(SCENE_SCALE)
    assert len(training_comparison(up.iloc[:0])) == 0


def test_one_angle_magnitude_gives_no_trend():
    df = _records(STUDY_LIKE)
    df = df[df["angle_deg"].abs().isin([0.0, 20.0])]
    t = findings_table(df)
    assert t.loc[0, "reproduces"] == "no data" and "one angle magnitude (20 deg" in t.loc[0, "rotenv"]
