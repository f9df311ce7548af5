"""Fig. 6 can be read (issue 21, item 13): one colour per pipeline, GAR as a line style of the same colour,
at most a few pipelines per panel (small multiples), legends outside the data."""
from __future__ import annotations

import itertools

import matplotlib.colors as mcolors
import numpy as np
import pandas as pd


def _records(n_one: int, n_two: int) -> pd.DataFrame:
    rows = []
    names = [(f"recon{k}", "") for k in range(n_one)] + [(f"recon{k}", "icp") for k in range(n_two)]
    for (rec, stage), ang, o in itertools.product(names, (-10.0, 0.0, 10.0), ("a", "b")):
        e = abs(ang) * (1 + int(rec[5:])) / 10
        rows.append({"scene": "s", "seed": 0, "episode": 0, "axis": "roll", "view": f"roll={ang:+g}", "angle_deg": ang,
                     "object": o, "valid": True, "depth": "gt", "reconstructor": rec, "reconstructor_kwargs": "{}",
                     "pose_stage": stage, "icp_c_deg": e, "gar_icp_c_deg": e / 2})
    return pd.DataFrame(rows)


def _figure(monkeypatch, tmp_path, df):
    import rotenv.reporting.plots as plots

    figs = []
    real = plots.save_figure
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, dpi=120: (figs.append(fig), real(fig, path, dpi))[1])
    plots.plot_icp_c_families(df, tmp_path)
    return figs[0]


def test_sixteen_pipelines_get_sixteen_colours_and_few_lines_per_panel(monkeypatch, tmp_path):
    fig = _figure(monkeypatch, tmp_path, _records(8, 8))
    colour_of: dict[str, str] = {}
    for ax in fig.axes:
        lines = [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]
        if not lines:
            continue
        assert len(lines) <= 8  # at most 4 pipelines x (without, with GAR) per panel
        for ln in lines:
            lab = ln.get_label()
            base = lab.removesuffix("-GAR")
            c = mcolors.to_hex(ln.get_color())
            assert colour_of.setdefault(base, c) == c  # the same colour wherever a pipeline is drawn
            assert ln.get_linestyle() == ("--" if lab.endswith("-GAR") else "-")
    assert len(colour_of) == 16 and len(set(colour_of.values())) == 16  # one colour per pipeline, none shared


def test_legends_sit_outside_the_panels(monkeypatch, tmp_path):
    fig = _figure(monkeypatch, tmp_path, _records(3, 2))
    fig.canvas.draw()
    legends = [(ax, ax.get_legend()) for ax in fig.axes if ax.get_legend() is not None]
    assert legends
    for ax, leg in legends:
        lb, ab = leg.get_window_extent(), ax.get_window_extent()
        assert lb.x0 >= ab.x1 - 1e-6  # right of the panel, not over its data
