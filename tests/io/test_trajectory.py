"""rotenv.io.trajectory: loading and validating recorded Franka trajectories (CSV variants, NPZ, LeRobot
parquet, subsampling), each malformed input refused with a message that names what is wrong, and the
shipped sample."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from helpers import one_error_line, run_main
from rotenv.io.trajectory import load_trajectory, subsample
from rotenv.io.trajectory_data import Trajectory, TrajectoryError
from rotenv.sim.robot import JOINT_LIMITS_RAD


REPO = Path(__file__).resolve().parents[2]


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


@pytest.fixture(scope="module")
def sample_path() -> Path:
    from rotenv.agents.replay import sample_trajectory_path

    return sample_trajectory_path()


def test_sample_loads_and_is_small(sample_path):
    assert sample_path.resolve() == REPO / "robots" / "panda" / "trajectories" / "wrist_rotation_sweep.csv"
    traj = load_trajectory(sample_path)
    assert 100 <= len(traj) <= 300
    assert traj.q.shape == (len(traj), 7)
    assert traj.time_s[0] == 0.0 and np.all(np.diff(traj.time_s) > 0)
    assert traj.duration_s == pytest.approx((len(traj) - 1) / 30.0, abs=0.01)
    header = sample_path.read_text().splitlines()[0]
    assert header == "time_s," + ",".join(JOINT_HEADER)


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


SMALL = ["--width", "160", "--height", "120", "--num-objects", "4", "--quiet"]

SAMPLE_CSV = Path(__file__).resolve().parents[2] / "robots" / "panda" / "trajectories" / "wrist_rotation_sweep.csv"


# ------------------------------------------------------------------------------------------- replay inputs
def test_replay_of_a_folder_says_it_is_a_folder_and_lists_trajectories(tmp_path, capsys):
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "run1.csv").write_text(SAMPLE_CSV.read_text())
    (tmp_path / "logs" / "notes.md").write_text("x")
    rc, _, err = run_main(["replay", str(tmp_path / "logs"), "--out", str(tmp_path / "o"), *SMALL], capsys)
    assert rc == 2
    line = one_error_line(err, "replay")
    assert "is a folder; expected a trajectory file" in line and "run1.csv" in line and "notes.md" not in line
    assert "unknown trajectory format" not in line
    (tmp_path / "empty").mkdir()
    rc, _, err = run_main(["replay", str(tmp_path / "empty"), *SMALL], capsys)
    assert rc == 2 and "it holds no such file" in one_error_line(err, "replay")
    assert not (tmp_path / "o").exists()
