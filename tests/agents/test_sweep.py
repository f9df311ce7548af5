"""rotenv.agents.sweep: resume after an interruption or a kill, parallel workers and Ray give the serial
run's records, a bad setting leaves no output folder, several scenes get their own keys."""
import dataclasses
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rotenv.agents.sweep import KEY_COLUMNS, TIMING_COLUMNS, SweepConfig, run_sweep
from rotenv.errors import InvalidConfigError, RotenvInputError

#: slow: sweeps run, stopped, killed and resumed, on workers and Ray
pytestmark = pytest.mark.slow


REPO = Path(__file__).resolve().parents[2]
SMALL_ENV = dict(width=320, height=240, num_objects=4, reconstructor="prior_bias",
                 reconstructor_kwargs={"alpha": 0.5}, gar=False)
# The equality tests (resume, kill, workers, Ray) run on the D435-like sensor noise (seeded per episode and
# view) with the geometric reconstructor and GAR, so the noise reaches every metric column: a noise stream
# that depended on the order of the views, the process or the executor would change the records.
# (160x120 and 20 deg steps: about the CPU time of the prior_bias / true-depth runs at 320x240 and 10 deg.)
NOISY_ENV = dict(width=160, height=120, num_objects=4, depth="sensor", reconstructor="geometric", gar=True)
# 2 episodes x (3 roll + 3 pitch + 3 yaw + 4 grid) views = 26 views
BASE = SweepConfig(step_deg=20.0, episodes=2, env_kwargs=NOISY_ENV, grid=({"roll": [-10, 10], "pitch": [-10, 10]},))
N_VIEWS = 2 * (3 + 3 + 3 + 4)


def _records(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "records.parquet")


def assert_same_records(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Every column but the wall-clock ones equal, bit for bit (NaN where the other has NaN), same order."""
    drop = [c for c in TIMING_COLUMNS if c in a]
    pd.testing.assert_frame_equal(a.drop(columns=drop), b.drop(columns=drop), check_exact=True)


def assert_no_duplicates(out: Path, df: pd.DataFrame) -> None:
    keys = list(KEY_COLUMNS) + ["object"]
    assert not df.duplicated(keys).any()
    csv = pd.read_csv(out / "records.csv", keep_default_na=False)
    assert len(csv) == len(df) and not csv.duplicated(keys).any()


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    run_sweep(BASE, out, progress=False)
    df = _records(out)
    assert df[list(KEY_COLUMNS)].drop_duplicates().shape[0] == N_VIEWS
    # the noise is in the records (with the true depth abs_rel is exactly 0), on enough valid objects for
    # the layout and GAR columns to carry it too
    assert (df["abs_rel"] > 0).all() and df["valid"].mean() > 0.5
    assert np.isfinite(df.loc[df["valid"], ["icp_c_deg", "gar_icp_c_deg", "sc_niod"]].to_numpy()).all()
    return out, df


def test_record_comparison_is_exact_and_nan_aware(serial_run):
    """The equality the tests below rely on: one ulp anywhere is a difference, NaN matches NaN only."""
    _, ref = serial_run
    assert_same_records(ref, ref.copy())
    col = "gar_icp_c_deg"
    i = ref.index[ref["valid"]][3]
    for value in (np.nextafter(ref.at[i, col], np.inf), np.nan):
        bumped = ref.copy()
        bumped.at[i, col] = value
        with pytest.raises(AssertionError):
            assert_same_records(bumped, ref)
    j = ref.index[ref[col].isna()][0]
    filled = ref.copy()
    filled.at[j, col] = 0.0
    with pytest.raises(AssertionError):
        assert_same_records(filled, ref)


def test_config_change_is_refused_but_workers_may_change(tmp_path):
    cfg = SweepConfig(axes=("roll",), step_deg=30.0, episodes=1, env_kwargs=SMALL_ENV)
    out = tmp_path / "run"
    run_sweep(cfg, out, progress=False, max_views=1)
    with pytest.raises(InvalidConfigError, match="different configuration"):
        run_sweep(dataclasses.replace(cfg, step_deg=15.0), out, progress=False)
    run_sweep(dataclasses.replace(cfg, executor="serial", workers=3), out, progress=False)  # resumes
    assert len(_records(out)) == 4 * 3


@pytest.mark.parametrize("bad, needle", [({"env_kwargs": {**SMALL_ENV, "reconstructor": "nope"}}, "nope"),
                                         ({"scenes": ("no_such_scene",)}, "no_such_scene")])
def test_bad_setting_leaves_no_output_folder(tmp_path, bad, needle):
    """Env settings and scenes are checked before --out is created: a failed start leaves nothing behind."""
    cfg = SweepConfig(axes=("roll",), step_deg=30.0, episodes=1, **{"env_kwargs": SMALL_ENV, **bad})
    out = tmp_path / "deep" / "out"
    with pytest.raises(RotenvInputError, match=needle):
        run_sweep(cfg, out, progress=False)
    assert not (tmp_path / "deep").exists()


# ------------------------------------------------------------------------------------------------ resume
def test_resume_after_stop_and_torn_last_line_equals_uninterrupted(serial_run, tmp_path):
    ref_out, ref = serial_run
    out = tmp_path / "stopped"
    run_sweep(BASE, out, progress=False, max_views=9)  # stops inside episode 0
    part = pd.read_csv(out / "records.csv")
    assert part[list(KEY_COLUMNS)].drop_duplicates().shape[0] == 9
    # a kill in the middle of writing: half a row in the CSV and half an entry in the journal
    with (out / "records.csv").open("a") as f:
        f.write('tabletop,0,0,pitch,"roll=+0,pitch=+10,yaw=+0",10.0,0.0,10')
    with (out / "records.journal").open("a") as f:
        f.write('{"key": ["tabletop", "0", "pitch", "roll=+0,pi')
    run_sweep(dataclasses.replace(BASE, workers=2), out, progress=False)  # resumed in parallel
    df = _records(out)
    assert_same_records(df, ref)
    assert_no_duplicates(out, df)
    # rerunning a finished sweep adds nothing
    run_sweep(BASE, out, progress=False)
    assert_no_duplicates(out, _records(out))


def test_resume_without_journal_drops_torn_csv_line(serial_run, tmp_path):
    _, ref = serial_run
    out = tmp_path / "nojournal"
    run_sweep(BASE, out, progress=False, max_views=20)
    (out / "records.journal").unlink()
    raw = (out / "records.csv").read_bytes()
    (out / "records.csv").write_bytes(raw[: len(raw) - 37])  # the last row cut short
    run_sweep(BASE, out, progress=False)
    df = _records(out)
    assert_same_records(df, ref)
    assert_no_duplicates(out, df)


def test_killed_sweep_resumes_without_duplicates(serial_run, tmp_path):
    """SIGKILL at the worst moment of a sweep: the 6th view's rows are in records.csv, its journal entry is
    not. The child kills itself right there (no polling, no clock: the same on a slow machine); the resumed
    sweep cuts the unjournalled rows and gives the uninterrupted run's records."""
    _, ref = serial_run
    out = tmp_path / "killed"
    cfg_file = tmp_path / "cfg.json"
    cfg_file.write_text(json.dumps(BASE.to_dict()))
    code = ("import os, signal\n"
            "from rotenv.io import records as results\n"
            "from rotenv.agents.sweep import SweepConfig, run_sweep\n"
            "commit, n = results.Journal.commit, [0]\n"
            "def commit_or_die(self, key):\n"
            "    n[0] += 1\n"
            "    if n[0] == 6:  # the view's rows are appended and flushed; its entry would come next\n"
            "        os.kill(os.getpid(), signal.SIGKILL)\n"
            "    commit(self, key)\n"
            "results.Journal.commit = commit_or_die\n"
            f"run_sweep(SweepConfig.from_file({str(cfg_file)!r}), {str(out)!r}, progress=False)\n")
    r = subprocess.run([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert r.returncode == -signal.SIGKILL, r.stderr.decode()[-2000:]
    assert (out / "records.journal").read_bytes().count(b"\n") == 5
    assert pd.read_csv(out / "records.csv")[list(KEY_COLUMNS)].drop_duplicates().shape[0] == 6
    run_sweep(BASE, out, progress=False)
    df = _records(out)
    assert_same_records(df, ref)
    assert_no_duplicates(out, df)


# --------------------------------------------------------------------------------------------- parallel
def test_two_workers_equal_serial(serial_run, tmp_path):
    _, ref = serial_run
    out = tmp_path / "workers2"
    run_sweep(dataclasses.replace(BASE, workers=2), out, progress=False)
    df = _records(out)
    assert_same_records(df, ref)
    assert_no_duplicates(out, df)


def test_ray_local_equals_serial(serial_run, tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (optional extra: pip install 'rotenv[ray]')")
    _, ref = serial_run
    out = tmp_path / "ray"
    run_sweep(dataclasses.replace(BASE, executor="ray", workers=2), out, progress=False)
    df = _records(out)
    assert_same_records(df, ref)
    assert_no_duplicates(out, df)


def test_several_scenes_get_their_own_keys(tmp_path):
    scene_dir = str(REPO / "scenes" / "tabletop")  # the same scene by path: a second scene name
    cfg = SweepConfig(axes=("yaw",), step_deg=20.0, episodes=1, scenes=("tabletop", scene_dir),
                      env_kwargs=SMALL_ENV)
    run_sweep(cfg, tmp_path / "scenes", progress=False)
    df = _records(tmp_path / "scenes")
    assert list(df["scene"].unique()) == ["tabletop", scene_dir]
    a, b = (df[df["scene"] == s].drop(columns=["scene", "step_ms"]).reset_index(drop=True)
            for s in ("tabletop", scene_dir))
    pd.testing.assert_frame_equal(a, b)  # same scene file, same seed: same records
    assert set(df["view"]) == {"roll=+0,pitch=+0,yaw=-20", "roll=+0,pitch=+0,yaw=+0", "roll=+0,pitch=+0,yaw=+20"}
