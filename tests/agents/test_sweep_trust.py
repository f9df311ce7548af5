"""A sweep's results cannot mislead (issue 21): every setting that changes the numbers is in the records
(item 1); invalid pairs are broken down by reason, a sweep that measured nothing fails with the reasons and a
partial failure warns (item 2); a served component's identity is part of the run and a resume refuses a
changed one (item 3); a refused resume names only the keys that differ (item 4)."""
from __future__ import annotations

import dataclasses
import json
import warnings

import pandas as pd
import pytest

from helpers import free_port, run_main
from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.errors import InvalidConfigError, NothingMeasuredError

#: slow: tiny sweeps
pytestmark = pytest.mark.slow

TINY = {"width": 160, "height": 120, "num_objects": 3}


def _cfg(**env) -> SweepConfig:
    return SweepConfig(axes=("roll",), step_deg=30.0, seeds=(4,), env_kwargs={**TINY, **env})


def test_records_carry_every_setting_that_changes_the_numbers(tmp_path):
    cfg = _cfg(rotation_mode="homography", rotation_kwargs={"target_hfov_deg": 60.0}, gravity="plane", min_visible_pixels=40)
    df = pd.read_parquet(run_sweep(cfg, tmp_path / "h", progress=False)["records_parquet"])
    row = df.iloc[0]
    assert (row["source"], row["rotation_mode"], row["width"], row["height"], row["gravity"]) == \
        ("simulation", "homography", 160, 120, "plane")
    assert json.loads(row["rotation_kwargs"]) == {"target_hfov_deg": 60.0} and row["min_visible_pixels"] == 40
    assert row["render_profile"] == "fast" and json.loads(row["gravity_kwargs"]) == {}
    # no setting column is empty (an empty text column reads back as float NaN and looks like a metric)
    from rotenv.reporting.grouping import SETTING_COLUMNS

    assert df[list(SETTING_COLUMNS)].notna().all().all() and row["served"] == "{}"


def test_server_down_sweep_fails_with_the_transport_reason(tmp_path, capsys):
    dead = f"http://127.0.0.1:{free_port()}"
    cfg = _cfg(reconstructor="http", reconstructor_kwargs={"url": dead, "retries": 0})
    out = tmp_path / "down"
    with pytest.raises(NothingMeasuredError, match="measured nothing.*transport.*unreachable") as e:
        run_sweep(cfg, out, progress=False)
    assert e.value.paths["records_parquet"].exists()  # records and summary written (a rerun retries)
    summary = (out / "summary.md").read_text()
    rot = pd.read_parquet(out / "records.parquet").query("angle_deg != 0")
    hidden = int(rot["error"].str.startswith("not visible").sum())
    assert 0 < hidden < len(rot) - 1
    # "visibility" counts only the visibility filter: the visible objects failed because the server was not there
    assert f"{100 * (1 - hidden / len(rot)):.1f} % of (object, rotated view) pairs pass the visibility filter" in summary
    assert f"0 of {len(rot)} (object, rotated view) pairs valid" in summary
    assert f"{len(rot) - hidden} transport" in summary and f"{hidden} visibility" in summary
    assert "unreachable" in summary
    code, _, err = run_main(["sweep", "--reconstructor", "http", "--reconstructor-kwargs",
                             json.dumps({"url": dead, "retries": 0}), "--axes", "roll", "--step-deg", "30",
                             "--seeds", "4", "--width", "160", "--height", "120", "--num-objects", "3",
                             "--out", str(tmp_path / "cli"), "--quiet"], capsys)
    assert code == 1 and "measured nothing" in err and "transport" in err


def test_partial_failure_warns_with_the_reasons(tmp_path):
    from rotenv.registry import RECONSTRUCTORS

    class FailsOnMugs:
        """geometric, but every object named mug_* fails"""

        def __init__(self):
            self.inner = RECONSTRUCTORS.make("geometric")

        def reconstruct(self, obs, i):
            if i == 0:
                raise RuntimeError("this model cannot do object 0")
            return self.inner.reconstruct(obs, i)

    RECONSTRUCTORS.register("fails_on_0_t21", FailsOnMugs, overwrite=True)
    try:
        with pytest.warns(UserWarning, match=r"pairs that failed: .*reconstruction failed .*cannot do object 0"):
            run_sweep(_cfg(reconstructor="fails_on_0_t21"), tmp_path / "part", progress=False)
    finally:
        RECONSTRUCTORS.unregister("fails_on_0_t21")
    text = (tmp_path / "part" / "summary.md").read_text()
    assert "reconstruction failed" in text and "cannot do object 0" in text
    # a sweep whose only invalid pairs are the visibility filter's does not warn
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        run_sweep(_cfg(), tmp_path / "fine", progress=False)


def test_resume_refuses_a_server_that_now_serves_another_component(served, tmp_path):
    port = free_port()
    srv = served("reconstructor", "geometric", port=port)
    cfg = _cfg(reconstructor="http", reconstructor_kwargs={"url": srv.url})
    out = tmp_path / "http"
    run_sweep(cfg, out, progress=False, max_views=1)
    conf = json.loads((out / "config.json").read_text())
    assert conf["served"]["reconstructor"]["name"] == "geometric" and "version" in conf["served"]["reconstructor"]
    rec = pd.read_csv(out / "records.csv")
    assert json.loads(rec["served"].iloc[0])["reconstructor"]["name"] == "geometric"
    assert SweepConfig.from_file(out / "config.json").identity() == cfg.identity()  # config.json reads back
    srv.shutdown()
    srv.server_close()
    served("reconstructor", "oracle", port=port)  # restarted with another model
    with pytest.raises(InvalidConfigError, match=r"another served component.*name: \"geometric\" -> \"oracle\""):
        run_sweep(cfg, out, progress=False)


def test_refused_resume_prints_only_the_keys_that_differ(tmp_path):
    cfg = _cfg()
    out = tmp_path / "run"
    run_sweep(cfg, out, progress=False, max_views=1)
    with pytest.raises(InvalidConfigError) as e:
        run_sweep(dataclasses.replace(cfg, step_deg=15.0, env_kwargs={**cfg.env_kwargs, "gravity": "plane"}), out,
                  progress=False)
    msg = str(e.value)
    assert "step_deg: 30.0 -> 15.0" in msg and 'env.gravity: "(unset)" -> "plane"' in msg
    diff = msg.split("Differs (existing -> requested): ")[1]
    assert diff == 'env.gravity: "(unset)" -> "plane"; step_deg: 30.0 -> 15.0'  # nothing else


def test_in_process_registrations_reach_spawned_workers(tmp_path):
    """Item 5: a reconstructor registered in this process runs in a 2-worker sweep, with the serial records."""
    from rotenv.agents.sweep import records_equal
    from rotenv.registry import RECONSTRUCTORS
    from user_plugins import GeometricCopy

    RECONSTRUCTORS.register("geometric_copy_t21", GeometricCopy)
    RECONSTRUCTORS.register("geometric_str_t21", "user_plugins:GeometricCopy")
    try:
        cfg = SweepConfig(axes=("roll",), step_deg=30.0, seeds=(4, 5), env_kwargs={**TINY, "reconstructor": "geometric_copy_t21"})
        a = pd.read_parquet(run_sweep(cfg, tmp_path / "serial", progress=False)["records_parquet"])
        b = pd.read_parquet(run_sweep(dataclasses.replace(cfg, workers=2), tmp_path / "two",
                                      progress=False)["records_parquet"])
        assert records_equal(a, b)
        cfg2 = dataclasses.replace(cfg, workers=2, env_kwargs={**TINY, "reconstructor": "geometric_str_t21"})
        c = pd.read_parquet(run_sweep(cfg2, tmp_path / "str", progress=False)["records_parquet"])
        assert records_equal(a.drop(columns="reconstructor"), c.drop(columns="reconstructor"))
    finally:
        RECONSTRUCTORS.unregister("geometric_copy_t21")
        RECONSTRUCTORS.unregister("geometric_str_t21")


def test_a_registration_workers_cannot_import_is_refused_up_front(tmp_path):
    from rotenv.errors import UsageError
    from rotenv.registry import RECONSTRUCTORS

    class Local:  # defined in a function: a spawned worker cannot import it
        def __init__(self):
            self.inner = RECONSTRUCTORS.make("geometric")

        def reconstruct(self, obs, i):
            return self.inner.reconstruct(obs, i)

    RECONSTRUCTORS.register("local_t21", Local)
    try:
        cfg = SweepConfig(axes=("roll",), step_deg=30.0, seeds=(4, 5), workers=2,
                          env_kwargs={**TINY, "reconstructor": "local_t21"})
        with pytest.raises(UsageError, match=r"reconstructor 'local_t21' is registered in this process.*\"module:attr\""):
            run_sweep(cfg, tmp_path / "out", progress=False)
        assert not (tmp_path / "out").exists()
        run_sweep(dataclasses.replace(cfg, workers=1), tmp_path / "out", progress=False)  # one process: fine
    finally:
        RECONSTRUCTORS.unregister("local_t21")


def test_a_refused_replay_resume_prints_only_the_keys_that_differ(tmp_path):
    from rotenv.agents.replay import run_replay

    env = {**TINY, "reconstructor": "oracle", "gar": False}
    run_replay(out_dir=tmp_path / "r", env_kwargs=env, max_frames=1, progress=False)
    with pytest.raises(InvalidConfigError) as e:
        run_replay(out_dir=tmp_path / "r", env_kwargs=env, max_frames=2, progress=False)
    assert str(e.value).split("Differs (existing -> requested): ")[1] == "max_frames: 1 -> 2"
