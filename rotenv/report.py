"""Records -> paper-style summaries (Markdown) and plots.

Table II style (the study's layout table): axis-pooled medians over valid (object, rotated view) pairs of
ICP-C (deg), normalised translation drift and scale drift, and the mean PenRate delta over rotated views;
one row per pipeline, without and with GAR. The reference view (angle 0) is excluded from the pooling.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

AXIS_ORDER = ("roll", "pitch", "yaw")


def pipeline_label(row: pd.Series | dict, with_gar: bool) -> str:
    depth = {"gt": "GTdep", "sensor": "SENSORdep"}.get(str(row["depth"]), f"{row['depth']}dep")
    name = f"{depth}-{row['reconstructor']}"
    kw = str(row.get("reconstructor_kwargs", "{}"))
    if kw not in ("{}", "", "nan"):
        name += kw.replace('"', "").replace(" ", "")
    return name + ("-GAR" if with_gar else "")


def layout_table(df: pd.DataFrame) -> pd.DataFrame:
    """One row per pipeline variant: pooled medians (and the number of valid pairs)."""
    rows = []
    rot = df[(df["angle_deg"] != 0)]
    group_cols = [c for c in ("reconstructor", "reconstructor_kwargs", "depth") if c in rot]
    for key, g in rot.groupby(group_cols, dropna=False):
        meta = dict(zip(group_cols, key if isinstance(key, tuple) else (key,)))
        v = g[g["valid"]]
        scene = g.drop_duplicates(["episode", "axis", "angle_deg"])
        variants = [(False, "")]
        if v["gar_icp_c_deg"].notna().any():
            variants.append((True, "gar_"))
        for with_gar, p in variants:
            rows.append({
                "pipeline": pipeline_label(meta, with_gar),
                "rot_icp_c_deg": v[f"{p}icp_c_deg"].median(),
                "rot_err_deg": v[f"{p}rot_err_deg"].median(),
                "trans_drift": v[f"{p}trans_drift"].median(),
                "scale_drift": v[f"{p}scale_drift"].median(),
                "pen_rate_delta": scene[f"{p}pen_rate_delta"].mean(),
                "valid_pairs": int(len(v)),
                "all_pairs": int(len(g)),
            })
    return pd.DataFrame(rows)


def per_axis_table(df: pd.DataFrame) -> pd.DataFrame:
    rot = df[(df["angle_deg"] != 0) & df["valid"]]
    out = rot.groupby("axis")[["icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift"]].median()
    out["valid_pairs"] = rot.groupby("axis").size()
    return out.reindex([a for a in AXIS_ORDER if a in out.index])


def _md(df: pd.DataFrame, floatfmt: str = ".4f", bold_min: tuple[str, ...] = ()) -> str:
    cols = list(df.columns)
    best = {c: df[c].min() for c in bold_min if c in df and df[c].notna().any()}
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            x = r[c]
            if isinstance(x, (float, np.floating)):
                s = "n/a" if not np.isfinite(x) else format(x, floatfmt)
                if c in best and np.isfinite(x) and x == best[c]:
                    s = f"**{s}**"
            else:
                s = str(x)
            cells.append(s)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_summary(df: pd.DataFrame, out_dir: Path, title: str = "rotenv sweep") -> Path:
    out_dir = Path(out_dir)
    lt = layout_table(df)
    pa = per_axis_table(df)
    lt.to_csv(out_dir / "layout_table.csv", index=False)
    n_ep = df["episode"].nunique()
    valid_rate = df[df["angle_deg"] != 0]["valid"].mean()
    text = [f"# {title}", "",
            f"{n_ep} episode(s), axes {', '.join(sorted(df['axis'].unique(), key=AXIS_ORDER.index))}, "
            f"angles {df['angle_deg'].min():g}..{df['angle_deg'].max():g} deg; "
            f"{100 * valid_rate:.1f} % of (object, rotated view) pairs pass the visibility filter.", "",
            "## Layout consistency (Table II style)", "",
            "Axis-pooled medians over valid (object, rotated view) pairs; PenRate delta is the mean over rotated "
            "views of PenRate(rotated) - PenRate(reference). Lower is better; best in bold.", "",
            _md(lt, bold_min=("rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta")), "",
            "## Per axis (medians, no GAR vs GAR ICP-C)", "", _md(pa.reset_index()), ""]
    path = out_dir / "summary.md"
    path.write_text("\n".join(text))
    return path


def plot_icp_c(df: pd.DataFrame, out_dir: Path) -> Path:
    """ICP-C against angle, one panel per axis, median and inter-quartile band, without and with GAR."""
    axes_present = [a for a in AXIS_ORDER if a in set(df["axis"])]
    fig, axs = plt.subplots(1, len(axes_present), figsize=(4.2 * len(axes_present), 3.4), squeeze=False)
    v = df[df["valid"]]
    for ax, axis in zip(axs[0], axes_present):
        d = v[v["axis"] == axis]
        for col, label, colour in (("icp_c_deg", "layout", "tab:red"), ("gar_icp_c_deg", "layout + GAR", "tab:blue")):
            if d[col].notna().any():
                g = d.groupby("angle_deg")[col]
                med, q1, q3 = g.median(), g.quantile(0.25), g.quantile(0.75)
                ax.plot(med.index, med.values, "-o", ms=3, color=colour, label=label)
                ax.fill_between(med.index, q1.values, q3.values, color=colour, alpha=0.15, lw=0)
        ax.set_title(f"{axis} sweep")
        ax.set_xlabel(f"{axis} angle (deg)")
        ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("ICP-C (deg), median and IQR")
    axs[0][-1].legend(loc="upper center", fontsize=8)
    fig.suptitle(f"Layout rotation consistency vs camera rotation ({', '.join(sorted(set(df['reconstructor'])))},"
                 f" {', '.join(sorted(set(df['depth'])))} depth)", fontsize=10)
    fig.tight_layout()
    path = Path(out_dir) / "icp_c.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
