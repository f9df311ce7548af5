"""The frames env's gravity default (issue 21, item 8): no real recording has the truth, so without
``gravity`` GAR uses the best cue the folder carries -- the truth, then a measured gravity, then the table
plane -- and a sweep records which one it used. An explicit ``gravity`` is kept."""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

from rotenv.envs.frames import best_gravity_cue, make_frames_env
from rotenv.io.frames import read_frame_folder, write_frame_folder


@pytest.fixture(scope="module")
def folders(sim_frames_small, tmp_path_factory):
    """The same two frames with the truth (T_world_cam + gravity_world), with a measured gravity only, and bare."""
    F = read_frame_folder(sim_frames_small)
    frames = [F.load(i) for i in (0, 1)]
    root = tmp_path_factory.mktemp("gravity")
    measured = [dataclasses.replace(f, T_world_cam=None, gravity_cam=F.true_gravity_cam(i))
                for i, f in enumerate(frames)]
    bare = [dataclasses.replace(f, T_world_cam=None, gravity_cam=None) for f in frames]
    return {"gt": sim_frames_small,
            "imu": write_frame_folder(root / "imu", measured).parent,
            "plane": write_frame_folder(root / "plane", bare).parent}


@pytest.mark.parametrize("cue", ["gt", "imu", "plane"])
def test_the_default_is_the_best_cue_the_folder_carries(folders, cue):
    assert best_gravity_cue(read_frame_folder(folders[cue])) == cue
    env = make_frames_env(folders[cue], width=160, height=120)
    try:
        assert env.pipeline_config.gravity == cue
        env.reset(options={"frame": 0})
        _, _, _, _, info = env.step(np.radians([10.0, 0.0, 0.0]))
        assert not info["gravity_error"]  # the cue gave an estimate: GAR ran
    finally:
        env.close()
    explicit = make_frames_env(folders[cue], width=160, height=120, gravity="plane")
    assert explicit.pipeline_config.gravity == "plane"
    explicit.close()


@pytest.mark.slow
def test_a_frames_sweep_records_the_cue_it_used(folders, tmp_path):
    from rotenv.agents.sweep import SweepConfig, run_sweep

    cfg = SweepConfig(axes=("roll",), step_deg=30.0, frames=str(folders["imu"]), seeds=(0,),
                      env_kwargs={"width": 160, "height": 120})
    df = pd.read_parquet(run_sweep(cfg, tmp_path / "sw", progress=False)["records_parquet"])
    assert (df["gravity"] == "imu").all() and (df["source"] == "frames").all()
