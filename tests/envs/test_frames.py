"""rotenv.envs.frames: the protocol on recorded frames (frame folders).

* Round trip: the env's homography-mode reference renders written as a frame folder and swept with
  ``frames=`` give the env's own homography-mode records on the same scenes (every object, every metric).
* Frames without truth give the consistency metrics only; Gymnasium's check_env passes; frame ids that
  would share a file, a failed plane estimate and seeds that are not frames are refused or reported."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rotenv.agents.sim_frames import write_sim_frames
from rotenv.envs.frames import make_frames_env
from rotenv.io.frames import FrameData, FrameFolderError, FrameObject, read_frame_folder, write_frame_folder

#: slow: frame folders written and swept
pytestmark = pytest.mark.slow


SEEDS = (0, 1)
#: metric columns of the records compared in the round trip
GAR_COLS = ("gar_icp_c_deg", "gar_rot_err_deg", "gar_tilt_err_deg")
#: measured: layout and penetration metrics agree to < 1e-12 (deg / unitless). GAR's iterative refinement
#: stops at its optimiser's tolerance, so the 1e-16 difference between the env's gravity (from MuJoCo's camera
#: matrix) and the frames' (the reference gravity turned by R_a) moves it by up to 1.2e-3 deg (a mug in a flat
#: basin of the GAR loss, seed 0, pitch -20); the bound is a few times that
TOL, TOL_GAR = 1e-9, 5e-3


@pytest.fixture(scope="module")
def sim_frames_640(tmp_path_factory) -> Path:
    """The env's reference renders (homography mode, default 640x480) of SEEDS as a frame folder."""
    d = tmp_path_factory.mktemp("frames") / "sim640"
    write_sim_frames(d, SEEDS)
    return d


def test_round_trip_sweep_matches_env_homography(sim_frames_640, tmp_path):
    """``sweep --frames`` of the written references == the env's homography sweep (same plan, seeds, defaults)."""
    from rotenv.agents.sweep import SweepConfig, run_sweep
    from rotenv.io.records import load_records

    plan = dict(axes=("roll", "pitch", "yaw"), step_deg=20.0, grid=({"views": [[30, -20, 20], [-20, 15, -20]]},))
    env_cfg = SweepConfig(**plan, seeds=SEEDS, env_kwargs={"rotation_mode": "homography"})
    fr_cfg = SweepConfig(**plan, frames=str(sim_frames_640))
    a = load_records(run_sweep(env_cfg, tmp_path / "env", progress=False)["records_csv"])
    b = load_records(run_sweep(fr_cfg, tmp_path / "frames", progress=False)["records_csv"])
    assert set(b["scene"]) == {str(sim_frames_640)} and set(b["seed"]) == set(SEEDS)
    key = ["episode", "axis", "view", "object"]
    m = a.merge(b, on=key, suffixes=("_env", "_fr"), validate="one_to_one")
    assert len(m) == len(a) == len(b) and len(a) >= 2 * 11 * 4
    assert (m["valid_env"] == m["valid_fr"]).all() and m["valid_env"].sum() > len(m) // 2
    compared = 0
    for col in [c for c in a.columns if c.endswith(("_deg", "_drift")) or c.startswith(("pen_rate", "gar_pen"))]:
        x, y = m[f"{col}_env"].to_numpy(float), m[f"{col}_fr"].to_numpy(float)
        assert (np.isnan(x) == np.isnan(y)).all(), col
        if np.isfinite(x).any():
            tol = TOL_GAR if col in GAR_COLS else TOL
            assert np.nanmax(np.abs(x - y)) <= tol, (col, np.nanmax(np.abs(x - y)))
            compared += 1
    assert compared >= 12
    # the frames carry every object's pose: the accuracy metric is there, as in the env
    assert np.isfinite(m.loc[m["valid_fr"], "tilt_err_deg_fr"]).all()


def test_frames_without_truth_give_consistency_metrics_only(sim_frames_small, tmp_path):
    """Strip the poses and gravity: layouts and GAR (plane) still scored, accuracy and gravity error NaN."""
    F = read_frame_folder(sim_frames_small)
    frames = [F.load(0)]
    bare = [FrameData(f.rgb, f.depth_m, f.instance, f.K, tuple(FrameObject(o.name, o.kind) for o in f.objects))
            for f in frames]
    write_frame_folder(tmp_path / "bare", bare)
    with pytest.raises(ValueError, match="gravity='gt' needs the true gravity"):
        make_frames_env(tmp_path / "bare", width=320, height=240, gravity="gt").reset()
    env = make_frames_env(tmp_path / "bare", width=320, height=240, gravity="plane")
    env.reset()
    _, _, _, _, info = env.step(np.radians([10.0, 0.0, 0.0]))
    v = info["valid"]
    assert v.sum() >= 2 and np.isfinite(info["icp_c_deg"][v]).all() and np.isfinite(info["gar_icp_c_deg"][v]).all()
    assert np.isnan(info["tilt_err_deg"]).all() and np.isnan(info["gravity_err_deg"])
    # a source camera narrower than the target crop is refused with the way out
    narrow = [FrameData(f.rgb, f.depth_m, f.instance, f.K * np.array([[4, 1, 1], [1, 4, 1], [1, 1, 1]]), f.objects)
              for f in bare]
    write_frame_folder(tmp_path / "narrow", narrow)
    with pytest.raises(ValueError, match="must exceed the target's.*target_hfov_deg"):
        make_frames_env(tmp_path / "narrow", width=320, height=240, gravity="plane").reset()
    # the 16-bit mm depth PNG round trip: within half a millimetre of the float depth
    back = read_frame_folder(tmp_path / "bare").load(0)
    assert np.abs(back.depth_m - frames[0].depth_m).max() <= 0.0005 + 1e-6
    assert (back.instance == frames[0].instance).all() and (back.rgb == frames[0].rgb).all()


def test_frame_env_passes_gymnasium_check_env(sim_frames_small, monkeypatch):
    """As for the Franka env (docs/env.md, "check_env and NaN"): gymnasium compares infos without equal_nan,
    and NaN is "not computed"; with that one comparison NaN-aware the whole checker passes."""
    import gymnasium.utils.env_checker as checker
    from helpers import nan_aware_equivalence

    monkeypatch.setattr(checker, "data_equivalence", nan_aware_equivalence)
    env = make_frames_env(sim_frames_small, width=320, height=240, gar=False)
    checker.check_env(env, skip_render_check=True)
    o1, i1 = env.reset(seed=5)
    o2, i2 = env.reset(seed=5)
    assert i1["frame_index"] == i2["frame_index"] and (o1["rgb"] == o2["rgb"]).all()
    env.close()


def test_frame_folder_refusals_and_a_failed_plane_estimate(sim_frames_small, tmp_path):
    """Frame ids that would share a file are refused; a view whose plane estimate fails keeps its layouts,
    skips GAR and says why in info and the records; a frames sweep's seeds must be frames of the folder."""
    from dataclasses import replace

    from rotenv.agents.sweep import SweepConfig, run_sweep
    from rotenv.errors import InvalidConfigError
    from rotenv.io.records import rows_from_info

    f = read_frame_folder(sim_frames_small).load(0)
    with pytest.raises(FrameFolderError, match="already took"):
        write_frame_folder(tmp_path / "dup", [replace(f, frame_id="a/b"), replace(f, frame_id="a_b")])
    # no background pixel left: the supporting plane cannot be estimated
    no_bg = replace(f, instance=np.where(f.instance > 0, f.instance, 1).astype(np.int32))
    write_frame_folder(tmp_path / "nobg", [no_bg])
    env = make_frames_env(tmp_path / "nobg", width=320, height=240, gravity="plane")
    try:
        _, info = env.reset()
        assert info["gravity_error"] and np.isnan(info["gravity_err_deg"]), info["gravity_error"]
        _, _, _, _, info = env.step(np.radians([5.0, 0.0, 0.0]))
        assert info["gravity_error"] and np.isnan(info["gar_icp_c_deg"]).all()
        rows = rows_from_info(info, {"scene": "s", "episode": 0, "axis": "roll", "view": "5"})
        assert rows and all(r["gravity_error"] == info["gravity_error"] for r in rows)
    finally:
        env.close()
    cfg = SweepConfig(frames=str(sim_frames_small), seeds=(0, 99), step_deg=10.0, axes=("roll",),
                      env_kwargs={"width": 320, "height": 240})
    with pytest.raises(InvalidConfigError, match=r"seed\(s\) \[99\] are not frames of"):
        run_sweep(cfg, tmp_path / "sweep", progress=False)
    assert not (tmp_path / "sweep").exists()
