"""The study-style figures (PNG): ICP-C against angle per axis (a sweep's ``icp_c.png``), Fig. 5 style
(SC-nIoD and canonical rotation error against angle) and Fig. 6 style (ICP-C against angle per pipeline
family, one-stage and two-stage, without and with GAR). A panel that gets no data says so.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from rotenv.reporting.grouping import has_values, pipeline_groups, pipeline_label, stage_label, sweep_axes  # noqa: E402

_NO_VALID = "no valid object\nin the rotated views"
_REF_ONLY = "reference view only:\nthe angle step exceeds\nthis axis's bound"


def save_figure(fig, path: Path, dpi: int = 120) -> Path:
    """Lay out, write and close a matplotlib figure; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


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


def _median_band(ax, d: pd.DataFrame, col: str, label: str, colour, style: str = "-o") -> None:
    if not has_values(d, col):
        return
    g = d.groupby("angle_deg")[col]
    med, q1, q3 = g.median(), g.quantile(0.25), g.quantile(0.75)
    ax.plot(med.index, med.values, style, ms=3, color=colour, label=label)
    ax.fill_between(med.index, q1.values, q3.values, color=colour, alpha=0.12, lw=0)


def plot_icp_c(df: pd.DataFrame, out_dir: Path) -> Path:
    """ICP-C against angle, one panel per axis, median and inter-quartile band, without and with GAR."""
    axes_present = sweep_axes(df)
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
    if not (has_values(df, "sc_niod") or has_values(df, "rot_can_deg")):
        return None
    axes_present = sweep_axes(df)
    fig, axs = plt.subplots(2, len(axes_present), figsize=(4.2 * len(axes_present), 6.2), squeeze=False)
    v = df[df["valid"]]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, axis in enumerate(axes_present):
        d, why = _panel(v, df, axis)
        for k, (depth, g) in enumerate(d.groupby("depth", sort=True)):
            _median_band(axs[0][j], g.drop_duplicates(["episode", "object", "angle_deg"]), "sc_niod",
                         pipeline_label({"depth": depth, "reconstructor": ""}, False).rstrip("-"), colours[k % 10])
        for k, (meta, g) in enumerate(pipeline_groups(d)):
            _median_band(axs[1][j], g, "rot_can_deg", pipeline_label(meta, False), colours[k % 10])
        axs[0][j].set_title(f"{axis} sweep")
        axs[1][j].set_xlabel(f"{axis} angle (deg)")
        for r in (0, 1):
            axs[r][j].grid(alpha=0.3)
        _no_data(axs[0][j], "no SC-nIoD in the records\n(ground-truth depth\nwithout mde_metrics)"
                 if not has_values(df, "sc_niod") else why)
        _no_data(axs[1][j], "no canonical rotation error\nin the records" if not has_values(df, "rot_can_deg") else why)
    axs[0][0].set_ylabel("SC-nIoD (median, IQR)")
    axs[1][0].set_ylabel("canonical rotation error (deg)")
    for r in (0, 1):
        _legend(axs[r], fontsize=7)
    return save_figure(fig, Path(out_dir) / "fig5_mde_canonical.png")


#: at most this many pipelines share a Fig. 6 panel (each draws two lines: without and with GAR)
MAX_PIPELINES_PER_PANEL = 4


def pipeline_colours(labels) -> dict:
    """One colour per pipeline name: the 20 colours of matplotlib's ``tab20`` (its dark ten, then its light
    ten), repeated only beyond 20 pipelines (and never within one Fig. 6 panel, which holds
    :data:`MAX_PIPELINES_PER_PANEL`)."""
    cmap = matplotlib.colormaps["tab20"]
    order = list(range(0, 20, 2)) + list(range(1, 20, 2))
    return {lab: cmap(order[k % 20]) for k, lab in enumerate(sorted(labels))}


def plot_icp_c_families(df: pd.DataFrame, out_dir: Path) -> Path:
    """Fig. 6 style: ICP-C against angle; rows one-stage / two-stage (small multiples of at most
    :data:`MAX_PIPELINES_PER_PANEL` pipelines each), one colour per pipeline (:func:`pipeline_colours`), solid
    without GAR and dashed with it; each row's legend outside its panels, on the right."""
    axes_present = sweep_axes(df)
    groups = list(pipeline_groups(df))
    v = df[df["valid"]]
    colours = pipeline_colours({pipeline_label(m, False) for m, _ in groups})
    rows = []  # (stage, [pipeline metas])
    for stage in ("one-stage", "two-stage"):
        metas = [m for m, _ in groups if stage_label(m) == stage]
        for i in range(0, len(metas), MAX_PIPELINES_PER_PANEL):
            rows.append((stage, metas[i:i + MAX_PIPELINES_PER_PANEL]))
    fig, axs = plt.subplots(max(1, len(rows)), len(axes_present), figsize=(4.2 * len(axes_present) + 3.2,
                                                                            3.2 * max(1, len(rows))), squeeze=False)
    valid = {pipeline_label(m, False): g for m, g in pipeline_groups(v)}
    for r, (stage, metas) in enumerate(rows):
        for meta in metas:
            lab = pipeline_label(meta, False)
            g = valid.get(lab, v.iloc[0:0])
            for j, axis in enumerate(axes_present):
                d, _ = _panel(g, df, axis)
                _median_band(axs[r][j], d, "icp_c_deg", lab, colours[lab])
                _median_band(axs[r][j], d, "gar_icp_c_deg", pipeline_label(meta, True), colours[lab], style="--s")
        part = f" ({sum(1 for s, _ in rows[:r] if s == stage) + 1})" if sum(s == stage for s, _ in rows) > 1 else ""
        axs[r][0].set_ylabel(f"{stage}{part}: ICP-C (deg)")
        for j, axis in enumerate(axes_present):
            axs[r][j].grid(alpha=0.3)
            axs[r][j].set_title(f"{stage}{part}, {axis} sweep", fontsize=9)
            axs[r][j].set_xlabel(f"{axis} angle (deg)")
            _no_data(axs[r][j], _panel(v, df, axis)[1])
        _legend(axs[r], fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return save_figure(fig, Path(out_dir) / "fig6_icp_c.png")
