"""Study-style report (rotenv.reporting.report, ``rotenv report``) on tiny sweeps: every table and plot, no
NaN where data exists; it only reads its inputs: it writes into ``--out`` alone, refuses an ``--out`` that
is an input folder or lies inside one, writes the header of a table with no rows (and says why in the
Markdown), and skips replay records by name.

The expected table columns are written out here (from the report's documented tables), not read from the
module under test."""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rotenv.agents.sweep import SweepConfig, run_sweep
from helpers import one_error_line, run_main
from rotenv.io.records import load_records
from rotenv.reporting.report import write_study_report

#: slow: reports of tiny sweeps
pytestmark = pytest.mark.slow


SMALL = {"width": 320, "height": 240, "num_objects": 4}


@pytest.fixture(scope="module")
def pooled(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    frames = []
    for name, kw in (("gt", {"depth": "gt", "mde_metrics": True}),
                     ("sensor", {"depth": "sensor"}),
                     ("sensor_icp", {"depth": "sensor", "pose_stage": "icp"})):
        cfg = SweepConfig(step_deg=10.0, episodes=1, seed=0,
                          env_kwargs={"reconstructor": "prior_bias", "reconstructor_kwargs": {"alpha": 0.5},
                                      "gar": True, **SMALL, **kw})
        run_sweep(cfg, root / name, progress=False)
        frames.append(load_records(root / name))
    df = pd.concat(frames, ignore_index=True)
    return df, write_study_report(df, root / "report"), root


def test_every_table_and_figure_is_written(pooled):
    df, paths, root = pooled
    for k in ("table1_mde", "table2_layout", "table3_propagation", "pde_triple", "fig5_mde_canonical",
              "fig6_icp_c", "report"):
        assert paths[k].exists() and paths[k].stat().st_size > 0, k
    text = paths["report"].read_text()
    for heading in ("Table I", "Table II", "Table III", "PDE-style triple"):
        assert heading in text
    assert "**" in text  # best values in bold


def test_tables_have_no_nan_where_data_exists(pooled):
    df, paths, _ = pooled
    t2 = pd.read_csv(paths["table2_layout"])
    assert len(t2) == 6  # 3 pipelines x (without, with GAR)
    assert set(t2["stage"]) == {"one-stage", "two-stage"}
    assert t2[["rot_icp_c_deg", "trans_drift", "scale_drift", "pen_rate_delta"]].notna().all().all()
    t1 = pd.read_csv(paths["table1_mde"])
    assert set(t1["depth"]) == {"GTdep", "SENSORdep"}
    assert t1.drop(columns="depth").notna().all().all()
    # ground-truth depth: SC-nIoD is the sampling floor, well below the noisy sensor's; deltas ~0
    gt, sn = t1.set_index("depth").loc["GTdep"], t1.set_index("depth").loc["SENSORdep"]
    for a in "rpy":
        assert gt[f"sc_niod_{a}"] < sn[f"sc_niod_{a}"]
        assert abs(gt[f"abs_rel_delta_{a}"]) < 1e-9 and abs(gt[f"normal_err_delta_deg_{a}"]) < 1e-6
    t3 = pd.read_csv(paths["table3_propagation"])
    # prior_bias keeps the true scale, so its layout-side s-1 channel is constant: no correlation (NaN)
    assert t3.loc[t3["channel"] == "s_minus_1", "pearson_r"].isna().all()
    rest = t3[(t3["n"] >= 3) & (t3["channel"] != "s_minus_1")]
    assert len(rest) and rest[["pearson_r", "spearman_rho"]].notna().all().all()
    pde = pd.read_csv(paths["pde_triple"])
    assert len(pde) and pde[["mean_err_deg", "instability_deg", "inconsistency_deg"]].notna().all().all()


def test_prior_bias_layout_row_matches_its_records(pooled):
    df, paths, _ = pooled
    t2 = pd.read_csv(paths["table2_layout"]).set_index("pipeline")
    v = df[(df["depth"] == "gt") & df["valid"] & (df["angle_deg"] != 0)]
    assert t2.loc["GTdep-prior_bias[alpha=0.5]", "rot_err_deg"] == pytest.approx(v["rot_err_deg"].median())
    # every record is alpha |theta| (measured <= 5.2e-14 deg; alpha 0.485 is >= 0.15 deg off), so the median is
    # alpha times the median angle
    np.testing.assert_allclose(v["rot_err_deg"], 0.5 * v["angle_deg"].abs(), rtol=0, atol=1e-12)
    assert t2.loc["GTdep-prior_bias[alpha=0.5]", "rot_err_deg"] == pytest.approx(
        0.5 * v["angle_deg"].abs().median(), rel=0, abs=1e-12)


TINY_GAR = {"width": 160, "height": 120, "num_objects": 4, "gar": True}
#: Table I's columns: depth, then SC-nIoD, AbsRel delta and normal-error delta per axis (r, p, y)
MDE_COLUMNS = ["depth"] + [f"{m}_{a}" for m in ("sc_niod", "abs_rel_delta", "normal_err_delta_deg") for a in "rpy"]
PROPAGATION_COLUMNS = ["pipeline", "axis", "channel", "pearson_r", "pearson_p", "spearman_rho", "spearman_p", "n",
                       "stars", "spearman_stars"]
LAYOUT_COLUMNS = ["stage", "pipeline", "rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift",
                  "pen_rate_delta", "valid_pairs", "all_pairs"]
PDE_COLUMNS = ["pipeline", "axis", "mean_err_deg", "instability_deg", "inconsistency_deg", "series"]


def _hashes(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two sweep folders: ground-truth depth (no MDE metrics) with a 25 deg step, so pitch and yaw (+-20) hold
    the reference view only; and the sensor model with the ICP stage on roll."""
    root = tmp_path_factory.mktemp("runs")
    run_sweep(SweepConfig(axes=("roll", "pitch"), step_deg=25.0, episodes=1, env_kwargs={**TINY_GAR, "depth": "gt"}),
              root / "gt", progress=False)
    run_sweep(SweepConfig(axes=("roll",), step_deg=15.0, episodes=1,
                          env_kwargs={**TINY_GAR, "depth": "sensor", "pose_stage": "icp"}), root / "sensor", progress=False)
    return root


@pytest.fixture
def inputs(runs, tmp_path):
    """Fresh copies of the runs (a test may not change the module's folders)."""
    out = tmp_path / "in"
    shutil.copytree(runs, out)
    return out


def test_report_leaves_its_inputs_byte_identical(inputs, tmp_path, capsys, monkeypatch):
    """Every file in every input folder hashes the same before and after, with an --out and with the
    default (runs/report under the working directory)."""
    before = _hashes(inputs)
    rc, text, _ = run_main(["report", inputs / "gt", inputs / "sensor" / "records.parquet", "--out",
                            tmp_path / "rep"], capsys)
    assert rc == 0
    assert _hashes(inputs) == before
    assert (tmp_path / "rep" / "report.md").exists() and str(tmp_path / "rep" / "report.md") in text
    monkeypatch.chdir(tmp_path)
    rc, _, _ = run_main(["report", inputs / "gt"], capsys)
    assert rc == 0 and (tmp_path / "runs" / "report" / "report.md").exists()
    assert _hashes(inputs) == before
    # nothing but the report's own files in --out
    assert {p.name for p in (tmp_path / "rep").iterdir()} == {
        "report.md", "table1_mde.csv", "table2_layout.csv", "table3_propagation.csv", "pde_triple.csv",
        "findings.csv", "training_comparison.csv", "fig5_mde_canonical.png", "fig6_icp_c.png"}


@pytest.mark.parametrize("where", ["the folder", "inside", "deep inside", "the records file's folder"])
def test_out_in_an_input_folder_is_refused_and_nothing_is_written(where, inputs, capsys):
    gt = inputs / "gt"
    target = {"the folder": gt, "inside": gt / "report", "deep inside": gt / "a" / "b",
              "the records file's folder": gt}[where]
    args = [gt / "records.csv"] if where == "the records file's folder" else [gt]
    before = _hashes(inputs)
    rc, _, err = run_main(["report", *args, inputs / "sensor", "--out", target], capsys)
    assert rc == 2
    line = one_error_line(err, "report")
    assert f"--out {target}" in line and str(gt) in line and "never writes into its inputs" in line
    assert _hashes(inputs) == before and not (gt / "report").exists() and not (gt / "a").exists()


def test_out_above_the_inputs_is_allowed(inputs, capsys):
    """The study's layout: the pooled report beside the pipeline folders, in their parent."""
    before = _hashes(inputs)
    rc, _, _ = run_main(["report", inputs / "gt", inputs / "sensor", "--out", inputs], capsys)
    assert rc == 0 and (inputs / "report.md").exists()
    after = _hashes(inputs)
    assert {k: v for k, v in after.items() if k in before} == before  # every input file unchanged


def test_empty_tables_are_headers_and_the_markdown_says_why(inputs, tmp_path, capsys):
    """Ground-truth depth without mde_metrics has no Table I and no Table III: their CSVs are the header
    alone (not a 1-byte file) and report.md says why; pitch holds the reference view only."""
    rc, _, _ = run_main(["report", inputs / "gt", "--out", tmp_path / "rep"], capsys)
    assert rc == 0
    rep = tmp_path / "rep"
    for name, cols in (("table1_mde", MDE_COLUMNS), ("table3_propagation", PROPAGATION_COLUMNS)):
        t = pd.read_csv(rep / f"{name}.csv")
        assert list(t.columns) == cols and len(t) == 0, name
    assert list(pd.read_csv(rep / "table2_layout.csv").columns) == LAYOUT_COLUMNS
    assert list(pd.read_csv(rep / "pde_triple.csv").columns) == PDE_COLUMNS
    md = (rep / "report.md").read_text()
    table1 = md.split("## Table I:")[1].split("## Table II")[0]
    assert "no data: the records have no MDE-side metrics" in table1 and "--depth sensor" in table1
    assert "Records: " in md and str(inputs / "gt") in md
    # a sweep's own summary (written by the sweep, in its own folder) also writes the header of an empty table
    t = pd.read_csv(inputs / "gt" / "layout_table.csv")
    assert list(t.columns) == LAYOUT_COLUMNS and len(t) == 2


def test_reference_only_layout_table_is_a_header_with_the_reason(tmp_path):
    from rotenv.reporting.report import write_study_report
    from rotenv.io.records import load_records

    run_sweep(SweepConfig(axes=("pitch",), step_deg=25.0, episodes=1, env_kwargs={**TINY_GAR, "gar": False}),
              tmp_path / "ref", progress=False)
    df = load_records(tmp_path / "ref")
    assert set(df["angle_deg"]) == {0.0}  # the step is larger than pitch's 20 deg bound
    paths = write_study_report(df, tmp_path / "rep")
    t2 = pd.read_csv(paths["table2_layout"])
    assert list(t2.columns) == LAYOUT_COLUMNS and len(t2) == 0
    md = paths["report"].read_text()
    table2 = md.split("## Table II")[1].split("## Table III")[0]
    assert "no data: the records hold the reference view (angle 0) only" in table2
    assert "no rotated view." in md and "nan %" not in md


def test_out_that_is_a_file_and_the_same_run_twice(inputs, tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    rc, _, err = run_main(["report", inputs / "gt", "--out", f], capsys)
    assert rc == 2 and "is an existing file" in one_error_line(err, "report") and f.read_text() == "x"
    rc, _, err = run_main(["report", inputs / "gt", inputs / "gt" / "records.csv", "--out", tmp_path / "r"], capsys)
    assert rc == 2 and "records of one run" in one_error_line(err, "report") and not (tmp_path / "r").exists()


def test_replay_records_are_skipped_by_name_and_alone_are_an_error(inputs, tmp_path, capsys):
    rp = tmp_path / "replay"
    rp.mkdir()
    df = pd.read_parquet(inputs / "gt" / "records.parquet").assign(axis="replay")
    df.to_csv(rp / "records.csv", index=False)
    rc, text, _ = run_main(["report", inputs / "gt", rp, "--out", tmp_path / "rep"], capsys)
    assert rc == 0 and f"{rp}: skipped" in text and "pooled 1 run(s)" in text
    assert f"{rp}: skipped" in (tmp_path / "rep" / "report.md").read_text()
    rc, _, err = run_main(["report", rp, "--out", tmp_path / "rep2"], capsys)
    assert rc == 2 and "holds roll/pitch/yaw sweep records" in one_error_line(err, "report")
    assert not (tmp_path / "rep2").exists()
