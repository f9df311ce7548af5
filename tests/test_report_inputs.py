"""``rotenv report`` only reads its inputs: it writes into ``--out`` alone (default ``runs/report``), refuses an
``--out`` that is an input folder or lies inside one, writes the header of a table with no rows (and says
why in the Markdown), marks figure panels without data "no data", and answers a folder or file that holds
no records with one clear line.

The expected table columns are written out here (from the report's documented tables), not read from the
module under test."""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pandas as pd
import pytest

from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.cli.main import main

SMALL = {"width": 160, "height": 120, "num_objects": 4, "gar": True}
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


def _run(argv, capsys) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def _one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rotenv report: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two sweep folders: ground-truth depth (no MDE metrics) with a 25 deg step, so pitch and yaw (+-20) hold
    the reference view only; and the sensor model with the ICP stage on roll."""
    root = tmp_path_factory.mktemp("runs")
    run_sweep(SweepConfig(axes=("roll", "pitch"), step_deg=25.0, episodes=1, env_kwargs={**SMALL, "depth": "gt"}),
              root / "gt", progress=False)
    run_sweep(SweepConfig(axes=("roll",), step_deg=15.0, episodes=1,
                          env_kwargs={**SMALL, "depth": "sensor", "pose_stage": "icp"}), root / "sensor", progress=False)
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
    rc, text, _ = _run(["report", inputs / "gt", inputs / "sensor" / "records.parquet", "--out", tmp_path / "rep"],
                       capsys)
    assert rc == 0
    assert _hashes(inputs) == before
    assert (tmp_path / "rep" / "report.md").exists() and str(tmp_path / "rep" / "report.md") in text
    monkeypatch.chdir(tmp_path)
    rc, _, _ = _run(["report", inputs / "gt"], capsys)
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
    rc, _, err = _run(["report", *args, inputs / "sensor", "--out", target], capsys)
    assert rc == 2
    line = _one_error_line(err)
    assert f"--out {target}" in line and str(gt) in line and "never writes into its inputs" in line
    assert _hashes(inputs) == before and not (gt / "report").exists() and not (gt / "a").exists()


def test_out_above_the_inputs_is_allowed(inputs, capsys):
    """The study's layout: the pooled report beside the pipeline folders, in their parent."""
    before = _hashes(inputs)
    rc, _, _ = _run(["report", inputs / "gt", inputs / "sensor", "--out", inputs], capsys)
    assert rc == 0 and (inputs / "report.md").exists()
    after = _hashes(inputs)
    assert {k: v for k, v in after.items() if k in before} == before  # every input file unchanged


def test_empty_tables_are_headers_and_the_markdown_says_why(inputs, tmp_path, capsys):
    """Ground-truth depth without mde_metrics has no Table I and no Table III: their CSVs are the header
    alone (not a 1-byte file) and report.md says why; pitch holds the reference view only."""
    rc, _, _ = _run(["report", inputs / "gt", "--out", tmp_path / "rep"], capsys)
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

    run_sweep(SweepConfig(axes=("pitch",), step_deg=25.0, episodes=1, env_kwargs={**SMALL, "gar": False}),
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


def _panels(monkeypatch, fn, *args):
    """Call a plot function, capturing its figure before it is written: (axes, texts) per panel."""
    import rotenv.reporting.plots as plots

    figs = []
    real = plots.save_figure

    def grab(fig, path, dpi=120):
        figs.append(fig)
        return real(fig, path, dpi)

    monkeypatch.setattr(plots, "save_figure", grab)
    path = fn(*args)
    assert path is not None and Path(path).stat().st_size > 0
    (fig,) = figs
    return [(ax, [t.get_text() for t in ax.texts]) for ax in fig.axes if ax.get_title() or ax.get_xlabel()]


@pytest.mark.parametrize("plot", ["plot_icp_c", "plot_mde_canonical", "plot_icp_c_families"])
def test_panels_without_data_say_no_data(plot, runs, tmp_path, monkeypatch):
    """Every panel either shows data (lines) or says "no data", never empty axes; the pitch panels (the
    reference view only) and the SC-nIoD row (ground-truth depth) say "no data"."""
    import rotenv.reporting.plots as plots
    from rotenv.io.records import load_records

    df = load_records(runs / "gt")
    panels = _panels(monkeypatch, getattr(plots, plot), df, tmp_path)
    assert panels
    for ax, texts in panels:
        says = any(t.startswith("no data") for t in texts)
        assert bool(ax.lines) != says, (plot, ax.get_title(), ax.get_ylabel(), texts)
    for ax, texts in panels:
        if "SC-nIoD" in ax.get_ylabel():
            assert any("no SC-nIoD" in t for t in texts), texts
        elif "pitch" in ax.get_title() or "pitch" in ax.get_xlabel():
            assert any("reference view only" in t or "no SC-nIoD" in t for t in texts), (plot, texts)
    assert any(ax.lines for ax, _ in panels)  # roll has data


# ------------------------------------------------------------------------------------------- bad inputs
def test_folders_and_files_without_records_are_one_clear_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "records.csv").write_bytes(b"hello\x00\xff world\n\x01\x02")
    (tmp_path / "columns").mkdir()
    (tmp_path / "columns" / "records.csv").write_text("a,b,c\n1,2,3\n")
    (tmp_path / "zero").mkdir()
    (tmp_path / "zero" / "records.csv").write_bytes(b"")
    (tmp_path / "pq").mkdir()
    (tmp_path / "pq" / "records.parquet").write_bytes(b"PAR1 not really")
    (tmp_path / "file.txt").write_text("x")
    out = tmp_path / "rep"
    cases = [("empty", ["no records in", "it is empty"]),
             ("other", ["no records in", "notes.txt"]),
             ("garbage", ["records.csv: not readable as a CSV table of records"]),
             ("columns", ["not rotenv records: missing column(s)", "axis", "columns found: a, b, c"]),
             ("columns/records.csv", ["columns found: a, b, c"]),
             ("zero", ["not readable as a CSV table", "0 bytes"]),
             ("pq", ["not readable as a Parquet table"]),
             ("file.txt", ["is not a records file", ".txt"]),
             ("missing", ["no such file or folder"])]
    for name, fragments in cases:
        rc, _, err = _run(["report", tmp_path / name, "--out", out], capsys)
        assert rc == 2, name
        line = _one_error_line(err)
        for f in fragments:
            assert f in line, (name, f, line)
    assert not out.exists()  # nothing written by any of them


def test_out_that_is_a_file_and_the_same_run_twice(inputs, tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    rc, _, err = _run(["report", inputs / "gt", "--out", f], capsys)
    assert rc == 2 and "is an existing file" in _one_error_line(err) and f.read_text() == "x"
    rc, _, err = _run(["report", inputs / "gt", inputs / "gt" / "records.csv", "--out", tmp_path / "r"], capsys)
    assert rc == 2 and "records of one run" in _one_error_line(err) and not (tmp_path / "r").exists()


def test_replay_records_are_skipped_by_name_and_alone_are_an_error(inputs, tmp_path, capsys):
    rp = tmp_path / "replay"
    rp.mkdir()
    df = pd.read_parquet(inputs / "gt" / "records.parquet").assign(axis="replay")
    df.to_csv(rp / "records.csv", index=False)
    rc, text, _ = _run(["report", inputs / "gt", rp, "--out", tmp_path / "rep"], capsys)
    assert rc == 0 and f"{rp}: skipped" in text and "pooled 1 run(s)" in text
    assert f"{rp}: skipped" in (tmp_path / "rep" / "report.md").read_text()
    rc, _, err = _run(["report", rp, "--out", tmp_path / "rep2"], capsys)
    assert rc == 2 and "holds roll/pitch/yaw sweep records" in _one_error_line(err)
    assert not (tmp_path / "rep2").exists()
