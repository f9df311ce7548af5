"""Which plane the plane cue takes (rotenv.gravity.plane.supporting_plane, observation_plane_gravity), on
point sets built with a known answer: the plane the objects stand on, not the larger wall; none when the
objects stand on no plane; the reference view's turned estimate, with a note, when the view disagrees."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv import so3
from rotenv.gravity.plane import PlaneGravityConfig, PlaneGravityError, observation_plane_gravity, supporting_plane
from rotenv.observation import Observation, PointMap

# camera frame: the table is y = 0.5 (the camera 0.5 m above it, looking along +z), so its down is +y
DOWN = np.array([0.0, 1.0, 0.0])


def _scene(rng, wall_points=12000, table_points=4000, lift_m=0.0):
    table = np.column_stack([rng.uniform(-0.4, 0.4, table_points), np.full(table_points, 0.5),
                             rng.uniform(0.6, 1.2, table_points)])
    wall = np.column_stack([rng.uniform(-1, 1, wall_points), rng.uniform(-0.6, 0.5, wall_points),
                            np.full(wall_points, 1.5)])
    objects = []
    for cx in (-0.2, 0.0, 0.2):  # boxes 8 cm tall standing on the table (or lifted off it)
        n = 600
        objects.append(np.column_stack([rng.uniform(cx - 0.04, cx + 0.04, n), rng.uniform(0.42, 0.5, n) - lift_m,
                                        rng.uniform(0.8, 0.88, n)]))
    noise = lambda p: p + rng.normal(0, 0.001, p.shape)  # noqa: E731
    return noise(np.concatenate([table, wall])), [noise(o) for o in objects]


def test_the_plane_the_objects_stand_on_not_the_larger_wall():
    bg, objs = _scene(np.random.default_rng(0))
    assert so3.vector_angle_deg(supporting_plane(bg, [], PlaneGravityConfig()).gravity_cam, DOWN) > 80  # largest: the wall
    plane = supporting_plane(bg, objs, PlaneGravityConfig())
    assert so3.vector_angle_deg(plane.gravity_cam, DOWN) < 0.5 and plane.offset_m == pytest.approx(0.5, abs=0.005)


def test_no_estimate_when_the_objects_stand_on_no_plane():
    bg, objs = _scene(np.random.default_rng(1), lift_m=0.3)  # floating 30 cm above the table
    with pytest.raises(PlaneGravityError, match="supports any of the 3 objects"):
        supporting_plane(bg, objs, PlaneGravityConfig())


def _observation(bg, objs, shape=(100, 400)):
    pts = np.concatenate([bg] + objs)
    inst = np.concatenate([np.zeros(len(bg), int)] + [np.full(len(o), i + 1) for i, o in enumerate(objs)])
    n = shape[0] * shape[1]
    P = np.zeros((n, 3), np.float32)
    P[:len(pts)] = pts
    I = np.zeros(n, np.int32)
    I[:len(pts)] = inst
    valid = np.zeros(n, bool)
    valid[:len(pts)] = True
    pm = PointMap(P.reshape(*shape, 3), valid.reshape(shape), np.eye(3))
    return Observation(rgb=np.zeros((*shape, 3), np.uint8), instance=I.reshape(shape), K=np.eye(3),
                       n_objects=len(objs)).with_point_map(pm)


def test_a_view_that_disagrees_with_the_reference_falls_back_and_says_so():
    bg, objs = _scene(np.random.default_rng(2))
    cfg = PlaneGravityConfig()
    agree = observation_plane_gravity(_observation(bg, objs), cfg, so3.exp(np.radians([3, 0, 0])) @ DOWN)
    assert agree.note == "" and so3.vector_angle_deg(agree.gravity_cam, DOWN) < 0.5
    assert agree.details["gravity_plane_offset_m"] == pytest.approx(0.5, abs=0.005)
    prior = so3.exp(np.radians([15, 0, 0])) @ DOWN  # 15 deg off: beyond the 10 deg bound
    fell = observation_plane_gravity(_observation(bg, objs), cfg, prior)
    off = so3.vector_angle_deg(agree.gravity_cam, prior)  # the view's own estimate is the one above
    assert np.allclose(fell.gravity_cam, prior) and f"{off:.1f} deg from the reference view" in fell.note
    assert np.isnan(fell.details["gravity_plane_inliers"])
    lifted, objs_up = _scene(np.random.default_rng(3), lift_m=0.3)  # no plane of its own: the prior, said so
    none = observation_plane_gravity(_observation(lifted, objs_up), cfg, DOWN)
    assert np.allclose(none.gravity_cam, DOWN) and none.note.startswith("no plane of its own")


def test_without_a_reference_estimate_a_view_s_own_is_marked_unchecked():
    """A NaN prior (the reference view had no estimate): the view's own plane stands, the note says it is
    unchecked; with no plane of its own either, no estimate, and the error says there was nothing to fall back to."""
    bg, objs = _scene(np.random.default_rng(4))
    own = observation_plane_gravity(_observation(bg, objs), PlaneGravityConfig(), np.full(3, np.nan))
    assert so3.vector_angle_deg(own.gravity_cam, DOWN) < 0.5 and own.note.startswith("unchecked")
    assert own.details["gravity_plane_offset_m"] == pytest.approx(0.5, abs=0.005)
    lifted, objs_up = _scene(np.random.default_rng(5), lift_m=0.3)
    with pytest.raises(PlaneGravityError, match="no estimate to fall back to"):
        observation_plane_gravity(_observation(lifted, objs_up), PlaneGravityConfig(), np.full(3, np.nan))


def test_the_env_tells_the_cue_when_the_reference_view_had_no_estimate():
    """Through the env: a reference view without an estimate (its GAR skipped) makes the rotated view's own
    plane 'unchecked' in ``info["gravity_note"]``, not silently a plain estimate."""
    from helpers import make_env

    env = make_env(gravity="plane")
    real = env.pipeline.gravity

    class NoneAtTheReference:  # the plane cue, except that it finds nothing at the reference view
        uses_reference_gravity = True

        def __call__(self, observation, gravity_prior_cam=None):
            if gravity_prior_cam is None:
                raise PlaneGravityError("no plane (injected at the reference view)")
            return real(observation, gravity_prior_cam=gravity_prior_cam)

    env.pipeline.gravity = NoneAtTheReference()
    _, info = env.reset(seed=3)
    assert info["gravity_error"].startswith("PlaneGravityError")
    _, _, _, _, info = env.step(np.radians([10.0, 0.0, 0.0]))
    assert info["gravity_note"].startswith("unchecked") and np.isfinite(info["gravity_err_deg"])
    env.close()
