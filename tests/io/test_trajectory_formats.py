"""rotenv.io.trajectory_formats: the joint columns of Franka exports (franka_ros' field.q0..6 read, the
commanded field.q_d0..6 not; q1..q7 numbered from 1 refused with a message that says so)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from helpers import one_error_line, run_main
from rotenv.io.trajectory import load_trajectory


SMALL = ["--width", "160", "--height", "120", "--num-objects", "4", "--quiet"]

SAMPLE_CSV = Path(__file__).resolve().parents[2] / "robots" / "panda" / "trajectories" / "wrist_rotation_sweep.csv"


def _sample_rows() -> tuple[list[str], list[list[str]]]:
    lines = [ln for ln in SAMPLE_CSV.read_text().splitlines() if ln and not ln.startswith("#")]
    header = lines[0].split(",")
    assert header == ["time_s"] + [f"panda_joint{i}" for i in range(1, 8)]
    return header, [ln.split(",") for ln in lines[1:40]]


def test_one_based_q1_to_q7_columns_get_a_message_that_says_so(tmp_path, capsys):
    """No Franka export numbers q from 1 (libfranka: state.q[0..6], franka_ros: field.position0..6 /
    field.q0..6), so q1..q7 is refused, but the message says what is wrong with what was found, not that q7
    is missing; the rename it suggests then loads the same joints."""
    header, rows = _sample_rows()
    text = "time_s," + ",".join(f"q{i}" for i in range(1, 8)) + "\n" + "\n".join(",".join(r) for r in rows)
    p = tmp_path / "one_based.csv"
    p.write_text(text + "\n")
    rc, _, err = run_main(["replay", str(p), "--out", str(tmp_path / "o"), *SMALL], capsys)
    assert rc == 2
    line = one_error_line(err, "replay")
    for fragment in ("q1..q7", "numbered from 1", "q0..q6", "panda_joint1..panda_joint7",
                     "Columns found: time_s, q1, q2, q3, q4, q5, q6, q7"):
        assert fragment in line, (fragment, line)
    assert "missing q7" not in line and "6 of the 7" not in line
    renamed = tmp_path / "renamed.csv"
    renamed.write_text(text.replace(",".join(f"q{i}" for i in range(1, 8)),
                                    ",".join(f"panda_joint{i}" for i in range(1, 8)), 1) + "\n")
    q = np.array([[float(x) for x in r[1:]] for r in rows])
    np.testing.assert_allclose(load_trajectory(renamed).q, q)


def test_franka_state_field_q_columns_are_read(tmp_path):
    """franka_ros ``rostopic echo -p /franka_state_controller/franka_states``: %time (ns) and field.q0..6
    (with field.q_d0..6 beside them, the commanded joints, which must not be taken)."""
    _, rows = _sample_rows()
    q = np.array([[float(x) for x in r[1:]] for r in rows])
    t_ns = 1_700_000_000_000_000_000 + np.arange(len(rows)) * 33_000_000
    cols = ["%time", "field.header.seq"] + [f"field.q_d{i}" for i in range(7)] + [f"field.q{i}" for i in range(7)]
    lines = [",".join(cols)] + [",".join([str(t), str(k)] + ["0.0"] * 7 + [repr(float(x)) for x in q[k]])
                                for k, t in enumerate(t_ns)]
    p = tmp_path / "franka_states.csv"
    p.write_text("\n".join(lines) + "\n")
    traj = load_trajectory(p)
    np.testing.assert_allclose(traj.q, q)
    np.testing.assert_allclose(traj.time_s, np.arange(len(rows)) * 0.033, atol=1e-12)
