"""Records -> the study-style reports: a sweep's ``summary.md`` (with ``layout_table.csv``, ``icp_c.png`` and
``grid_table.csv`` for combined rotations), and the pooled study report (``report.md``, every table as CSV, Figs.
5-6) of one or more sweep folders (one pipeline each), written outside its inputs.
"""
from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import pandas as pd

from rotenv.camera import AXES
from rotenv.reporting.findings import findings_table, training_comparison
from rotenv.reporting.grouping import (NOT_RECORDED, SETTING_COLUMNS, pipeline_groups, pipeline_label, rotated_views,
                                       with_pipeline_settings)
from rotenv.reporting.markdown import coverage_line, findings_md, gravity_md, md_table, propagation_md, why_no_rows
from rotenv.reporting.plots import plot_icp_c, plot_icp_c_families, plot_mde_canonical
from rotenv.reporting.tables import layout_table, mde_table, pde_table, per_axis_table, propagation_tables

#: columns a records file must have to be reported (what every sweep writes)
REPORT_COLUMNS = ("episode", "axis", "angle_deg", "object", "valid", "depth", "reconstructor", "icp_c_deg",
                  "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta")


def write_summary(df: pd.DataFrame, out_dir: Path, title: str = "rotenv sweep") -> Path:
    """``summary.md`` + ``layout_table.csv`` for one sweep folder (Table II and per-axis medians)."""
    out_dir = Path(out_dir)
    df = with_pipeline_settings(df)
    lt = layout_table(df)
    lt.to_csv(out_dir / "layout_table.csv", index=False)
    rot = rotated_views(df)
    text = [f"# {title}", "", coverage_line(df, rot), "",
            "## Layout consistency (Table II style)", "",
            "Axis-pooled medians over valid (object, rotated view) pairs; PenRate delta is the mean over rotated "
            "views of PenRate(rotated) - PenRate(reference). Lower is better; best in bold.", "",
            md_table(lt, bold_min=("rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta"),
                     why=why_no_rows(df, "layout")), "",
            "## Per axis (medians)", "", md_table(per_axis_table(df), why=why_no_rows(df, "layout")), "",
            *gravity_md(df)]
    path = out_dir / "summary.md"
    path.write_text("\n".join(text))
    return path


def write_study_report(df: pd.DataFrame, out_dir: Path, title: str = "rotenv study report",
                       sources: Sequence[str] = (), skipped: Sequence[str] = ()) -> dict:
    """All tables (Markdown ``report.md`` + CSVs) and figures for pooled records of several pipelines,
    written into ``out_dir`` only. A table with no rows is written as its header, and ``report.md`` says
    why it is empty. ``sources``: where the records came from, ``skipped``: notes on inputs left out (both
    listed in ``report.md``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = df[df["axis"].isin(AXES)]  # sweep axes only (replays have their own drift report)
    df = with_pipeline_settings(df)  # records that differ in a setting are separate pipelines, named apart
    if not len(df):
        raise ValueError("no roll/pitch/yaw sweep records to report (replay folders have their own summary.md)")
    t1, t2, t3, pde = mde_table(df), layout_table(df), propagation_tables(df), pde_table(df)
    found, trained = findings_table(df), training_comparison(df)
    paths = {}
    for name, t in (("table1_mde", t1), ("table2_layout", t2), ("table3_propagation", t3), ("pde_triple", pde),
                    ("findings", found), ("training_comparison", trained)):
        p = out / f"{name}.csv"
        t.to_csv(p, index=False)
        paths[name] = p
    figs = {"fig5_mde_canonical": plot_mde_canonical(df, out), "fig6_icp_c": plot_icp_c_families(df, out)}
    paths.update({k: v for k, v in figs.items() if v is not None})
    text = [f"# {title}", ""] + ([f"Records: {', '.join(f'`{x}`' for x in sources)}.", ""] if sources else []) + (
        [f"Skipped: {'; '.join(skipped)}.", ""] if skipped else []) + [
            coverage_line(df, rotated_views(df)), "",
            "Pipelines: " + ", ".join(sorted({pipeline_label(m, False) for m, _ in pipeline_groups(df)})) + ".", "",
            "## Table I: object-level MDE errors", "",
            "SC-nIoD: raw axis-pooled medians over rotated views (valid objects). Scene deltas: means per axis of "
            "metric(rotated) - metric(reference). With ground-truth depth the scene deltas are 0 and SC-nIoD shows its "
            "floor (the Chamfer distance of two discrete samplings of one surface; it grows as the image shrinks: measured ~0.003 at 640x480, ~0.005 at 320x240, ~0.012 at 160x120).", "",
            md_table(t1, bold_min=tuple(c for c in t1.columns if c != "depth"), why=why_no_rows(df, "mde")), "",
            "## Table II: layout consistency and physical plausibility", "",
            "Rot = ICP-C (deg), Trans = normalised translation drift, Scale = fractional scale drift: medians over "
            "valid (object, rotated view) pairs of all axes; PenRate delta: mean over rotated views.", "",
            md_table(t2, bold_min=("rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta"),
                     why=why_no_rows(df, "layout")), "",
            "## Table III: direction-resolved error propagation", "",
            "Pearson r and Spearman rho between matched MDE-side and layout-side channels over the same valid pairs; "
            "* p<0.05, ** p<0.01, *** p<0.001 (the p-values themselves are in table3_propagation.csv).", "",
            propagation_md(t3), "",
            "## PDE-style triple (upright-axis error against ground truth, deg)", "",
            "Per axis: mean error over the sweep, instability (std over the sweep), inconsistency with the base view "
            "(mean |e(theta) - e(0)|); averaged over (scene, seed, episode, object) series.", "",
            md_table(pde, floatfmt=".3f", bold_min=("mean_err_deg", "instability_deg", "inconsistency_deg"),
                     why=why_no_rows(df, "pde")), "",
            *findings_md(df, found, trained),
            "## Figures", ""]
    for k, p in figs.items():
        if p is not None:
            text.append(f"![{k}]({p.name})")
        elif k == "fig5_mde_canonical":
            text.append("Fig. 5 (SC-nIoD and canonical rotation error against angle) is not drawn: the records have "
                        "neither sc_niod nor rot_can_deg.")
    path = out / "report.md"
    path.write_text("\n".join(text) + "\n")
    paths["report"] = path
    return paths


# ----------------------------------------------------------------------------------------------- from folders
#: where ``rotenv report`` writes when no --out is given (never one of its inputs)
DEFAULT_REPORT_DIR = Path("runs/report")


def _input_folder(path: Path) -> Path:
    return path if path.is_dir() else path.parent


def check_report_out(out_dir: str | Path, inputs: Sequence[str | Path]) -> Path:
    """``out_dir`` for a report of ``inputs``: refused (:class:`~rotenv.errors.InvalidOutputError`) when it is a
    file, or equals or lies inside an input folder (a folder given, or the folder of a records file given):
    a report never writes into its inputs."""
    from rotenv.errors import InvalidOutputError
    from rotenv.io.records import check_output_dir

    out = check_output_dir(out_dir)
    o = out.resolve()
    for x in inputs:
        x = Path(x)
        folder = _input_folder(x)
        f = folder.resolve()
        if o == f or f in o.parents:
            where = "is" if o == f else "lies inside"
            whose = f"the input folder {folder}" if x.is_dir() else f"{folder}, the folder of the input {x}"
            raise InvalidOutputError(f"--out {out} {where} {whose}; a report never writes into its inputs: give "
                                     f"an --out outside {folder}")
    return out


def write_report(inputs: Sequence[str | Path], out_dir: str | Path = DEFAULT_REPORT_DIR,
                 title: str = "rotenv study report", on_skip: Callable[[str], None] | None = None) -> dict:
    """Pool the sweep records of ``inputs`` (sweep folders, or their ``records.csv`` / ``records.parquet``)
    into :func:`write_study_report` in ``out_dir``. Nothing is written into an input folder: ``out_dir`` may
    not be one or lie inside one, and every input is read (and checked) before anything is written.
    Inputs without roll/pitch/yaw records (replays) are skipped: ``on_skip`` gets a one-line note for each
    (default: a ``UserWarning``), and ``report.md`` lists them."""
    from rotenv.errors import RotenvInputError
    from rotenv.io.records import load_records, records_path

    if not inputs:
        raise RotenvInputError("no input folders given; expected one or more sweep folders")
    seen: dict[Path, str] = {}
    for x in inputs:
        records_path(Path(x))  # it exists and is a records file (or a folder that holds one)
        folder = _input_folder(Path(x)).resolve()
        if folder in seen:
            raise RotenvInputError(f"{seen[folder]} and {x} are the records of one run ({_input_folder(Path(x))}); "
                                   f"give each run once")
        seen[folder] = str(x)
    out = check_report_out(out_dir, inputs)
    frames, used, skipped = [], [], []
    fingerprints: dict[str, str] = {}
    for x in inputs:
        df = load_records(Path(x), required=REPORT_COLUMNS)
        fp = records_fingerprint(df)
        if fp in fingerprints:
            raise RotenvInputError(f"{fingerprints[fp]} and {x} hold the same records (copies of one run?); pooling "
                                   f"them would count every pair twice: give each run once")
        fingerprints[fp] = str(x)
        if not df["axis"].isin(AXES).any():
            found = ", ".join(sorted(map(str, pd.unique(df["axis"])))) or "(no rows)"
            note = (f"{x}: skipped, it holds no roll/pitch/yaw sweep records (axis: {found}; a replay has its own "
                    f"summary.md)")
            skipped.append(note)
            if on_skip is None:
                warnings.warn(note, stacklevel=2)
            else:
                on_skip(note)
            continue
        for c in SETTING_COLUMNS:  # records from before a setting was recorded: never pooled with those that have it
            if c not in df:
                df[c] = NOT_RECORDED
        df["run"] = str(x)
        frames.append(df)
        used.append(str(x))
    if not frames:
        raise RotenvInputError(f"none of {', '.join(map(str, inputs))} holds roll/pitch/yaw sweep records; "
                               f"expected folders written by `rotenv sweep` (or `rotenv study`)")
    return write_study_report(pd.concat(frames, ignore_index=True), out, title=title, sources=used, skipped=skipped)


def records_fingerprint(df: pd.DataFrame) -> str:
    """A hash of a run's records, timing columns aside: two inputs with the same one are copies of one run
    (sweeps are deterministic, so a rerun of one configuration is a copy too)."""
    import hashlib

    d = df.drop(columns=[c for c in ("step_ms", "run") if c in df])
    d = d[sorted(d.columns)].reset_index(drop=True)
    h = hashlib.sha256(",".join(d.columns).encode())
    h.update(pd.util.hash_pandas_object(d.astype(str), index=False).values.tobytes())
    return h.hexdigest()


def write_sweep_report(df: pd.DataFrame, out: Path, title: str) -> tuple[Path, Path | None]:
    """A sweep's ``summary.md`` (single-axis tables, and a table of the combined rotations) and ``icp_c.png``,
    plus ``grid_table.csv`` when the records hold combined rotations; returns (summary, plot or None)."""
    single = df[df["axis"].isin(AXES)] if len(df) else df
    summary, plot = out / "summary.md", None
    if len(single):
        summary = write_summary(single, out, title=title)
        plot = plot_icp_c(single, out)
    else:
        summary.write_text(f"# {title}\n\nNo single-axis views in this sweep.\n")
    grid = df[df["axis"] == "grid"] if len(df) else df
    if len(grid):
        v = grid[grid["valid"]]
        cols = [c for c in ("icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift") if c in v]
        tab = v.groupby("view", sort=False)[cols].median()
        tab.insert(0, "angle_deg", grid.groupby("view", sort=False)["angle_deg"].first())
        tab["valid_pairs"] = v.groupby("view", sort=False).size()
        tab = tab.reindex(grid["view"].unique())
        tab["valid_pairs"] = tab["valid_pairs"].fillna(0).astype(int)
        tab.reset_index().to_csv(out / "grid_table.csv", index=False)
        with summary.open("a") as f:
            f.write("\n## Combined rotations (grid; medians over valid object pairs)\n\n"
                    + md_table(tab.reset_index()) + "\n")
    return summary, plot
