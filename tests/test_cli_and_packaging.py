"""The CLI as a user runs it, and the installed-wheel path for robots/, scenes/ and agents/."""
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pandas as pd
import pytest

from rotenv.cli.main import main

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
    assert len(v) >= 0.5 * len(df)
    # prior_bias: rot_err = alpha |theta| on every valid object (measured <= 5.2e-14 deg; alpha 0.485: >= 0.15 deg)
    err = (v["rot_err_deg"] - 0.5 * v["angle_deg"].abs()).abs()
    assert err.max() < 1e-12, err.max()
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
    assert "Warning" not in r.stdout + r.stderr, r.stderr[-3000:]  # setuptools' license / package-data warnings
    whl = next(wheel_dir.glob("rotenv-*.whl"))
    names = set(zipfile.ZipFile(whl).namelist())
    for f in ("rotenv/robots/panda/panda.xml", "rotenv/scenes/tabletop/scene.json",
              "rotenv/scenes/tabletop/objects.json", "rotenv/agents/sweep.py", "rotenv/envs/franka.py",
              "rotenv/learned/weights/SHA256SUMS", "rotenv/learned/weights/depth_upright/model.safetensors",
              "rotenv/learned/weights/recon_upright/model.safetensors",
              "rotenv/learned/weights/recon_augmented/model_card.md"):
        assert f in names, f
    assert not any(n.startswith("agents/") for n in names)  # no top-level `agents` package
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(whl)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    code = ("import rotenv, rotenv.sim.assets as a, rotenv.agents.sweep; "
            "from rotenv.sim.scene import load_scene_spec; s = load_scene_spec('tabletop'); "
            "from rotenv.learned.weights import load_weights; "
            "[load_weights(f, w) for f, w in (('depth', 'upright'), ('recon', 'upright'), ('recon', 'augmented'))]; "
            "print(rotenv.__file__); print(a.scenes_dir()); print(a.robots_dir())")
    # -S: no .pth files, so an editable install of rotenv in this venv (whose finder comes first) stays out;
    # the dependencies come from the venv's site-packages, after the wheel's folder.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), sysconfig.get_paths()["purelib"]])}
    (tmp_path / "rotenv").mkdir()  # a same-named folder in the working directory does not shadow the install
    r = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.split()
    assert all(str(site) in ln for ln in lines), lines


def _editable_install_of_this_checkout() -> bool:
    import json
    from importlib import metadata

    # the installed distribution (not a rotenv.egg-info that a build left in the checkout)
    dists = list(metadata.distributions(name="rotenv", path=[sysconfig.get_paths()["purelib"]]))
    if not dists:
        return False
    direct = json.loads(dists[0].read_text("direct_url.json") or "{}")
    url = direct.get("url", "")
    return bool(direct.get("dir_info", {}).get("editable")) and Path(url.removeprefix("file://")).resolve() == REPO


@pytest.mark.skipif(not _editable_install_of_this_checkout(), reason="rotenv is not installed editable from here")
def test_editable_install_wins_over_the_clone_seen_from_its_parent_folder(tmp_path):
    """From the folder that holds the clone (a folder named rotenv without __init__.py), `import rotenv`
    is the installed package, not an empty namespace package, and gym.make finds the env."""
    (tmp_path / "rotenv").symlink_to(REPO, target_is_directory=True)
    code = ("import rotenv, gymnasium as gym, rotenv.agents.sweep, rotenv.sim.assets as a; gym.make(rotenv.ENV_ID); "
            "print(rotenv.__file__); print(a.robots_dir()); print(*rotenv.__path__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    init, robots, path = r.stdout.split()[-3:]
    assert Path(init) == REPO / "rotenv" / "__init__.py"
    assert Path(robots).resolve() == REPO / "robots"
    assert Path(path) == REPO / "rotenv"  # the folder itself: modules added later import without a reinstall


def test_editable_wheel_puts_its_finder_first_and_builds_quietly(tmp_path):
    """The in-tree backend's editable wheel: its .pth moves setuptools' finder to the front of
    sys.meta_path, the RECORD still matches every file, and the build prints no warnings."""
    import base64
    import csv
    import hashlib

    pytest.importorskip("setuptools")
    code = "import sys; sys.path.insert(0, '_build_backend'); import rotenv_backend as b; b.build_editable(sys.argv[1])"
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, cwd=REPO,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Warning" not in r.stderr, r.stderr[-3000:]
    z = zipfile.ZipFile(next(tmp_path.glob("rotenv-*.whl")))
    (pth,) = [n for n in z.namelist() if n.endswith(".pth")]
    line = z.read(pth).decode()
    assert line.count("\n") == 1 and "sys.meta_path.insert(0, " in line and ".install()" in line, line
    record = next(n for n in z.namelist() if n.endswith(".dist-info/RECORD"))
    for name, digest, size in csv.reader(z.read(record).decode().splitlines()):
        if digest:
            data = z.read(name)
            want = "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            assert (digest, int(size)) == (want, len(data)), name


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


def test_sweep_config_file_with_flags_typed_over_it(tmp_path):
    """The config file is the base; only flags typed on the command line override it, even when they are
    typed at their default value (--gar, --workers 1, --episodes 1 below), and the rest of the file stays."""
    import json

    cfg = tmp_path / "sweep.toml"
    cfg.write_text('seeds = [3, 4]\naxes = ["roll"]\nstep_deg = 15.0\nworkers = 2\n'
                   '[env]\ngar = false\nwidth = 320\nheight = 240\nreconstructor = "oracle"\nnum_objects = 4\n')
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(cfg), "--gar", "--width", "160", "--height", "120", "--step-deg", "30",
                 "--workers", "1", "--episodes", "1", "--out", str(out), "--quiet", "--max-views", "1"]) == 0
    written = json.loads((out / "config.json").read_text())
    assert written["env"] == {"gar": True, "width": 160, "height": 120, "reconstructor": "oracle", "num_objects": 4}
    assert (written["axes"], written["step_deg"], written["workers"]) == (["roll"], 30.0, 1)
    assert (written["episodes"], written["seed"]) == (1, 0) and "seeds" not in written

    out2 = tmp_path / "out2"  # nothing typed: the file as it is
    assert main(["sweep", "--config", str(cfg), "--out", str(out2), "--quiet", "--max-views", "1"]) == 0
    written = json.loads((out2 / "config.json").read_text())
    assert written["env"] == {"gar": False, "width": 320, "height": 240, "reconstructor": "oracle", "num_objects": 4}
    assert (written["seeds"], written["step_deg"], written["workers"]) == ([3, 4], 15.0, 2)


def test_search_warm_start_flags_reach_the_config(tmp_path):
    """--warm-start and --no-warm-start-corners are SearchConfig's warm_start / warm_start_corners."""
    import json

    from rotenv.cli import main as cli
    from rotenv.agents.search import WARM_STARTS

    assert cli.WARM_STARTS == WARM_STARTS
    small = ["--width", "160", "--height", "120", "--num-objects", "4", "--quiet", "--budget", "10",
             "--landscape-grid", "0", "--reconstructor", "prior_bias", "--no-gar"]
    for flags, want in ((["--warm-start", "grid"], ("grid", True)), (["--no-warm-start-corners"], ("sobol", False)),
                        ([], ("sobol", True))):
        out = tmp_path / "-".join(flags or ["default"])
        assert main(["search", "--out", str(out), *small, *flags]) == 0
        cfg = json.loads((out / "worst.json").read_text())["config"]
        assert (cfg["warm_start"], cfg["warm_start_corners"]) == want, flags
    trace = pd.read_parquet(tmp_path / "--warm-start-grid" / "trace.parquet")
    assert set(trace.loc[trace["method"] == "warm_start", "source"]) == {"grid"}
    with pytest.raises(SystemExit):
        main(["search", "--warm-start", "lhs"])


@pytest.mark.parametrize("command", ["sweep", "replay", "search", "study", "demo", "train", "check", "bench", "report",
                                     "serve", "export", "score"])
def test_every_option_has_help_and_states_its_default_once(command, capsys):
    import re

    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = capsys.readouterr().out
    body = out.split("\n\n", 1)[1]  # after the usage block
    entries: list[list[str]] = []
    cur = None
    for line in body.splitlines():
        if re.match(r"  \S", line):  # an argument's first line
            cur = [line.strip()]
            entries.append(cur)
        elif line.startswith("   ") and cur is not None:  # its help, continued
            cur.append(line.strip())
        else:  # a section title or a blank line
            cur = None
    names = []
    for entry in entries:
        name = entry[0].split()[0].rstrip(",")
        if name == "-h":
            continue
        names.append(name)
        text = " ".join(entry)
        assert len(entry) > 1 or re.search(r"\S {2,}\S", entry[0]), f"{command} {name} has no help text"
        assert text.count("(default") <= 1, f"{command} {name}: {text}"
    assert len(names) >= 2, out
    if command == "replay":
        flat = " ".join(out.split())
        assert "--out OUT output folder" in flat and "--max-frames MAX_FRAMES replay at most" in flat
