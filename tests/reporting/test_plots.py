"""rotenv.reporting.plots: every figure panel shows data or says "no data", never empty axes."""
from __future__ import annotations

from pathlib import Path

import pytest

from rotenv.agents.sweep import SweepConfig, run_sweep

#: slow: figures of tiny sweeps
pytestmark = pytest.mark.slow


SMALL = {"width": 160, "height": 120, "num_objects": 4, "gar": True}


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
