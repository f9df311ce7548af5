"""The replay's time base from a libfranka ``logToCSV`` file of before 0.14 (issue 21, item 14): its
``duration`` column is milliseconds, so a replay of the shipped sample written that way has the sample's times
in seconds -- in the trajectory, the records' ``time_s`` and the summary's duration. Reading the column as
seconds would make them 1000x too long."""
from __future__ import annotations

import csv

import numpy as np
import pandas as pd
import pytest

from rotenv.io.trajectory import load_trajectory


@pytest.fixture(scope="module")
def libfranka_csv(tmp_path_factory):
    """The shipped sample as libfranka < 0.14 writes it: ``duration`` (ms since the start), ``q[0]..q[6]``."""
    from rotenv.agents.replay import sample_trajectory_path

    sample = load_trajectory(sample_trajectory_path())
    path = tmp_path_factory.mktemp("libfranka") / "log.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["duration", "success rate"] + [f"q[{i}]" for i in range(7)] + [f"dq[{i}]" for i in range(7)])
        for t, q in zip(sample.time_s, sample.q):
            w.writerow([f"{1e3 * t:.3f}", 1.0] + [f"{v:.6f}" for v in q] + [0.0] * 7)
    return path, sample


def test_a_duration_column_is_milliseconds(libfranka_csv):
    path, sample = libfranka_csv
    traj = load_trajectory(path)
    np.testing.assert_allclose(traj.time_s, sample.time_s, atol=1e-9)
    assert traj.duration_s == pytest.approx(sample.duration_s) and 9 < traj.duration_s < 10


@pytest.mark.slow
def test_the_replay_time_base_of_a_libfranka_log_is_seconds(libfranka_csv, tmp_path):
    from rotenv.agents.replay import run_replay

    path, sample = libfranka_csv
    res = run_replay(path, tmp_path / "r", env_kwargs={"width": 160, "height": 120, "num_objects": 3,
                                                         "reconstructor": "oracle", "gar": False},
                     every_n=96, progress=False)
    df = pd.read_parquet(tmp_path / "r" / "records.parquet")
    times = df.groupby("frame")["time_s"].first()
    np.testing.assert_allclose(times.to_numpy(), sample.time_s[times.index.to_numpy()], atol=1e-9)
    assert res["summary"]["duration_s"] == pytest.approx(sample.duration_s)
    assert f"over {sample.duration_s:.2f} s" in (tmp_path / "r" / "summary.md").read_text()
