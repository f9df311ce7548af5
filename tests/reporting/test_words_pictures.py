"""Pictures and tables that cannot mislead (issue 21, item 11): float noise is not drawn as a signal, "best in
bold" marks a best among different values only, worst.json's bounds read as they were set, and a sweep's
summary reports the gravity error it recorded."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rotenv.reporting.markdown import md_table


def test_bold_marks_the_best_of_several_different_values_only():
    one = pd.DataFrame({"pipeline": ["GTdep-oracle"], "rot_icp_c_deg": [0.5]})
    assert "**" not in md_table(one, bold_min=("rot_icp_c_deg",))
    tie = pd.DataFrame({"pipeline": ["a", "b"], "rot_icp_c_deg": [0.5, 0.5]})
    assert "**" not in md_table(tie, bold_min=("rot_icp_c_deg",))
    two = pd.DataFrame({"pipeline": ["a", "b"], "rot_icp_c_deg": [0.5, 2.0]})
    text = md_table(two, bold_min=("rot_icp_c_deg",))
    assert "**0.5000**" in text and "**2.0000**" not in text


def test_float_noise_is_not_drawn_as_a_signal():
    from rotenv.agents.replay import drift_figure

    n = 6
    rows = [{"frame": k, "time_s": k / 30, "angle_deg": 2.0 * k, "roll_deg": 2.0 * k, "pitch_deg": 0.0, "yaw_deg": 0.0,
             "cam_translation_mm": 1e-13 * k, "object": o, "valid": True, "icp_c_deg": 0.0, "gar_icp_c_deg": np.nan,
             "rot_err_deg": 0.0, "trans_drift": 1e-15 * (k % 3), "scale_drift": 0.0, "reconstructor": "oracle",
             "depth": "gt"} for k in range(n) for o in ("a", "b")]
    fig = drift_figure(pd.DataFrame(rows))
    ax = fig.axes[2]
    lo, hi = ax.get_ylim()
    assert hi - lo >= 1e-4  # not autoscaled to 1e-15
    twin = [a for a in fig.axes if a is not ax and a.get_shared_x_axes().joined(a, ax) and a.bbox.bounds == ax.bbox.bounds]
    assert twin and twin[0].get_ylim()[1] - twin[0].get_ylim()[0] >= 1e-3
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_a_sweep_summary_reports_the_gravity_error_it_recorded(tmp_path):
    from rotenv.reporting.report import write_summary

    rows = []
    for view, err in (("roll=-10", 0.2), ("roll=+0", 0.1), ("roll=+10", 0.4)):
        for o in ("a", "b"):
            rows.append({"scene": "f", "seed": 0, "episode": 0, "axis": "roll", "view": view,
                         "angle_deg": float(view.split("=")[1]), "object": o, "valid": True, "error": "",
                         "depth": "gt", "reconstructor": "geometric", "reconstructor_kwargs": "{}", "pose_stage": "",
                         "gravity": "plane", "gravity_err_deg": err, "gravity_error": "", "icp_c_deg": 1.0,
                         "rot_err_deg": 1.0, "trans_drift": 0.0, "scale_drift": 0.0, "pen_rate_delta": 0.0})
    text = write_summary(pd.DataFrame(rows), tmp_path).read_text()
    assert "## Gravity cue" in text and "median 0.200 deg, max 0.400 deg over 3 of 3 views" in text


@pytest.mark.slow
def test_worst_json_bounds_read_as_set(tmp_path, capsys):
    import json

    from helpers import run_main

    out = tmp_path / "se"
    rc, _, _ = run_main(["search", "--budget", "2", "--warm-start-fraction", "1", "--out", str(out), "--quiet",
                         "--width", "160", "--height", "120", "--num-objects", "3", "--reconstructor", "prior_bias",
                         "--no-gar"], capsys)
    assert rc == 0
    b = json.loads((out / "worst.json").read_text())["bounds_deg"]
    assert b == {"low": [-30.0, -20.0, -20.0], "high": [30.0, 20.0, 20.0]}
