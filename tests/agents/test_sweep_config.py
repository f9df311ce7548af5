"""rotenv.agents.sweep_config: sweep configuration files (TOML, YAML, JSON) load, plan and round-trip, and bad
files and settings are refused with what is wrong."""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import pytest

from rotenv.agents.sweep import SweepConfig, view_label
from rotenv.errors import InvalidConfigError


REPO = Path(__file__).resolve().parents[2]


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


def test_negative_seeds_are_refused_by_the_library_too():
    from rotenv.agents.search import SearchConfig
    from rotenv.agents.sweep import SweepConfig

    with pytest.raises(InvalidConfigError, match="seed must be >= 0"):
        SweepConfig(seed=-1)
    with pytest.raises(InvalidConfigError, match=r"seeds \[0, -2\].*>= 0"):
        SweepConfig(seeds=(0, -2))
    for k in ("seed", "episode_seed"):
        with pytest.raises(InvalidConfigError, match=f"{k} must be an integer >= 0"):
            SearchConfig(**{k: -1})
