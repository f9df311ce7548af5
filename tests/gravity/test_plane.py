"""Plane gravity (rotenv.gravity.plane, ``gravity="plane"``) on rendered frames stays within a bound over
seeded scenes and the action box, with true and with ``sensor`` depth, in the frames env and the Franka env."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from rotenv import so3
from rotenv.camera import rot_from_action
from rotenv.envs.frames import make_frames_env

#: slow: plane gravity over seeded scenes and the action box
pytestmark = pytest.mark.slow


#: plane gravity: measured max 0.019 deg (gt depth) and 0.024 deg (sensor depth) at 320x240 over 4 seeded
#: scenes and 15 views each (the action box's corners, the axis extremes, the reference)
PLANE_BOUND_DEG = 0.1


def _box_views() -> list[np.ndarray]:
    """The corners of the action box, the six axis extremes and the reference view (radians)."""
    corners = [np.radians(v) for v in itertools.product((-30, 30), (-20, 20), (-20, 20))]
    axes = [np.radians(v) for v in ((30, 0, 0), (-30, 0, 0), (0, 20, 0), (0, -20, 0), (0, 0, 20), (0, 0, -20))]
    return corners + axes + [np.zeros(3)]


def test_plane_gravity_bound_over_scenes_and_action_box(sim_frames_small):
    table = {}
    for depth in ("gt", "sensor"):
        env = make_frames_env(sim_frames_small, width=320, height=240, gravity="plane", depth=depth, gar=True)
        errs = []
        for k in range(len(env.source.folder)):
            obs, info = env.reset(seed=k, options={"frame": k})
            errs.append(info["gravity_err_deg"])
            for a in _box_views():
                obs, _, _, _, info = env.step(a)
                errs.append(info["gravity_err_deg"])
                # obs["gravity"] is the estimate GAR used; its angle to the truth is the reported error
                g_true = rot_from_action(a).T @ env.source.folder.true_gravity_cam(k)
                assert so3.vector_angle_deg(obs["gravity"].astype(float), g_true) == pytest.approx(
                    info["gravity_err_deg"], abs=1e-3)
        if depth == "sensor":  # reproducible: the same seed and view give the same estimate
            env.reset(seed=1, options={"frame": 1})
            again = [env.step(a)[4]["gravity_err_deg"] for a in _box_views()]
            assert again == errs[len(_box_views()) + 2: 2 * len(_box_views()) + 2]
        env.close()
        e = np.array(errs)
        table[depth] = (e.mean(), e.max())
        assert np.isfinite(e).all() and e.max() < PLANE_BOUND_DEG, (depth, e.max())
    print("plane gravity error (deg): " + ", ".join(f"{d}: mean {m:.4f} max {x:.4f}" for d, (m, x) in table.items()))


def test_franka_env_plane_gravity(sim_frames_small):
    from helpers import make_env

    env = make_env(gravity="plane")
    _, info = env.reset(seed=3)
    _, _, _, _, info2 = env.step(np.radians([20.0, -10.0, 10.0]))
    assert 0 <= info["gravity_err_deg"] < PLANE_BOUND_DEG and 0 <= info2["gravity_err_deg"] < PLANE_BOUND_DEG
    env.close()
    gt = make_env()
    _, info = gt.reset(seed=3)
    assert info["gravity_err_deg"] == 0.0
    gt.close()
