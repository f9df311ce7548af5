"""Plane gravity (``gravity="plane"``) on two real sensor frames (tests/data/real_rgbd, masks from `rotenv frames
masks`), rotated with the frames env's protocol to the reference view, the eight corners of the action box and
the six axis extremes: within a few degrees of the hand-fitted table turned by the known rotation on every
view, a view whose own plane disagrees falls back to the reference view's turned estimate and says so, and
the estimate does not depend on the RANSAC seed."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from rotenv import so3
from rotenv.envs.frames import make_frames_env

pytestmark = pytest.mark.slow  # 15 views of two real frames

#: measured max over the 15 views: 2.10 deg (graspnet_kinect), 2.92 deg (tum_desk); the previous cue (the
#: largest background plane) was 25.0 and 92.0 deg off at its worst (the robot's base plate, the partition)
BOUND_DEG = 4.0
#: the reference view, the eight corners of the action box (30, 20, 20 deg), the six axis extremes (radians)
VIEWS = [np.zeros(3)] + [np.radians(v) for v in itertools.product((-30, 30), (-20, 20), (-20, 20))] + \
        [np.radians(v) for v in ((30, 0, 0), (-30, 0, 0), (0, 20, 0), (0, -20, 0), (0, 0, 20), (0, 0, -20))]


def _views(folder, **gravity_kwargs):
    """Per view: (error to the hand-fitted table, deg; info)."""
    env = make_frames_env(folder, width=320, height=240, gravity="plane", gravity_kwargs=gravity_kwargs, depth="gt",
                          gar=False, reconstructor="geometric", rotation_kwargs={"target_hfov_deg": 40.0})
    out = []
    try:
        for k, a in enumerate(VIEWS):
            info = env.reset(options={"frame": 0})[1] if k == 0 else env.step(a)[4]
            out.append((info["gravity_err_deg"], info))
    finally:
        env.close()
    return out


@pytest.mark.parametrize("name", ["graspnet_kinect", "tum_desk"])
def test_plane_gravity_is_the_table_on_every_view(real_frame_folders, name):
    views = _views(real_frame_folders[name])
    err = np.array([e for e, _ in views])
    print(f"{name}: gravity error to the hand-fitted table (deg), reference {err[0]:.2f}, max {err.max():.2f}, "
          f"fallbacks {sum(bool(i.get('gravity_note')) for _, i in views)}")
    assert np.isfinite(err).all() and err.max() < BOUND_DEG, err.round(2)
    for e, info in views:
        if info.get("gravity_note"):  # fell back: the reason, and no plane of its own in the numbers
            assert "reference view" in info["gravity_note"] and np.isnan(info["gravity_plane_inliers"])
        else:  # its own plane: the table, whose offset is the camera's height above it
            assert info["gravity_plane_inliers"] >= 500 and 0.2 < info["gravity_plane_offset_m"] < 3.0


def test_without_the_check_a_corner_view_takes_the_wrong_plane(real_frame_folders):
    """The check is what keeps the corner views right: with no bound on the disagreement, the TUM desk's
    corners take the partition (about 90 deg off); the choice by support keeps the reference view right."""
    views = _views(real_frame_folders["tum_desk"], max_disagreement_deg=180.0)
    err = np.array([e for e, _ in views])
    assert err[0] < BOUND_DEG and err.max() > 45.0, err.round(2)


def test_plane_gravity_does_not_depend_on_the_seed(real_frame_folders):
    est = []
    for seed in range(4):
        env = make_frames_env(real_frame_folders["tum_desk"], width=320, height=240, gravity="plane", depth="gt",
                              gravity_kwargs={"seed": seed}, gar=False, reconstructor="geometric",
                              rotation_kwargs={"target_hfov_deg": 40.0})
        obs, _ = env.reset(options={"frame": 0})
        env.close()
        est.append(obs["gravity"].astype(np.float64))
    spread = max(so3.vector_angle_deg(g, est[0]) for g in est)
    print(f"tum_desk reference view, seeds 0..3: spread {spread:.4f} deg")
    assert spread < 0.2, spread
