"""Sweeps at scale: config files, resume after an interruption or a kill, parallel workers and Ray give the
serial run's records, and Gymnasium's async vector env works on the env."""
import dataclasses
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

import rotenv
from rotenv.agents.sweep import KEY_COLUMNS, TIMING_COLUMNS, SweepConfig, run_sweep, view_label
from rotenv.errors import InvalidConfigError, RotenvInputError

from helpers import axis_action, make_env

REPO = Path(__file__).resolve().parent.parent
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


# ----------------------------------------------------------------------------------------- config files
def test_example_config_file_loads_and_plans():
    cfg = SweepConfig.from_file(REPO / "docs" / "sweep_config_example.toml")
    assert cfg.scene_list == ("tabletop",) and cfg.seed_list == (0, 1, 2, 3) and cfg.workers == 2
    views = cfg.views()
    labels = [v.label for v in views if v.axis == "grid"]
    assert len(labels) == len(set(labels))  # repeated grid views run once
    assert "roll=+10,pitch=-5,yaw=+0" in labels and "roll=-30,pitch=+20,yaw=+0" in labels
    plan = cfg.plan()
    keys = [(s, e, v.axis, v.label) for s, e, _, v in plan]
    assert len(keys) == len(set(keys)) == 4 * len(views)


def test_config_round_trip_toml_yaml_json(tmp_path):
    toml = tmp_path / "sweep.toml"
    toml.write_text('scenes = ["tabletop"]\nseeds = [3, 5]\naxes = ["roll"]\nstep_deg = 15\n'
                    'workers = 2\n[env]\nwidth = 320\nheight = 240\ngar = false\n'
                    '[[grid]]\nroll = [-10, 10]\npitch = [5]\n[[grid]]\nviews = [[1, 2, 3]]\n')
    cfg = SweepConfig.from_file(toml)
    assert cfg.axes == ("roll",) and cfg.step_deg == 15.0 and cfg.seed_list == (3, 5)
    assert cfg.env_kwargs == {"width": 320, "height": 240, "gar": False}
    assert cfg.resolved_executor == "process"
    assert [v.label for v in cfg.views()] == ["roll=-30,pitch=+0,yaw=+0", "roll=-15,pitch=+0,yaw=+0",
                                              "roll=+0,pitch=+0,yaw=+0", "roll=+15,pitch=+0,yaw=+0",
                                              "roll=+30,pitch=+0,yaw=+0", "roll=-10,pitch=+5,yaw=+0",
                                              "roll=+10,pitch=+5,yaw=+0", "roll=+1,pitch=+2,yaw=+3"]
    grid = [v for v in cfg.views() if v.axis == "grid"]
    assert grid[-1].angle_deg > 3.0 and all(v.angle_deg > 0 for v in grid)
    # JSON (what config.json holds) round trip
    js = tmp_path / "sweep.json"
    js.write_text(json.dumps(cfg.to_dict()))
    again = SweepConfig.from_file(js)
    assert again.identity() == cfg.identity() and again.workers == 2
    # overrides (what CLI flags do on top of a file): top-level replaced, env merged
    ov = SweepConfig.from_file(toml, overrides={"seeds": [7], "env": {"width": 160}})
    assert ov.seed_list == (7,) and ov.env_kwargs["width"] == 160 and ov.env_kwargs["height"] == 240
    # how it runs is not part of what it computes
    assert dataclasses.replace(cfg, workers=1, executor="ray").identity() == cfg.identity()
    yml = tmp_path / "sweep.yaml"
    yml.write_text("seeds: [3, 5]\naxes: [roll]\nstep_deg: 15\nscenes: [tabletop]\nworkers: 2\n"
                   "env: {width: 320, height: 240, gar: false}\n"
                   "grid:\n  - {roll: [-10, 10], pitch: [5]}\n  - {views: [[1, 2, 3]]}\n")
    try:
        import yaml  # noqa: F401
    except ImportError:
        with pytest.raises(InvalidConfigError, match="pip install pyyaml"):
            SweepConfig.from_file(yml)
    else:
        assert SweepConfig.from_file(yml).identity() == cfg.identity()


def test_yaml_without_pyyaml_is_a_clear_error(tmp_path, monkeypatch):
    yml = tmp_path / "s.yml"
    yml.write_text("axes: [roll]\n")
    monkeypatch.setitem(sys.modules, "yaml", None)  # import yaml -> ImportError
    with pytest.raises(InvalidConfigError, match="pyyaml"):
        SweepConfig.from_file(yml)


@pytest.mark.parametrize("text, needle", [
    ('axis = ["roll"]\n', "unknown key(s) 'axis'"),
    ('reconstructor = "oracle"\n', "[env] table"),
    ('[env]\nwidht = 320\n', "unknown env setting(s) 'widht'"),
    ('[env]\nscene = "tabletop"\n', "scenes = [...]"),
    ('[[grid]]\nrol = [10]\n', "grid[0]: unknown key(s) 'rol'"),
    ('[[grid]]\nroll = [45]\n', "outside max_rotation_deg"),
    ('[[grid]]\nviews = [[1, 2]]\n', "[roll, pitch, yaw]"),
    ('[[grid]]\nstep_deg = 5\n', "needs axes"),
    ('axes = []\n', "nothing to sweep"),
    ('seeds = [1, 1]\n', "duplicates"),
    ('seeds = [1, 2]\nepisodes = 3\n', "episodes=3"),
    ('step_deg = "5"\n', "expected a finite number"),
    ('executor = "dask"\n', "known executors"),
    ('workers = 0\n', "workers must be >= 1"),
    ('axes = ["roll", "spin"]\n', "each must be one of"),
    ('scenes = "tabletop"\n', "expected a list"),
    ('step_deg = = 3\n', "not valid TOML"),
])
def test_bad_config_files_name_the_problem(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(InvalidConfigError) as e:
        SweepConfig.from_file(f)
    msg = str(e.value)
    assert needle in msg and str(f) in msg
    if "unknown key" in needle and "grid" not in needle:
        assert "allowed:" in msg and "seeds" in msg and "grid" in msg


def test_other_config_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        SweepConfig.from_file(tmp_path / "missing.toml")
    (tmp_path / "c.ini").write_text("")
    with pytest.raises(InvalidConfigError, match=".toml, .yaml"):
        SweepConfig.from_file(tmp_path / "c.ini")
    with pytest.raises(InvalidConfigError, match="disagrees"):
        SweepConfig(scenes=("a", "b"), env_kwargs={"scene": "a"})
    with pytest.raises(InvalidConfigError, match="control"):
        SweepConfig(env_kwargs={"control": "joints"})
    assert view_label((-0.0, 2.5, 10.000000001)) == "roll=+0,pitch=+2.5,yaw=+10"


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


def test_ray_missing_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    cfg = SweepConfig(axes=("roll",), step_deg=30.0, episodes=1, env_kwargs=SMALL_ENV, executor="ray")
    with pytest.raises(InvalidConfigError, match=r"pip install 'rotenv\[ray\]'"):
        run_sweep(cfg, tmp_path / "r", progress=False)
    assert not (tmp_path / "r").exists()  # checked before the output folder is made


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


# ------------------------------------------------------------------------------------------ determinism
def _random_dropout(depth_sensor: np.ndarray, depth_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dropped, support): the pixels where the true depth is smooth (every 4-neighbour within 5 mm; the
    model's edges are jumps over 20 mm) and well inside the sensor's range, and those of them the noise
    model read as 0. On such pixels only its random dropout acts (probability 0.002 per pixel, drawn from
    the view's generator)."""
    z = depth_true.astype(np.float64)
    pad = np.pad(z, 1, mode="edge")
    jump = np.zeros(z.shape, dtype=bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        jump |= np.abs(pad[dy:dy + z.shape[0], dx:dx + z.shape[1]] - z) > 0.005
    support = (z > 0.3) & (z < 5.0) & ~jump
    return support & (depth_sensor == 0), support


def _overlap(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> float:
    """Fraction of the random dropouts on the pixels both views support that fall on the same pixel."""
    both = a[1] & b[1]
    da, db = a[0] & both, b[0] & both
    assert da.sum() > 40 and db.sum() > 40  # enough dropouts for the fraction to mean something
    return (da & db).sum() / min(da.sum(), db.sum())


def test_sensor_noise_is_a_function_of_episode_and_view():
    """The noise a view gets depends on (episode seed, view) only: the same view again in the episode, or
    first after a new reset on the seed, gets the same depth bit for bit, whatever came before it; another
    view or another episode gets independent noise. Independent dropout draws share a pixel with
    probability 0.002 (a generator not keyed by the view or the episode repeats them: overlap ~1)."""
    a, b = axis_action("roll", 10.0), axis_action("pitch", -10.0)
    kw = dict(num_objects=4, reconstructor="oracle", gar=False)
    noisy, true = make_env(depth="sensor", **kw), make_env(depth="gt", **kw)
    try:
        obs0, _ = noisy.reset(seed=5)
        d_a = noisy.step(a)[0]["depth"]
        d_b = noisy.step(b)[0]["depth"]
        np.testing.assert_array_equal(noisy.step(a)[0]["depth"], d_a)  # the same view again
        noisy.reset(seed=5)
        np.testing.assert_array_equal(noisy.step(b)[0]["depth"], d_b)  # first after a reset
        t0, _ = true.reset(seed=5)
        t_a = true.step(a)[0]["depth"]
        assert not np.array_equal(d_a, t_a)
        drop_ref, drop_a = _random_dropout(obs0["depth"], t0["depth"]), _random_dropout(d_a, t_a)
        assert _overlap(drop_ref, drop_a) < 0.05  # another view: fresh noise
        other, _ = noisy.reset(seed=6)
        t_other, _ = true.reset(seed=6)
        assert _overlap(drop_ref, _random_dropout(other["depth"], t_other["depth"])) < 0.05  # another episode
    finally:
        noisy.close()
        true.close()


# ---------------------------------------------------------------------------------------- vector envs
def test_make_vec_async_resets_steps_and_stacks_infos():
    # "spawn": this test process has rendered with EGL already (other tests); forking a process that has
    # rendered can hang the child's first render, so the workers start fresh.
    envs = gym.make_vec(rotenv.ENV_ID, num_envs=2, vectorization_mode="async",
                        vector_kwargs={"context": "spawn"}, **SMALL_ENV)
    try:
        obs, infos = envs.reset(seed=[11, 12])
        assert obs["rgb"].shape == (2, 240, 320, 3) and obs["depth"].shape == (2, 240, 320)
        action = np.zeros((2, 3), dtype=np.float32)
        action[0, 0] = np.radians(10.0)
        action[1, 1] = np.radians(-10.0)
        obs, reward, term, trunc, infos = envs.step(action)
        n_slots = 4  # num_objects=4: the scene's max objects
        assert reward.shape == (2,) and np.isfinite(reward).all()
        assert infos["object_names"].shape == (2, n_slots) and infos["object_names"].dtype == object
        assert all(isinstance(n, str) and n for n in infos["object_names"].ravel())
        assert infos["valid"].shape == (2, n_slots) and infos["valid"].dtype == bool
        assert infos["icp_c_deg"].shape == (2, n_slots) and infos["pen_rate"].shape == (2,)
        assert infos["layout_R"].shape == (2, n_slots, 3, 3)
        assert infos["errors"].shape == (2,) and all(len(e) == n_slots for e in infos["errors"])
        np.testing.assert_allclose(infos["camera_rotation_rad"][0], [np.radians(10.0), 0, 0], atol=1e-6)
        # the prior_bias reconstructor's rotation error is alpha * angle on every valid object, both envs; the
        # angle is the float32 action's (measured error <= 2.1e-14 deg; alpha 0.485 would be 0.15 deg off)
        for k in range(2):
            v = infos["valid"][k]
            assert v.any()
            theta_deg = np.degrees(np.abs(action[k].astype(np.float64)).max())
            np.testing.assert_allclose(infos["rot_err_deg"][k][v], 0.5 * theta_deg, rtol=0, atol=1e-12)
    finally:
        envs.close()


def _report_worker_threads(task, emit) -> None:
    """Run in a pool worker: the environment the process started with (/proc/self/environ, before any
    import) and open3d's thread cap."""
    import open3d

    start_env = dict(kv.split("=", 1) for kv in Path("/proc/self/environ").read_text().split("\0") if "=" in kv)
    emit({k: start_env.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "LP_NUM_THREADS")}
         | {"open3d_max_threads": open3d.utility.get_max_threads(), "pid": os.getpid()})


@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs Linux /proc")
def test_pool_workers_start_with_their_share_of_the_cores(monkeypatch):
    """2 workers: each starts with every thread pool capped at cores // 2 (so numpy's BLAS, which reads its
    cap when numpy is imported, gets it too), open3d's own cap included; the parent's environment is left
    as it was."""
    from rotenv.agents import executors

    for k in executors.THREAD_VARS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setattr(executors, "available_cores", lambda: 4)
    got = []
    executors.run_tasks(_report_worker_threads, [0, 1], lambda task, item: got.append(item),
                        executor="process", workers=2)
    assert len(got) == 2 and got[0]["pid"] != os.getpid()
    for item in got:
        assert (item["OPENBLAS_NUM_THREADS"], item["OMP_NUM_THREADS"], item["LP_NUM_THREADS"]) == ("2", "2", "2")
        assert item["open3d_max_threads"] == 2
    assert not any(k in os.environ for k in executors.THREAD_VARS)
