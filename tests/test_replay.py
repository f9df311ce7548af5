"""Trajectory replay: loading and validating recorded Franka trajectories, replaying the shipped sample, and the
sample generator's determinism."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rotenv.errors import RotenvInputError
from rotenv.sim.robot import JOINT_LIMITS_RAD
from rotenv.io.trajectory import load_trajectory, subsample
from rotenv.io.trajectory_data import Trajectory, TrajectoryError

REPO = Path(__file__).resolve().parents[1]
SMALL_ENV = dict(width=320, height=240, num_objects=4, reconstructor="oracle", gar=False)
EVERY_N = 12  # 25 of the sample's 289 frames


def _q_rows(n: int = 5) -> np.ndarray:
    """Valid joint rows near the middle of the Panda's ranges."""
    mid = JOINT_LIMITS_RAD.mean(axis=1)
    return mid + 0.01 * np.arange(n)[:, None]


def _write_csv(path: Path, header: list[str], rows: list[list]) -> Path:
    path.write_text("\n".join([",".join(header)] + [",".join(str(v) for v in r) for r in rows]) + "\n")
    return path


JOINT_HEADER = [f"panda_joint{i}" for i in range(1, 8)]


def _good_csv_rows(n: int = 5) -> list[list]:
    q = _q_rows(n)
    return [[f"{k / 30:.4f}", *[f"{v:.6f}" for v in q[k]]] for k in range(n)]


# -- the shipped sample ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def sample_path() -> Path:
    from rotenv.agents.replay import sample_trajectory_path

    return sample_trajectory_path()


def test_sample_loads_and_is_small(sample_path):
    assert sample_path == REPO / "robots" / "panda" / "trajectories" / "wrist_rotation_sweep.csv"
    traj = load_trajectory(sample_path)
    assert 100 <= len(traj) <= 300
    assert traj.q.shape == (len(traj), 7)
    assert traj.time_s[0] == 0.0 and np.all(np.diff(traj.time_s) > 0)
    assert traj.duration_s == pytest.approx((len(traj) - 1) / 30.0, abs=0.01)
    header = sample_path.read_text().splitlines()[0]
    assert header == "time_s," + ",".join(JOINT_HEADER)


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


# -- formats --------------------------------------------------------------------------------------------

def test_csv_variants_and_extra_columns(tmp_path):
    q = _q_rows(4)
    # franka_ros rostopic echo -p: %time in ns, names listing the fingers first, extra velocity columns
    header = ["%time", "field.header.seq"] + [f"field.name{i}" for i in range(9)] + \
             [f"field.position{i}" for i in range(9)] + [f"field.velocity{i}" for i in range(9)]
    names = ["panda_finger_joint1", "panda_finger_joint2"] + JOINT_HEADER
    rows = []
    for k in range(4):
        pos = [0.04, 0.04] + q[k].tolist()
        rows.append([1_700_000_000_000_000_000 + k * 33_333_333, k] + names + pos + [0.0] * 9)
    t = load_trajectory(_write_csv(tmp_path / "ros.csv", header, rows))
    np.testing.assert_allclose(t.q, q, atol=1e-12)
    np.testing.assert_allclose(t.time_s, np.arange(4) * 0.033333333, atol=1e-9)
    assert t.start_time_s == pytest.approx(1.7e9)

    # libfranka logToCSV (>= 0.14): time in ms, state.q[i]
    header = ["time", "success_rate"] + [f"state.q[{i}]" for i in range(7)] + [f"state.dq[{i}]" for i in range(7)]
    rows = [[k, 1.0] + q[k].tolist() + [0.0] * 7 for k in range(4)]
    t = load_trajectory(_write_csv(tmp_path / "libfranka.csv", header, rows))
    np.testing.assert_allclose(t.time_s, [0, 0.001, 0.002, 0.003])

    # q0..q6 with timestamp, comments, spaces and a finger column ignored
    text = "# exported by a logger\n timestamp , q0, q1, q2, q3, q4, q5, q6, finger\n" + \
           "\n".join(f"{k * 0.1}, " + ", ".join(f"{v}" for v in q[k]) + ", 0.04" for k in range(4)) + "\n"
    (tmp_path / "q.csv").write_text(text)
    t = load_trajectory(tmp_path / "q.csv")
    np.testing.assert_allclose(t.q, q)
    np.testing.assert_allclose(t.time_s, [0, 0.1, 0.2, 0.3])


def test_npz_and_parquet_round_trip(tmp_path):
    q = _q_rows(6)
    np.savez(tmp_path / "a.npz", t=np.arange(6) / 10, joint_positions=np.hstack([q, np.full((6, 2), 0.04)]))
    t = load_trajectory(tmp_path / "a.npz")
    np.testing.assert_allclose(t.q, q)

    # LeRobot-style: timestamp, observation.state (9 floats: 7 arm + 2 gripper), episode_index
    states = [list(q[k]) + [0.04, 0.04] for k in range(6)] * 2
    df = pd.DataFrame({"timestamp": np.tile(np.arange(6) / 30, 2).astype(np.float32),
                       "observation.state": [np.asarray(s, dtype=np.float32) for s in states],
                       "episode_index": np.repeat([3, 7], 6), "frame_index": np.tile(np.arange(6), 2)})
    df.to_parquet(tmp_path / "episodes.parquet", index=False)
    t = load_trajectory(tmp_path / "episodes.parquet")
    assert len(t) == 6 and "episode 3" in t.source
    np.testing.assert_allclose(t.q, q, atol=1e-6)
    np.testing.assert_allclose(t.time_s, np.arange(6) / 30, atol=1e-6)
    assert len(load_trajectory(tmp_path / "episodes.parquet", episode=7)) == 6
    with pytest.raises(TrajectoryError, match=r"episode 5 .*episodes in the file: 3, 7"):
        load_trajectory(tmp_path / "episodes.parquet", episode=5)


def test_subsample():
    traj = Trajectory(np.arange(10) / 10, _q_rows(10), "x")
    s = subsample(traj, every_n=3)
    assert s.frame_index.tolist() == [0, 3, 6, 9]
    np.testing.assert_allclose(s.time_s, [0, 0.3, 0.6, 0.9])
    assert subsample(traj, max_frames=4).frame_index.tolist() == [0, 3, 6, 9]
    assert subsample(traj, max_frames=50).frame_index.tolist() == list(range(10))
    with pytest.raises(TrajectoryError):
        subsample(traj, every_n=0)
    with pytest.raises(TrajectoryError):
        subsample(traj)


# -- malformed files ------------------------------------------------------------------------------------

def test_csv_missing_column(tmp_path):
    rows = [[r[0], *r[1:]] for r in _good_csv_rows()]
    p = _write_csv(tmp_path / "no_time.csv", ["t_wall"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"no_time\.csv: line 1: no time column\. Columns found: t_wall") as e:
        load_trajectory(p)
    assert "time_s" in str(e.value) and "%time" in str(e.value)  # the accepted names
    p = _write_csv(tmp_path / "no_joints.csv", ["time_s", "a", "b"], [[0, 1, 2], [1, 1, 2]])
    with pytest.raises(TrajectoryError, match=r"line 1: no arm joint columns.*panda_joint1\.\.panda_joint7"):
        load_trajectory(p)
    assert isinstance(TrajectoryError("x"), ValueError)


def test_csv_wrong_joint_count(tmp_path):
    rows = [r[:-1] for r in _good_csv_rows()]  # 6 joints
    p = _write_csv(tmp_path / "six.csv", ["time_s"] + JOINT_HEADER[:6], rows)
    with pytest.raises(TrajectoryError, match=r"line 1: the header has 6 of the 7 arm joint columns.*missing panda_joint7"):
        load_trajectory(p)
    rows = _good_csv_rows()
    rows[2] = rows[2][:-2]  # a short row: line 4 of the file
    p = _write_csv(tmp_path / "short.csv", ["time_s"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"line 4: 6 fields, but the header \(line 1\) has 8 columns"):
        load_trajectory(p)


def test_csv_non_monotonic_and_duplicate_time(tmp_path):
    rows = _good_csv_rows()
    rows[3][0] = "0.01"  # line 5 goes back
    p = _write_csv(tmp_path / "back.csv", ["time_s"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"line 5: column 'time_s' = 0\.01 goes back .*line 4.*strictly increasing"):
        load_trajectory(p)
    rows = _good_csv_rows()
    rows[2][0] = rows[1][0]
    p = _write_csv(tmp_path / "dup.csv", ["time_s"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"line 4: column 'time_s' = .* repeats"):
        load_trajectory(p)


def test_csv_nan_and_bad_values(tmp_path):
    rows = _good_csv_rows()
    rows[1][3] = "nan"  # line 3, panda_joint3
    p = _write_csv(tmp_path / "nan.csv", ["time_s"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"nan\.csv: line 3: column 'panda_joint3' is 'nan'; expected a finite"):
        load_trajectory(p)
    rows = _good_csv_rows()
    rows[0][5] = "abc"
    p = _write_csv(tmp_path / "abc.csv", ["time_s"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"line 2: column 'panda_joint5' is 'abc', not a number"):
        load_trajectory(p)
    rows = _good_csv_rows()
    rows[4][1] = ""
    p = _write_csv(tmp_path / "empty.csv", ["time_s"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"line 6: column 'panda_joint1' is empty"):
        load_trajectory(p)


def test_csv_out_of_limit_joint_and_too_few_frames(tmp_path):
    rows = _good_csv_rows()
    rows[2][4] = "0.5"  # panda_joint4 must be in [-3.0718, -0.0698]
    p = _write_csv(tmp_path / "limit.csv", ["time_s"] + JOINT_HEADER, rows)
    with pytest.raises(TrajectoryError, match=r"line 4 \(frame 2\): column 'panda_joint4' = 0\.500000 rad "
                                              r"is outside the Panda's limits \[-3\.0718, -0\.0698\]"):
        load_trajectory(p)
    p = _write_csv(tmp_path / "one.csv", ["time_s"] + JOINT_HEADER, _good_csv_rows(1))
    with pytest.raises(TrajectoryError, match=r"1 frame\(s\); a trajectory needs at least 2"):
        load_trajectory(p)
    # a hair beyond a limit (float32 logs) is clipped onto it
    rows = _good_csv_rows()
    rows[0][4] = f"{JOINT_LIMITS_RAD[3, 1] + 5e-5:.6f}"
    t = load_trajectory(_write_csv(tmp_path / "hair.csv", ["time_s"] + JOINT_HEADER, rows))
    assert t.q[0, 3] == JOINT_LIMITS_RAD[3, 1]


def test_npz_malformed(tmp_path):
    q = _q_rows(5)
    t = np.arange(5) / 30
    cases = {
        "missing": (dict(time_s=t, joints=q), r"missing a joint array \(q or joint_positions.*arrays found: time_s, joints"),
        "count": (dict(time_s=t, q=q[:, :6]), r"field 'q' has shape \(5, 6\); expected \(T, 7\)"),
        "length": (dict(time_s=t[:4], q=q), r"field 'q' has 5 rows but 'time_s' has 4"),
        "nan": (dict(time_s=t, q=np.where(np.arange(7) == 2, np.nan, q)), r"row 0: field 'q\[:, 2\]' is nan"),
        "order": (dict(t=t[[0, 1, 3, 2, 4]], q=q), r"row 3: field 't' = .* goes back"),
        "limit": (dict(time_s=t, q=np.where((np.arange(5) == 4)[:, None] & (np.arange(7) == 0), 3.5, q)),
                  r"row 4 \(frame 4\): field 'q\[:, 0\]' \(panda_joint1\) = 3\.5"),
    }
    for name, (arrays, pattern) in cases.items():
        p = tmp_path / f"{name}.npz"
        np.savez(p, **arrays)
        with pytest.raises(TrajectoryError, match=pattern):
            load_trajectory(p)


def test_parquet_malformed(tmp_path):
    q = _q_rows(5)
    base = {"timestamp": np.arange(5) / 30, "observation.state": [list(r) + [0.0] for r in q]}

    def write(name, **over):
        d = {**base, **over}
        d = {k: v for k, v in d.items() if v is not None}
        p = tmp_path / f"{name}.parquet"
        pd.DataFrame(d).to_parquet(p, index=False)
        return p

    with pytest.raises(TrajectoryError, match=r"missing column\(s\) 'observation.state'; columns found: timestamp, action"):
        load_trajectory(write("missing", **{"observation.state": None, "action": [[0.0]] * 5}))
    with pytest.raises(TrajectoryError, match=r"row 2: 'observation.state' has 6 entries; expected at least 7"):
        load_trajectory(write("count", **{"observation.state": [list(r) for r in q[:2]] + [list(q[2][:6])] +
                                          [list(r) for r in q[3:]]}))
    with pytest.raises(TrajectoryError, match=r"row 1: column 'timestamp' = .* repeats"):
        load_trajectory(write("dup", timestamp=np.array([0.0, 0.0, 0.1, 0.2, 0.3])))
    nan_state = [list(r) for r in q]
    nan_state[3][5] = float("nan")
    with pytest.raises(TrajectoryError, match=r"row 3: column 'observation.state\[5\]' is nan"):
        load_trajectory(write("nan", **{"observation.state": nan_state}))


def test_unknown_format_and_missing_file(tmp_path):
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(TrajectoryError, match=r"unknown trajectory format '\.json'; expected one of .*\.csv"):
        load_trajectory(tmp_path / "x.json")
    with pytest.raises(FileNotFoundError):
        load_trajectory(tmp_path / "nope.csv")


# -- the generator --------------------------------------------------------------------------------------

def _generator():
    spec = importlib.util.spec_from_file_location("make_sample_trajectory", REPO / "scripts" / "make_sample_trajectory.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_generator_is_deterministic_and_starts_at_the_scene_pose(tmp_path, capsys):
    gen = _generator()
    a = gen.main(["--out", str(tmp_path / "a.csv"), "--duration-s", "1.5"])
    gen.main(["--out", str(tmp_path / "b.csv"), "--duration-s", "1.5"])
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert a["frames"] == 46 and "optical-centre drift" in capsys.readouterr().out
    traj = load_trajectory(tmp_path / "a.csv")
    assert len(traj) == 46
    # the first frame is the tabletop scene's reference arm pose (as rotenv.sim.scene.build_scene computes it)
    model, data = gen.arm_model()
    np.testing.assert_allclose(traj.q[0], gen.scene_reach_qpos(model, data), atol=2e-6)
    # and the shipped sample is what the generator makes by default
    shipped = load_trajectory(REPO / "robots" / "panda" / "trajectories" / "wrist_rotation_sweep.csv")
    np.testing.assert_allclose(shipped.q[0], traj.q[0], atol=2e-6)


# -- every frame, resume after a kill, nothing written on a bad setting -----------------------------------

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


# -- Parquet time columns that are date-times or durations ------------------------------------------------

def _parquet_with_times(path: Path, times) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    q = _q_rows(len(times))
    pq.write_table(pa.table({"timestamp": times, "observation.state": [list(r) for r in q]}), path)
    return path


def test_parquet_datetime_and_duration_timestamps_are_seconds_since_the_first_frame(tmp_path):
    import pyarrow as pa

    start = np.datetime64("2024-05-01T12:00:00", "us")
    stamps = start + (np.arange(5) * 33_333).astype("timedelta64[us]")
    for name, arr in (("us", pa.array(stamps, type=pa.timestamp("us"))),
                      ("tz", pa.array(stamps, type=pa.timestamp("us", tz="Europe/Berlin"))),
                      ("ns", pa.array(stamps.astype("datetime64[ns]"), type=pa.timestamp("ns")))):
        t = load_trajectory(_parquet_with_times(tmp_path / f"{name}.parquet", arr))
        np.testing.assert_allclose(t.time_s, np.arange(5) * 0.033333, atol=1e-12, err_msg=name)
        assert t.start_time_s == pytest.approx(float(start.astype("datetime64[s]").astype(np.int64)))
    dur = pa.array((np.arange(5) * 33).astype("timedelta64[ms]"), type=pa.duration("ms"))
    t = load_trajectory(_parquet_with_times(tmp_path / "dur.parquet", dur))
    np.testing.assert_allclose(t.time_s, np.arange(5) * 0.033, atol=1e-12)


def test_parquet_bad_time_column_types_name_the_column(tmp_path):
    import pyarrow as pa

    p = _parquet_with_times(tmp_path / "nat.parquet", pa.array([0, 1000, None, 3000], type=pa.timestamp("us")))
    with pytest.raises(TrajectoryError, match=r"nat\.parquet: row 2: column 'timestamp' is null \(NaT\)"):
        load_trajectory(p)
    back = pa.array([0, 2000, 1000, 3000], type=pa.timestamp("ms"))
    with pytest.raises(TrajectoryError, match=r"row 2: column 'timestamp' \(since the first frame\) = .* goes back"):
        load_trajectory(_parquet_with_times(tmp_path / "back.parquet", back))
    p = _parquet_with_times(tmp_path / "ok.parquet", pa.array([0, 1000, 2000], type=pa.timestamp("ms")))
    with pytest.raises(TrajectoryError, match=r"column 'timestamp' is timestamp\[ms\].*time_unit='ms'"):
        load_trajectory(p, time_unit="ms")
    p = _parquet_with_times(tmp_path / "text.parquet", pa.array(["a", "b", "c"]))
    with pytest.raises(TrajectoryError, match=r"column 'timestamp' has type string; expected seconds"):
        load_trajectory(p)
