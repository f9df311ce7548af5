"""Pooled reports never mix runs whose settings differ (issue 21, item 1): records that differ in any setting
that changes the numbers (gravity cue, frames or simulation, rotation protocol and its options, image size,
served component) are separate pipelines, named apart; two copies of one run are refused; the episode count
counts every run's episodes. Synthetic records, so the expected tables are known by construction."""
from __future__ import annotations

import shutil

import numpy as np
import pandas as pd
import pytest

from rotenv.errors import RotenvInputError
from rotenv.reporting.report import write_report


def _records(icp: float, n_episodes: int = 2, seed0: int = 0, **settings) -> pd.DataFrame:
    """One run's records: every pair valid with ICP-C ``icp`` (deg) on rotated views, 0 at the reference."""
    base = {"scene": "tabletop", "reconstructor": "geometric", "reconstructor_kwargs": "{}", "depth": "gt",
            "pose_stage": "", "gar": True, "gravity": "gt", "source": "simulation", "rotation_mode": "camera",
            "rotation_kwargs": "{}", "width": 320, "height": 240, "served": ""}
    base.update(settings)
    rows = []
    for ep in range(n_episodes):
        for ang in (-10.0, 0.0, 10.0):
            for obj in ("box_0", "mug_1"):
                e = 0.0 if ang == 0 else icp
                rows.append({**base, "episode": ep, "seed": seed0 + ep, "axis": "roll", "view": f"roll={ang:+g}",
                             "angle_deg": ang, "object": obj, "valid": True, "error": "", "icp_c_deg": e,
                             "rot_err_deg": e, "trans_drift": 0.01, "scale_drift": 0.0, "pen_rate_delta": 0.0,
                             "gar_icp_c_deg": e / 2, "gar_rot_err_deg": e / 2, "gar_trans_drift": 0.01,
                             "gar_scale_drift": 0.0, "gar_pen_rate_delta": 0.0, "step_ms": float(ep)})
    return pd.DataFrame(rows)


def _run(tmp_path, name: str, df: pd.DataFrame):
    d = tmp_path / name
    d.mkdir()
    df.to_csv(d / "records.csv", index=False)
    return d


@pytest.mark.parametrize("setting, a, b", [
    ("gravity", "gt", "plane"),
    ("source", "simulation", "frames"),
    ("rotation_mode", "camera", "homography"),
    ("rotation_kwargs", '{"target": "fov"}', '{"target": "size"}'),
    ("width", 320, 640),
    ("served", '{"reconstructor": {"name": "geometric"}}', '{"reconstructor": {"name": "oracle"}}'),
])
def test_runs_that_differ_in_a_setting_are_separate_rows_named_by_it(tmp_path, setting, a, b):
    r1 = _run(tmp_path, "one", _records(2.0, **{setting: a}))
    r2 = _run(tmp_path, "two", _records(6.0, seed0=5, **{setting: b}))
    paths = write_report([r1, r2], tmp_path / "report")
    t2 = pd.read_csv(paths["table2_layout"]).set_index("pipeline")
    one = t2.loc[f"GTdep-geometric ({setting}={a})"]
    two = t2.loc[f"GTdep-geometric ({setting}={b})"]
    # pooled, the median would be one of the two or between: each row holds its own run only
    assert one["rot_icp_c_deg"] == 2.0 and two["rot_icp_c_deg"] == 6.0
    assert one["valid_pairs"] == two["valid_pairs"] == 8  # 2 episodes x 2 rotated views x 2 objects
    assert t2.loc[f"GTdep-geometric-GAR ({setting}={a})", "rot_icp_c_deg"] == 1.0
    assert len(t2) == 4


def test_runs_with_the_same_settings_pool_under_one_name(tmp_path):
    r1 = _run(tmp_path, "one", _records(2.0))
    r2 = _run(tmp_path, "two", _records(2.0, seed0=5))
    r2_df = pd.read_csv(r2 / "records.csv")
    r2_df.loc[r2_df["angle_deg"] != 0, "icp_c_deg"] = 4.0
    r2_df.to_csv(r2 / "records.csv", index=False)
    paths = write_report([r1, r2], tmp_path / "report")
    t2 = pd.read_csv(paths["table2_layout"]).set_index("pipeline")
    assert list(t2.index) == ["GTdep-geometric", "GTdep-geometric-GAR"]
    assert t2.loc["GTdep-geometric", "valid_pairs"] == 16 and t2.loc["GTdep-geometric", "rot_icp_c_deg"] == 3.0
    # the episode count counts each run's episodes (2 + 2), not the episode numbers (0, 1)
    assert "4 episode(s)" in paths["report"].read_text()


def test_records_from_before_a_setting_was_recorded_are_not_pooled_with_those_that_have_it(tmp_path):
    old = _records(2.0).drop(columns=["source", "rotation_mode", "rotation_kwargs", "width", "height", "served"])
    r1 = _run(tmp_path, "old", old)
    r2 = _run(tmp_path, "new", _records(6.0, seed0=5))
    t2 = pd.read_csv(write_report([r1, r2], tmp_path / "report")["table2_layout"])
    assert len(t2) == 4 and t2["pipeline"].str.contains("not recorded").sum() == 2


def test_two_copies_of_one_run_are_refused(tmp_path):
    r1 = _run(tmp_path, "one", _records(2.0))
    copy = tmp_path / "copy"
    shutil.copytree(r1, copy)
    with pytest.raises(RotenvInputError, match="same records.*give each run once"):
        write_report([r1, copy], tmp_path / "report")
    with pytest.raises(RotenvInputError, match="records of one run"):  # one folder twice (as before)
        write_report([r1, r1 / "records.csv"], tmp_path / "report")
    # a copy written as Parquet is the same run too
    pq = tmp_path / "pq"
    pq.mkdir()
    from rotenv.io.records import load_records

    load_records(r1).to_parquet(pq / "records.parquet", index=False)
    with pytest.raises(RotenvInputError, match="same records"):
        write_report([r1, pq], tmp_path / "report")


def test_pipeline_settings_are_computed_once_for_the_whole_records():
    """A subset (e.g. the valid rows) keeps the names the whole records gave: one name per pipeline."""
    from rotenv.reporting.grouping import pipeline_groups, pipeline_label, with_pipeline_settings

    df = pd.concat([_records(1.0, gravity="gt"), _records(1.0, gravity="plane")], ignore_index=True)
    df = with_pipeline_settings(df)
    sub = df[df["gravity"] == "plane"]
    assert [pipeline_label(m, False) for m, _ in pipeline_groups(sub)] == ["GTdep-geometric (gravity=plane)"]
    assert np.array_equal(sorted(pipeline_label(m, True) for m, _ in pipeline_groups(df)),
                          ["GTdep-geometric-GAR (gravity=gt)", "GTdep-geometric-GAR (gravity=plane)"])
