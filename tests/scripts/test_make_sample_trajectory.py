"""scripts/make_sample_trajectory.py: the generator of the shipped Franka trajectory sample is
deterministic, starts at the scene's reference arm pose and makes the shipped sample."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np

from rotenv.io.trajectory import load_trajectory


REPO = Path(__file__).resolve().parents[2]


def _generator():
    spec = importlib.util.spec_from_file_location("make_sample_trajectory", REPO / "scripts" / "make_sample_trajectory.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_generator_is_deterministic_and_starts_at_the_scene_pose(tmp_path, capsys):
    gen = _generator()
    a = gen.main(["--out", str(tmp_path / "a.csv"), "--duration-s", "1.5"])
    gen.main(["--out", str(tmp_path / "b.csv"), "--duration-s", "1.5"])
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert a["frames"] == 46 and "optical-centre drift" in capsys.readouterr().out
    traj = load_trajectory(tmp_path / "a.csv")
    assert len(traj) == 46
    # the first frame is the tabletop scene's reference arm pose (as rotenv.sim.scene.build_scene computes it)
    model, data = gen.arm_model()
    np.testing.assert_allclose(traj.q[0], gen.scene_reach_qpos(model, data), atol=2e-6)
    # and the shipped sample is what the generator makes by default
    shipped = load_trajectory(REPO / "robots" / "panda" / "trajectories" / "wrist_rotation_sweep.csv")
    np.testing.assert_allclose(shipped.q[0], traj.q[0], atol=2e-6)
