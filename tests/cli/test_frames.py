"""rotenv.cli.frames: ``rotenv frames write-sim`` and ``rotenv sweep --frames`` end to end, and the one-line
errors of ``rotenv frames import`` and ``rotenv sweep --frames``."""
from __future__ import annotations

import pytest

from rotenv.cli.frames import frames_sweep_config

#: slow: frame folders written and swept from the command line
pytestmark = pytest.mark.slow


#: plane gravity: measured max 0.019 deg (gt depth) and 0.024 deg (sensor depth) at 320x240 over 4 seeded
#: scenes and 15 views each (the action box's corners, the axis extremes, the reference)
PLANE_BOUND_DEG = 0.1


def test_cli_write_sim_and_sweep_frames(tmp_path, capsys):
    from rotenv.cli.main import main

    d = tmp_path / "f"
    assert main(["frames", "write-sim", str(d), "--seeds", "4", "--width", "320", "--height", "240"]) == 0
    assert main(["sweep", "--frames", str(d), "--axes", "yaw", "--step-deg", "20", "--width", "320", "--height",
                 "240", "--gravity", "plane", "--quiet", "--out", str(tmp_path / "sw")]) == 0
    import pandas as pd

    df = pd.read_csv(tmp_path / "sw" / "records.csv")
    assert set(df["view"]) == {"roll=+0,pitch=+0,yaw=-20", "roll=+0,pitch=+0,yaw=+0", "roll=+0,pitch=+0,yaw=+20"}
    assert (df["gravity"] == "plane").all() and df["gravity_err_deg"].max() < PLANE_BOUND_DEG
    assert set(df["seed"]) == {0} and df["valid"].any()
    capsys.readouterr()
    assert main(["frames", "import", str(tmp_path / "nothing"), str(tmp_path / "x")]) == 2
    assert "source not found" in capsys.readouterr().err
    assert main(["frames", "import", str(d), str(tmp_path / "x"), "--kind", "xyz"]) == 2
    assert "unknown frame source kind 'xyz'" in capsys.readouterr().err
    assert main(["sweep", "--frames", str(tmp_path / "nothing"), "--quiet", "--out", str(tmp_path / "s2")]) == 2
    assert "frames.json" in capsys.readouterr().err
    assert main(["sweep", "--rotation-kwargs", '{"target_hfov_deg": 40}', "--quiet", "--out", str(tmp_path / "s3")]) == 2
    assert "rotation protocol 'camera' options: unknown keys ['target_hfov_deg']" in capsys.readouterr().err
    assert frames_sweep_config.__module__ == "rotenv.cli.frames"


def test_the_plane_cues_settings_are_checked_from_the_cli_before_a_sweep(tmp_path, capsys):
    from helpers import import_real_rgbd, one_error_line, run_main

    import_real_rgbd("tum_desk", tmp_path / "f")
    code, _, err = run_main(["sweep", "--frames", tmp_path / "f", "--gravity", "plane", "--gravity-kwargs",
                             '{"max_disagreement": 5}', "--out", tmp_path / "s"], capsys)
    line = one_error_line(err, "sweep")
    assert code == 2 and "max_disagreement" in line and "max_disagreement_deg" in line
    assert not (tmp_path / "s" / "records.csv").exists()
