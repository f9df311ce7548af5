"""rotenv.agents.replay: replaying the shipped Franka trajectory sample (every frame processed, oracle drift
zero after FK compensation, prior_bias at half the achieved rotation), resume after a kill, and nothing
written on a bad setting."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rotenv.errors import RotenvInputError
from rotenv.io.trajectory import load_trajectory, subsample

#: slow: replays of the shipped trajectory
pytestmark = pytest.mark.slow


SMALL_ENV = dict(width=320, height=240, num_objects=4, reconstructor="oracle", gar=False)
EVERY_N = 12  # 25 of the sample's 289 frames


@pytest.fixture(scope="module")
def sample_path() -> Path:
    from rotenv.agents.replay import sample_trajectory_path

    return sample_trajectory_path()


@pytest.fixture(scope="module")
def oracle_replay(tmp_path_factory, sample_path):
    from rotenv.agents.replay import run_replay

    out = tmp_path_factory.mktemp("replay_oracle")
    return out, run_replay(out_dir=out, env_kwargs=SMALL_ENV, every_n=EVERY_N, progress=False)


def test_replay_of_sample_processes_every_frame(oracle_replay, sample_path):
    out, result = oracle_replay
    traj = subsample(load_trajectory(sample_path), every_n=EVERY_N)
    for name in ("records.parquet", "records.csv", "drift.png", "summary.md", "config.json"):
        assert (out / name).is_file(), name
    df = pd.read_parquet(out / "records.parquet")
    # every (sub-sampled) frame, every object, with frame and time_s
    assert sorted(df["frame"].unique().tolist()) == traj.frame_index.tolist()
    assert df.groupby("frame").size().eq(4).all()
    times = df.groupby("frame")["time_s"].first()
    np.testing.assert_allclose(times.to_numpy(), traj.time_s, atol=1e-9)
    # the same columns as a sweep, plus the replay's own
    for col in ("episode", "seed", "axis", "angle_deg", "roll_deg", "pitch_deg", "yaw_deg", "reconstructor",
                "depth", "gar", "scene", "object", "valid", "icp_c_deg", "rot_err_deg", "trans_drift",
                "scale_drift", "pen_rate_delta", "frame", "time_s", "cam_translation_mm"):
        assert col in df.columns, col
    assert set(df["axis"]) == {"replay"}
    # every setting that changes the numbers, as a sweep records it (a report never pools runs that differ)
    from rotenv.reporting.grouping import SETTING_COLUMNS

    assert set(SETTING_COLUMNS) <= set(df.columns) and df[list(SETTING_COLUMNS)].notna().all().all()
    assert (df["width"] == 320).all() and (df["source"] == "simulation").all()
    assert result["summary"]["frames_replayed"] == len(traj)
    # the sample really rotates the camera, and the first frame is the reference
    f0 = df[df["frame"] == 0].iloc[0]
    assert f0["angle_deg"] == pytest.approx(0.0, abs=1e-9) and f0["cam_translation_mm"] == pytest.approx(0.0, abs=1e-9)
    assert df["roll_deg"].abs().max() > 15 and df["pitch_deg"].abs().max() > 10 and df["yaw_deg"].abs().max() > 10
    assert df["cam_translation_mm"].max() > 0.5  # servo lag moves the optical centre a little


def test_oracle_drift_is_zero_after_fk_compensation(oracle_replay):
    _, result = oracle_replay
    df = result["records"]
    v = df[df["valid"]]
    assert len(v) >= 0.5 * len(df)
    # every valid object of every frame (measured: ICP-C <= 2.3e-14 deg, rot_err <= 7.9e-15 deg, trans_drift
    # <= 1.1e-14): the achieved FK pose is compensated exactly
    assert v["icp_c_deg"].abs().max() < 1e-12 and v["rot_err_deg"].abs().max() < 1e-12
    assert v["trans_drift"].abs().max() < 1e-12 and (v["scale_drift"] == 0).all()


def test_prior_bias_drift_is_half_the_achieved_rotation(tmp_path, sample_path):
    from rotenv.agents.replay import run_replay

    kw = {**SMALL_ENV, "reconstructor": "prior_bias", "reconstructor_kwargs": {"alpha": 0.5}}
    df = run_replay(sample_path, out_dir=None, env_kwargs=kw, max_frames=10, progress=False)["records"]
    v = df[df["valid"]]
    assert v["angle_deg"].max() > 10
    # the achieved rotation's angle from its (roll, pitch, yaw) by scipy (docs/conventions.md: "ZXY")
    from scipy.spatial.transform import Rotation
    theta = np.degrees(Rotation.from_euler("ZXY", v[["roll_deg", "pitch_deg", "yaw_deg"]].to_numpy(),
                                           degrees=True).magnitude())
    np.testing.assert_allclose(v["angle_deg"], theta, rtol=0, atol=1e-9)
    # every object: measured |rot_err - alpha theta| <= 3.9e-14 deg; alpha 0.485 would be 0.3 deg off at 20 deg
    np.testing.assert_allclose(v["rot_err_deg"], 0.5 * theta, rtol=0, atol=1e-12)


def test_replay_resumes_and_rejects_other_config(tmp_path, sample_path):
    from rotenv.agents.replay import run_replay

    out = tmp_path / "r"
    run_replay(out_dir=out, env_kwargs=SMALL_ENV, max_frames=3, progress=False)
    n = len(pd.read_csv(out / "records.csv"))
    again = run_replay(out_dir=out, env_kwargs=SMALL_ENV, max_frames=3, progress=False)
    assert len(again["records"]) == n  # nothing recorded twice
    with pytest.raises(RotenvInputError, match="different configuration"):
        run_replay(out_dir=out, env_kwargs=SMALL_ENV, max_frames=4, progress=False)
    with pytest.raises(RotenvInputError, match="control"):
        run_replay(env_kwargs={**SMALL_ENV, "control": "camera"}, max_frames=2, progress=False)


TINY_ENV = dict(width=160, height=120, num_objects=4, reconstructor="oracle", gar=False)


def test_replay_of_every_frame_of_the_sample(tmp_path, sample_path):
    """All 289 frames of the shipped sample, no sub-sampling: one record set (4 objects) per frame."""
    from rotenv.agents.replay import run_replay

    n_rows = len(load_trajectory(sample_path))
    res = run_replay(out_dir=tmp_path / "all", env_kwargs=TINY_ENV, progress=False)
    assert res["summary"]["frames_replayed"] == res["summary"]["frames_in_file"] == n_rows
    df = pd.read_parquet(tmp_path / "all" / "records.parquet")
    assert df["frame"].tolist() == np.repeat(np.arange(n_rows), 4).tolist()  # in order, 4 objects each
    assert not df.duplicated(["frame", "object"]).any()
    assert (tmp_path / "all" / "records.journal").read_bytes().count(b"\n") == n_rows


# The resume tests replay on the D435-like sensor noise (seeded per episode and view, here per frame's joint
# positions) through the geometric reconstructor and GAR: the noise reaches every metric column, so noise
# that depended on the frames replayed before would change the resumed records.
NOISY_TINY_ENV = {**TINY_ENV, "depth": "sensor", "reconstructor": "geometric", "gar": True}


def _replay_frames(out: Path, max_frames: int = 6) -> pd.DataFrame:
    from rotenv.agents.replay import run_replay

    return run_replay(out_dir=out, env_kwargs=NOISY_TINY_ENV, max_frames=max_frames, progress=False)["records"]


def _same_records(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Every column but the wall-clock ones equal, bit for bit (NaN where the other has NaN)."""
    from rotenv.agents.sweep import records_equal

    assert records_equal(a, b)
    assert not a.duplicated(["frame", "object"]).any()


@pytest.fixture(scope="module")
def replay_ref(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay_ref")
    df = _replay_frames(out)
    # the noise is in the records (with the true depth abs_rel is exactly 0), layouts and GAR included
    assert (df["abs_rel"] > 0).all() and df["valid"].any()
    assert np.isfinite(df.loc[df["valid"], ["icp_c_deg", "gar_icp_c_deg"]].to_numpy()).all()
    return out, df


def _copy_run(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    for name in ("records.parquet", "drift.png", "summary.md"):
        (dst / name).unlink()
    return dst


def test_replay_resume_after_torn_last_line_equals_uninterrupted(replay_ref, tmp_path):
    import json

    ref_out, ref = replay_ref
    out = _copy_run(ref_out, tmp_path / "killed")
    # a kill while frame 4 was being appended: 3 frames journalled, half of frame 4's rows in the CSV and
    # half of its journal entry
    lines = (out / "records.journal").read_bytes().splitlines(keepends=True)
    good = json.loads(lines[2])["csv_bytes"]
    (out / "records.journal").write_bytes(b"".join(lines[:3]) + lines[3][:17])
    raw = (out / "records.csv").read_bytes()
    (out / "records.csv").write_bytes(raw[: good + 150])
    df = _replay_frames(out)
    _same_records(df, ref)
    assert len(pd.read_csv(out / "records.csv")) == len(ref)
    # rerunning a finished replay adds nothing
    _same_records(_replay_frames(out), ref)


def test_replay_resume_without_journal_drops_torn_csv_line(replay_ref, tmp_path):
    ref_out, ref = replay_ref
    out = _copy_run(ref_out, tmp_path / "nojournal")
    (out / "records.journal").unlink()
    raw = (out / "records.csv").read_bytes()
    (out / "records.csv").write_bytes(raw[: len(raw) - 37])  # the last row cut short
    _same_records(_replay_frames(out), ref)


def test_replay_bad_env_setting_writes_nothing(tmp_path):
    from rotenv.agents.replay import run_replay

    with pytest.raises(RotenvInputError, match="nope"):
        run_replay(out_dir=tmp_path / "x", env_kwargs={**TINY_ENV, "reconstructor": "nope"}, max_frames=2,
                   progress=False)
    assert not (tmp_path / "x").exists()
