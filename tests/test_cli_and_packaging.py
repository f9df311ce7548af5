"""The CLI as a user runs it, and the installed-wheel path for robots/, scenes/ and agents/."""
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pandas as pd
import pytest

from rotenv.cli import main

REPO = Path(__file__).resolve().parent.parent


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("sweep", "report", "bench"):
        assert cmd in out


def test_sweep_help_shows_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = capsys.readouterr().out
    assert "--reconstructor-kwargs" in out and "--no-gar" in out and "5.0" in out


def test_tiny_sweep_writes_records_summary_and_plot(tmp_path):
    out = tmp_path / "run"
    args = ["sweep", "--axes", "roll,pitch", "--step-deg", "10", "--episodes", "1", "--width", "320",
            "--height", "240", "--num-objects", "4", "--out", str(out), "--quiet",
            "--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": 0.5}']
    assert main(args) == 0
    for f in ("records.parquet", "records.csv", "summary.md", "icp_c.png", "config.json"):
        assert (out / f).exists(), f
    df = pd.read_parquet(out / "records.parquet")
    need = ["episode", "seed", "axis", "angle_deg", "object", "valid", "icp_c_deg", "rot_err_deg", "trans_drift",
            "scale_drift", "gar_icp_c_deg", "gar_rot_err_deg", "gar_trans_drift", "gar_scale_drift",
            "pen_rate_delta", "reconstructor", "depth", "gar"]
    assert set(need) <= set(df.columns)
    assert sorted(df["angle_deg"].unique()) == [-30, -20, -10, 0, 10, 20, 30]
    assert len(df) == 4 * (7 + 5)
    v = df[df["valid"]]
    assert ((v["rot_err_deg"] - 0.5 * v["angle_deg"].abs()).abs() < 0.5).all()
    assert "GTdep-prior_bias" in (out / "summary.md").read_text()
    # rerunning the same sweep resumes: nothing is added
    assert main(args) == 0
    assert len(pd.read_csv(out / "records.csv")) == len(df)


def test_sweep_bad_input_is_one_clear_line(tmp_path, capsys):
    assert main(["sweep", "--reconstructor", "nope", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "unknown reconstructor 'nope'" in err and "oracle" in err
    with pytest.raises(SystemExit):
        main(["sweep", "--axes", "roll,spin"])
    with pytest.raises(SystemExit):
        main(["sweep", "--reconstructor-kwargs", "{alpha: 1}"])


def test_console_script_runs():
    exe = Path(sys.executable).parent / "rotenv"
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "sweep" in r.stdout


def test_wheel_ships_robots_scenes_and_agents(tmp_path):
    wheel_dir = tmp_path / "wheel"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation",
                        "-q", "-w", str(wheel_dir)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    whl = next(wheel_dir.glob("rotenv-*.whl"))
    names = set(zipfile.ZipFile(whl).namelist())
    for f in ("rotenv/robots/panda/panda.xml", "rotenv/scenes/tabletop/scene.json",
              "rotenv/scenes/tabletop/objects.json", "rotenv/agents/sweep.py", "rotenv/env.py"):
        assert f in names, f
    assert not any(n.startswith("agents/") for n in names)  # no top-level `agents` package
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(whl)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    code = ("import rotenv, rotenv.assets as a, rotenv.agents.sweep; "
            "from rotenv.sim.scene import load_scene_spec; s = load_scene_spec('tabletop'); "
            "print(rotenv.__file__); print(a.scenes_dir()); print(a.robots_dir())")
    env = {**os.environ, "PYTHONPATH": str(site)}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.split()
    assert all(str(site) in ln for ln in lines), lines


def test_replay_search_and_report_from_the_cli(tmp_path, capsys):
    small = ["--width", "320", "--height", "240", "--num-objects", "4", "--quiet"]
    assert main(["replay", "--out", str(tmp_path / "rp"), "--every-n", "48", "--reconstructor", "oracle",
                 "--no-gar", *small]) == 0
    df = pd.read_parquet(tmp_path / "rp" / "records.parquet")
    assert {"frame", "time_s"} <= set(df.columns) and (tmp_path / "rp" / "drift.png").exists()
    assert main(["search", "--out", str(tmp_path / "se"), "--budget", "8", "--landscape-grid", "0",
                 "--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": 0.5}', "--no-gar", *small]) == 0
    import json
    worst = json.loads((tmp_path / "se" / "worst.json").read_text())
    assert {"roll_deg", "pitch_deg", "yaw_deg", "value", "metric", "random_best_value"} <= set(worst)
    run = tmp_path / "sw"
    assert main(["sweep", "--axes", "roll", "--step-deg", "15", "--episodes", "1", "--out", str(run), *small]) == 0
    assert main(["report", str(run), str(tmp_path / "rp"), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "report.md").exists() and (tmp_path / "rep" / "table2_layout.csv").exists()
    assert "replay" in capsys.readouterr().out  # the replay folder is named as skipped, not crashed on
