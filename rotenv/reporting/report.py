"""Records -> the study's tables and figures (Markdown, CSV, PNG).

One or more sweep folders (one pipeline each) are pooled. A *pipeline* is (depth source, reconstructor
with its kwargs, pose stage); each run also carries the GAR-refined variant in its ``gar_*`` columns, so
every pipeline gives two rows, without and with GAR, as in the study's Table II. Pooling follows the
paper: medians over valid (object, rotated view) pairs of all three axes for the layout errors, the mean
over rotated views for PenRate and the scene-level MDE deltas; the reference view (angle 0) is left out.

* Table I (MDE): SC-nIoD median per axis, scene AbsRel and normal-angle error deltas (rotated - reference,
  means per axis), per depth source.
* Table II (layout/physics): ICP-C, translation drift, scale drift (medians), PenRate delta (mean).
* Table III (propagation): per axis and channel, Pearson r and Spearman rho (with p-value stars) between
  the MDE-side (Sim(3) of the object point clouds) and layout-side (relative layout transform) channels.
* PDE-style triple per axis on the upright-axis error against ground truth (``tilt_err_deg``): mean error
  over the sweep, instability (standard deviation over the sweep) and inconsistency with the base view
  (mean |e(theta) - e(0)|), averaged over objects.
* Fig. 5 style: SC-nIoD and canonical rotation error against angle; Fig. 6 style: ICP-C against angle
  per pipeline family (one-stage, two-stage), without and with GAR.
Best values (lowest) are bold.
"""
from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from rotenv.camera import AXES  # noqa: E402

AXIS_LETTER = {"roll": "r", "pitch": "p", "yaw": "y"}
#: the columns of each table, also when it has no rows (its CSV is then the header alone)
LAYOUT_COLUMNS = ("stage", "pipeline", "rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift",
                  "pen_rate_delta", "valid_pairs", "all_pairs")
PER_AXIS_COLUMNS = ("pipeline", "axis", "icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "valid_pairs")
MDE_COLUMNS = ("depth",) + tuple(f"{m}_{AXIS_LETTER[a]}" for m in ("sc_niod", "abs_rel_delta", "normal_err_delta_deg")
                                 for a in AXES)
PDE_COLUMNS = ("pipeline", "axis", "mean_err_deg", "instability_deg", "inconsistency_deg", "series")
PROPAGATION_COLUMNS = ("pipeline", "axis", "channel", "pearson_r", "pearson_p", "spearman_rho", "spearman_p", "n",
                       "stars", "spearman_stars")
#: columns a records file must have to be reported (what every sweep writes)
REPORT_COLUMNS = ("episode", "axis", "angle_deg", "object", "valid", "depth", "reconstructor", "icp_c_deg",
                  "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta")


# ----------------------------------------------------------------------------------------------- labels
def _kw_label(kw) -> str:
    kw = str(kw)
    if kw in ("{}", "", "nan", "None"):
        return ""
    try:
        d = json.loads(kw)
        return "[" + ",".join(f"{k}={v}" for k, v in d.items()) + "]"
    except (json.JSONDecodeError, AttributeError):
        return kw


def pipeline_label(row: pd.Series | dict, with_gar: bool) -> str:
    """Study-style name, e.g. ``GTdep-geometric``, ``SENSORdep-prior_bias[alpha=0.5]-ICP-GAR``."""
    depth = {"gt": "GTdep", "sensor": "SENSORdep"}.get(str(row["depth"]), f"{str(row['depth']).upper()}dep")
    name = f"{depth}-{row['reconstructor']}{_kw_label(row.get('reconstructor_kwargs', ''))}"
    stage = row.get("pose_stage", None)
    if isinstance(stage, str) and stage not in ("", "None", "none", "nan"):
        name += f"-{stage.upper()}"
    return name + ("-GAR" if with_gar else "")


def _stage(row) -> str:
    stage = row.get("pose_stage", None)
    return "two-stage" if isinstance(stage, str) and stage not in ("", "None", "none", "nan") else "one-stage"


def _group_cols(df: pd.DataFrame) -> list[str]:
    return [c for c in ("depth", "reconstructor", "reconstructor_kwargs", "pose_stage") if c in df]


def _rotated(df: pd.DataFrame) -> pd.DataFrame:
    return df[df["angle_deg"] != 0]


def _axes(df: pd.DataFrame) -> list[str]:
    present = set(df["axis"])
    return [a for a in AXES if a in present]


def _groups(df: pd.DataFrame):
    cols = _group_cols(df)
    for key, g in df.groupby(cols, dropna=False, sort=True):
        yield dict(zip(cols, key if isinstance(key, tuple) else (key,))), g


def _has(df: pd.DataFrame, col: str) -> bool:
    return col in df and df[col].notna().any()


def _scene_rows(g: pd.DataFrame) -> pd.DataFrame:
    keys = [c for c in ("scene", "seed", "episode", "axis", "angle_deg", "view") if c in g]
    return g.drop_duplicates(keys)


# ----------------------------------------------------------------------------------------------- tables
def layout_table(df: pd.DataFrame) -> pd.DataFrame:
    """Table II: one row per pipeline and GAR variant, with the number of valid pairs."""
    rows = []
    rot = _rotated(df)
    for meta, g in _groups(rot):
        v = g[g["valid"]]
        scene = _scene_rows(g)
        variants = [(False, "")] + ([(True, "gar_")] if _has(v, "gar_icp_c_deg") else [])
        for with_gar, p in variants:
            rows.append({
                "stage": _stage(meta),
                "pipeline": pipeline_label(meta, with_gar),
                "rot_icp_c_deg": v[f"{p}icp_c_deg"].median(),
                "rot_err_deg": v[f"{p}rot_err_deg"].median(),
                "trans_drift": v[f"{p}trans_drift"].median(),
                "scale_drift": v[f"{p}scale_drift"].median(),
                "pen_rate_delta": scene[f"{p}pen_rate_delta"].mean(),
                "valid_pairs": int(len(v)),
                "all_pairs": int(len(g)),
            })
    out = pd.DataFrame(rows, columns=list(LAYOUT_COLUMNS))
    return out.sort_values(["stage", "pipeline"], kind="stable").reset_index(drop=True) if len(out) else out


def per_axis_table(df: pd.DataFrame) -> pd.DataFrame:
    """Medians per axis of the layout errors (valid rotated pairs), per pipeline."""
    rows = []
    for meta, g in _groups(_rotated(df)):
        v = g[g["valid"]]
        for axis in _axes(v):
            a = v[v["axis"] == axis]
            row = {"pipeline": pipeline_label(meta, False), "axis": axis, "icp_c_deg": a["icp_c_deg"].median()}
            if _has(a, "gar_icp_c_deg"):
                row["gar_icp_c_deg"] = a["gar_icp_c_deg"].median()
            row.update(rot_err_deg=a["rot_err_deg"].median(), trans_drift=a["trans_drift"].median(),
                       scale_drift=a["scale_drift"].median(), valid_pairs=int(len(a)))
            rows.append(row)
    return pd.DataFrame(rows) if rows else pd.DataFrame(columns=list(PER_AXIS_COLUMNS))


def mde_table(df: pd.DataFrame) -> pd.DataFrame:
    """Table I: per depth source, SC-nIoD median per axis and scene AbsRel / NormErr delta means per axis."""
    if not _has(df, "sc_niod"):
        return pd.DataFrame(columns=list(MDE_COLUMNS))
    rows = []
    rot = _rotated(df)
    for depth, g in rot.groupby("depth", sort=True):
        row = {"depth": pipeline_label({"depth": depth, "reconstructor": ""}, False).rstrip("-")}
        v = g[g["valid"]]
        scene = _scene_rows(g)
        for axis in AXES:
            row[f"sc_niod_{AXIS_LETTER[axis]}"] = v.loc[v["axis"] == axis, "sc_niod"].median()
        for axis in AXES:
            row[f"abs_rel_delta_{AXIS_LETTER[axis]}"] = scene.loc[scene["axis"] == axis, "abs_rel_delta"].mean() \
                if "abs_rel_delta" in scene else np.nan
        for axis in AXES:
            row[f"normal_err_delta_deg_{AXIS_LETTER[axis]}"] = \
                scene.loc[scene["axis"] == axis, "normal_err_delta_deg"].mean() if "normal_err_delta_deg" in scene else np.nan
        rows.append(row)
    return pd.DataFrame(rows, columns=list(MDE_COLUMNS))


def pde_table(df: pd.DataFrame, col: str = "tilt_err_deg") -> pd.DataFrame:
    """Per pipeline, GAR variant and axis: (mean error, instability, inconsistency) of ``col`` over sweeps.

    Per (scene, seed, episode, object, axis) series e(theta) over the sweep's valid views (episodes count from 0
    in every scene and object names repeat, so a series is keyed by all of them): mean error = mean e;
    instability = std e; inconsistency = mean |e(theta) - e(0)| over rotated views. Averaged over series."""
    if not _has(df, col):
        return pd.DataFrame(columns=list(PDE_COLUMNS))
    rows = []
    series_keys = [k for k in ("scene", "seed", "episode", "object") if k in df]
    for meta, g in _groups(df):
        variants = [(False, col)] + ([(True, f"gar_{col}")] if _has(g, f"gar_{col}") else [])
        for with_gar, c in variants:
            for axis in _axes(g):
                trip = []
                for _, s in g[(g["axis"] == axis) & g["valid"]].groupby(series_keys):
                    base = s.loc[s["angle_deg"] == 0, c]
                    e = s[c].dropna()
                    if len(e) < 2 or base.empty or not np.isfinite(base.iloc[0]):
                        continue
                    rotv = s.loc[s["angle_deg"] != 0, c].dropna()
                    trip.append((e.mean(), e.std(ddof=0), (rotv - base.iloc[0]).abs().mean()))
                if trip:
                    m = np.mean(trip, axis=0)
                    rows.append({"pipeline": pipeline_label(meta, with_gar), "axis": axis, "mean_err_deg": m[0],
                                 "instability_deg": m[1], "inconsistency_deg": m[2], "series": len(trip)})
    return pd.DataFrame(rows, columns=list(PDE_COLUMNS))


def propagation_tables(df: pd.DataFrame) -> pd.DataFrame:
    """Table III for every pipeline that has the matched channels (``mde_*`` and ``lay_*`` columns)."""
    from rotenv.metrics.propagation import CHANNELS, propagation_table

    if not all(f"mde_{c}" in df and f"lay_{c}" in df for c in CHANNELS):
        return pd.DataFrame(columns=list(PROPAGATION_COLUMNS))
    out = []
    for meta, g in _groups(_rotated(df)):
        v = g[g["valid"]]
        if not v[[f"mde_{c}" for c in CHANNELS]].notna().any().any():
            continue
        t = propagation_table(v)
        t.insert(0, "pipeline", pipeline_label(meta, False))
        out.append(t)
    return pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=list(PROPAGATION_COLUMNS))


# ----------------------------------------------------------------------------------------------- markdown
def _md(df: pd.DataFrame, floatfmt: str = ".4f", bold_min: tuple[str, ...] = (), why: str = "") -> str:
    """A Markdown table; a table with no rows is one line saying so, and ``why``."""
    if df is None or not len(df):
        return f"_(no data: {why})_" if why else "_(no data)_"
    cols = list(df.columns)
    best = {c: df[c].min() for c in bold_min if c in df and df[c].notna().any()}
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            x = r[c]
            if isinstance(x, (float, np.floating)):
                s = "n/a" if not np.isfinite(x) else format(x, floatfmt)
                if c in best and np.isfinite(x) and np.isclose(x, best[c], rtol=0, atol=1e-12):
                    s = f"**{s}**"
            else:
                s = str(x)
            cells.append(s)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _why_no_rows(df: pd.DataFrame, table: str) -> str:
    """Why ``table`` ("layout", "mde", "pde") has no rows for the records ``df``, in words for the report."""
    if not len(df):
        return "no records"
    if table == "mde" and not _has(df, "sc_niod"):
        return ("the records have no MDE-side metrics (SC-nIoD, AbsRel, normal error): they are recorded when the "
                "depth source is not ground truth (e.g. `--depth sensor`) or with the env option mde_metrics=True")
    if table == "pde" and not _has(df, "tilt_err_deg"):
        return "the records have no upright-axis error (tilt_err_deg)"
    if not len(_rotated(df)):
        return "the records hold the reference view (angle 0) only, so there is no rotated view to compare with it"
    if table == "pde":
        return ("no (scene, seed, episode, object) series has the reference view and another valid view on the same axis "
                "(objects that leave the view are not valid)")
    return "no valid (object, rotated view) pair"


_NO_VALID = "no valid object\nin the rotated views"
_REF_ONLY = "reference view only:\nthe angle step exceeds\nthis axis's bound"


def _panel(v: pd.DataFrame, df: pd.DataFrame, axis: str) -> tuple[pd.DataFrame, str]:
    """The valid rows ``v`` of one axis for a figure panel, and what the panel says when it gets none: an axis
    with the reference view only (no rotated view) draws nothing."""
    if not (df.loc[df["axis"] == axis, "angle_deg"] != 0).any():
        return v.iloc[0:0], _REF_ONLY
    return v[v["axis"] == axis], _NO_VALID


def _legend(axes, **kw) -> None:
    """The legend on the last panel of ``axes`` that has labelled lines (none when no panel has)."""
    for ax in reversed(list(axes)):
        if ax.get_legend_handles_labels()[0]:
            ax.legend(**kw)
            return


def _no_data(ax, why: str = "") -> None:
    """Mark a figure panel that got no data (instead of leaving empty axes)."""
    if ax.has_data():
        return
    ax.text(0.5, 0.5, "no data" + (f"\n{why}" if why else ""), transform=ax.transAxes, ha="center",
            va="center", fontsize=9, color="0.35")
    ax.set_xticks([])
    ax.set_yticks([])


def _prop_md(t: pd.DataFrame) -> str:
    if not len(t):
        return "_(no pipeline with a non-ground-truth depth source and matched channels)_"
    show = t.copy()
    show["pearson_r"] = [f"{r:.3f}{s}" if np.isfinite(r) else "n/a" for r, s in zip(t["pearson_r"], t["stars"])]
    show["spearman_rho"] = [f"{r:.3f}{s}" if np.isfinite(r) else "n/a"
                            for r, s in zip(t["spearman_rho"], t["spearman_stars"])]
    return _md(show[["pipeline", "axis", "channel", "pearson_r", "spearman_rho", "n"]])


def write_summary(df: pd.DataFrame, out_dir: Path, title: str = "rotenv sweep") -> Path:
    """``summary.md`` + ``layout_table.csv`` for one sweep folder (Table II and per-axis medians)."""
    out_dir = Path(out_dir)
    lt = layout_table(df)
    lt.to_csv(out_dir / "layout_table.csv", index=False)
    rot = _rotated(df)
    text = [f"# {title}", "", _coverage(df, rot), "",
            "## Layout consistency (Table II style)", "",
            "Axis-pooled medians over valid (object, rotated view) pairs; PenRate delta is the mean over rotated "
            "views of PenRate(rotated) - PenRate(reference). Lower is better; best in bold.", "",
            _md(lt, bold_min=("rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta"),
                why=_why_no_rows(df, "layout")), "",
            "## Per axis (medians)", "", _md(per_axis_table(df), why=_why_no_rows(df, "layout")), ""]
    path = out_dir / "summary.md"
    path.write_text("\n".join(text))
    return path


def _coverage(df: pd.DataFrame, rot: pd.DataFrame) -> str:
    spans, empty = [], []
    for ax in _axes(df):
        a = df.loc[df["axis"] == ax, "angle_deg"]
        spans.append(f"{ax} {a.min():g}..{a.max():g}")
        if not (a != 0).any():
            empty.append(ax)
    passing = (f"{100 * rot['valid'].mean():.1f} % of (object, rotated view) pairs pass the visibility filter"
               if len(rot) else "no rotated view")
    text = f"{df['episode'].nunique()} episode(s), angles (deg) {', '.join(spans)}; {passing}."
    if empty:
        text += (f" **{', '.join(empty)}: the reference view only** (the angle step is larger than the axis's "
                 "bound), so its columns are empty.")
    return text


def _findings_md(df: pd.DataFrame, found: pd.DataFrame, trained: pd.DataFrame) -> list[str]:
    """The findings section (study vs rotenv, learned pipelines) and the upright- vs augmented-training table."""
    if not (df["reconstructor"] == "learned").any():
        return ["## Findings", "", "The findings table compares the study's five findings with rotenv's `learned` "
                "pipelines; these records have none (run `rotenv study`).", ""]
    table = ["| finding | comparison | study | rotenv | reproduces |", "|---|---|---|---|---|"] + [
        f"| {r.finding} | {r.comparison} | {r.study} | {r.rotenv} | **{r.reproduces}** |" for r in found.itertuples()]
    out = ["## Findings: the study's five, with rotenv's learned models", "",
           "Study numbers: arXiv 2606.22987 (SAM 3D Objects, MoGe, FoundationPose on Aria Digital Twin). rotenv: its "
           "`learned` reconstructor trained on upright views, on ground-truth depth (`gt`) and on its own monocular "
           "depth network (`learned`), one-stage and with the `icp` pose stage; medians as in Table II. "
           "'reproduces' is about the direction only.", "", *table, ""]
    if len(trained):
        out += ["## Beyond the study: trained on upright vs rotated views", "",
                "The `learned` reconstructor with its upright weights and with `weights=augmented` (trained on the "
                "action box's rotations): ICP-C over rotated views (without / with GAR) and the upright-axis error "
                "against the truth at angle 0 (what training on rotations costs there) and over rotated views.", "",
                _md(trained, floatfmt=".3f"), ""]
    return out


def write_study_report(df: pd.DataFrame, out_dir: Path, title: str = "rotenv study report",
                       sources: Sequence[str] = (), skipped: Sequence[str] = ()) -> dict:
    """All tables (Markdown ``report.md`` + CSVs) and figures for pooled records of several pipelines,
    written into ``out_dir`` only. A table with no rows is written as its header, and ``report.md`` says
    why it is empty. ``sources``: where the records came from, ``skipped``: notes on inputs left out (both
    listed in ``report.md``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = df[df["axis"].isin(AXES)]  # sweep axes only (replays have their own drift report)
    if not len(df):
        raise ValueError("no roll/pitch/yaw sweep records to report (replay folders have their own summary.md)")
    from rotenv.reporting.findings import findings_table, training_comparison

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
            _coverage(df, _rotated(df)), "",
            "Pipelines: " + ", ".join(sorted({pipeline_label(m, False) for m, _ in _groups(df)})) + ".", "",
            "## Table I: object-level MDE errors", "",
            "SC-nIoD: raw axis-pooled medians over rotated views (valid objects). Scene deltas: means per axis of "
            "metric(rotated) - metric(reference). With ground-truth depth the scene deltas are 0 and SC-nIoD shows its "
            "floor (the Chamfer distance of two discrete samplings of one surface; it grows as the image shrinks: measured ~0.003 at 640x480, ~0.005 at 320x240, ~0.012 at 160x120).", "",
            _md(t1, bold_min=tuple(c for c in t1.columns if c != "depth"), why=_why_no_rows(df, "mde")), "",
            "## Table II: layout consistency and physical plausibility", "",
            "Rot = ICP-C (deg), Trans = normalised translation drift, Scale = fractional scale drift: medians over "
            "valid (object, rotated view) pairs of all axes; PenRate delta: mean over rotated views.", "",
            _md(t2, bold_min=("rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta"),
                why=_why_no_rows(df, "layout")), "",
            "## Table III: direction-resolved error propagation", "",
            "Pearson r and Spearman rho between matched MDE-side and layout-side channels over the same valid pairs; "
            "* p<0.05, ** p<0.01, *** p<0.001 (the p-values themselves are in table3_propagation.csv).", "", _prop_md(t3), "",
            "## PDE-style triple (upright-axis error against ground truth, deg)", "",
            "Per axis: mean error over the sweep, instability (std over the sweep), inconsistency with the base view "
            "(mean |e(theta) - e(0)|); averaged over (scene, seed, episode, object) series.", "",
            _md(pde, floatfmt=".3f", bold_min=("mean_err_deg", "instability_deg", "inconsistency_deg"),
                why=_why_no_rows(df, "pde")), "",
            *_findings_md(df, found, trained),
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
    for x in inputs:
        df = load_records(Path(x), required=REPORT_COLUMNS)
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
        frames.append(df)
        used.append(str(x))
    if not frames:
        raise RotenvInputError(f"none of {', '.join(map(str, inputs))} holds roll/pitch/yaw sweep records; "
                               f"expected folders written by `rotenv sweep` (or `rotenv study`)")
    return write_study_report(pd.concat(frames, ignore_index=True), out, title=title, sources=used, skipped=skipped)


# ----------------------------------------------------------------------------------------------- figures
def save_figure(fig, path: Path, dpi: int = 120) -> Path:
    """Lay out, write and close a matplotlib figure; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def _median_band(ax, d: pd.DataFrame, col: str, label: str, colour, style: str = "-o") -> None:
    if not _has(d, col):
        return
    g = d.groupby("angle_deg")[col]
    med, q1, q3 = g.median(), g.quantile(0.25), g.quantile(0.75)
    ax.plot(med.index, med.values, style, ms=3, color=colour, label=label)
    ax.fill_between(med.index, q1.values, q3.values, color=colour, alpha=0.12, lw=0)


def plot_icp_c(df: pd.DataFrame, out_dir: Path) -> Path:
    """ICP-C against angle, one panel per axis, median and inter-quartile band, without and with GAR."""
    axes_present = _axes(df)
    fig, axs = plt.subplots(1, len(axes_present), figsize=(4.2 * len(axes_present), 3.4), squeeze=False)
    v = df[df["valid"]]
    for ax, axis in zip(axs[0], axes_present):
        d, why = _panel(v, df, axis)
        _median_band(ax, d, "icp_c_deg", "layout", "tab:red")
        _median_band(ax, d, "gar_icp_c_deg", "layout + GAR", "tab:blue")
        ax.set_title(f"{axis} sweep")
        ax.set_xlabel(f"{axis} angle (deg)")
        ax.grid(alpha=0.3)
        _no_data(ax, why)
    axs[0][0].set_ylabel("ICP-C (deg), median and IQR")
    _legend(axs[0], loc="upper center", fontsize=8)
    fig.suptitle(f"Layout rotation consistency vs camera rotation ({', '.join(sorted(set(df['reconstructor'])))},"
                 f" {', '.join(sorted(set(df['depth'])))} depth)", fontsize=10)
    return save_figure(fig, Path(out_dir) / "icp_c.png")


def plot_mde_canonical(df: pd.DataFrame, out_dir: Path) -> Path | None:
    """Fig. 5 style: SC-nIoD (top, per depth source) and canonical rotation error (bottom, per pipeline)."""
    if not (_has(df, "sc_niod") or _has(df, "rot_can_deg")):
        return None
    axes_present = _axes(df)
    fig, axs = plt.subplots(2, len(axes_present), figsize=(4.2 * len(axes_present), 6.2), squeeze=False)
    v = df[df["valid"]]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, axis in enumerate(axes_present):
        d, why = _panel(v, df, axis)
        for k, (depth, g) in enumerate(d.groupby("depth", sort=True)):
            _median_band(axs[0][j], g.drop_duplicates(["episode", "object", "angle_deg"]), "sc_niod",
                         pipeline_label({"depth": depth, "reconstructor": ""}, False).rstrip("-"), colours[k % 10])
        for k, (meta, g) in enumerate(_groups(d)):
            _median_band(axs[1][j], g, "rot_can_deg", pipeline_label(meta, False), colours[k % 10])
        axs[0][j].set_title(f"{axis} sweep")
        axs[1][j].set_xlabel(f"{axis} angle (deg)")
        for r in (0, 1):
            axs[r][j].grid(alpha=0.3)
        _no_data(axs[0][j], "no SC-nIoD in the records\n(ground-truth depth\nwithout mde_metrics)"
                 if not _has(df, "sc_niod") else why)
        _no_data(axs[1][j], "no canonical rotation error\nin the records" if not _has(df, "rot_can_deg") else why)
    axs[0][0].set_ylabel("SC-nIoD (median, IQR)")
    axs[1][0].set_ylabel("canonical rotation error (deg)")
    for r in (0, 1):
        _legend(axs[r], fontsize=7)
    return save_figure(fig, Path(out_dir) / "fig5_mde_canonical.png")


def plot_icp_c_families(df: pd.DataFrame, out_dir: Path) -> Path:
    """Fig. 6 style: ICP-C against angle; rows one-stage / two-stage, one line per pipeline (+ GAR dashed)."""
    axes_present = _axes(df)
    stages = [s for s in ("one-stage", "two-stage") if any(_stage(m) == s for m, _ in _groups(df))]
    fig, axs = plt.subplots(len(stages), len(axes_present), figsize=(4.2 * len(axes_present), 3.2 * len(stages)),
                            squeeze=False)
    v = df[df["valid"]]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (meta, g) in enumerate(_groups(v)):
        r = stages.index(_stage(meta))
        for j, axis in enumerate(axes_present):
            d, _ = _panel(g, df, axis)
            _median_band(axs[r][j], d, "icp_c_deg", pipeline_label(meta, False), colours[k % 10])
            _median_band(axs[r][j], d, "gar_icp_c_deg", pipeline_label(meta, True), colours[k % 10], style="--s")
    for r, stage in enumerate(stages):
        axs[r][0].set_ylabel(f"{stage}: ICP-C (deg)")
        for j, axis in enumerate(axes_present):
            axs[r][j].grid(alpha=0.3)
            axs[r][j].set_title(f"{stage}, {axis} sweep", fontsize=9)
            axs[r][j].set_xlabel(f"{axis} angle (deg)")
            _no_data(axs[r][j], _panel(v, df, axis)[1])
        _legend(axs[r], fontsize=6)
    return save_figure(fig, Path(out_dir) / "fig6_icp_c.png")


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
                    + _md(tab.reset_index()) + "\n")
    return summary, plot
