"""GAR's answer is a function of the problem, not of float noise (docs/metrics.md, "GAR stability").

The cases imitate what broke before: the ``geometric`` reconstructor's boxes (an oriented box of the visible
points, so a model of the wrong shape) refined against a partial, noisy view of the real object, with the
gravity cue fixing the tilt and leaving the turn about gravity to the point map, where the loss is flat.
Rounding the inputs to float32 (as BOP files, PLY and HTTP hand them back) moved the old solver's result by up
to 20 deg on such views (0.24 deg on the cases below); the bound here is a few times what the current solver
shows (max 0.0011 deg on the cases below, 0.0046 deg over the 488 GAR calls of scripts/gar_stability.py's
sweep).
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from rotenv import so3
from rotenv.metrics.pointcloud import sample_surface
from rotenv.pipeline.gar import GARConfig, refine_rotation

#: deg; the largest change the float32 rounding may make to a refined rotation (measured max: 0.0011)
F32_BOUND_DEG = 0.005
N_CASES = 24


def _f32(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).astype(np.float32).astype(np.float64)


def _box_case(k: int) -> dict:
    """One refinement problem: C samples a box (the wrong shape), Y the camera-facing half of a bumped box
    or a cylinder seen from above at 20-60 deg, 1 mm noise; R starts 10-25 deg off an upright pose."""
    rng = np.random.default_rng(1000 + k)
    ext = np.array([1.0, rng.uniform(0.4, 0.9), rng.uniform(0.25, 0.8)])
    if k % 3 == 2:
        true = trimesh.creation.cylinder(radius=0.5 * ext[1], height=ext[2], sections=24)
    else:
        true = trimesh.creation.box(extents=ext)
        knob = trimesh.creation.box(extents=(0.3, 0.2, 0.2))
        knob.apply_translation((rng.uniform(-0.3, 0.3), rng.uniform(-0.15, 0.15), 0.5 * ext[2]))
        true = trimesh.util.concatenate([true, knob])
    true.apply_translation(-true.bounds.mean(axis=0))
    true.apply_scale(1.0 / true.extents.max())
    model = trimesh.creation.box(extents=true.extents * rng.uniform(0.9, 1.1, size=3))
    model.apply_scale(1.0 / model.extents.max())
    C = sample_surface(model, 500, seed=k)
    R_cam_world = Rotation.from_euler("x", -np.pi / 2 - rng.uniform(0.35, 1.05)).as_matrix()
    R_true = R_cam_world @ Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
    g = R_cam_world @ np.array([0.0, 0.0, -1.0])
    t = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.4, 0.8)])
    s = float(rng.uniform(0.06, 0.2))
    pts, face = trimesh.sample.sample_surface(true, 6000, seed=k + 100)
    X = s * np.asarray(pts) @ R_true.T + t
    facing = np.einsum("ij,ij->i", true.face_normals[face] @ R_true.T, X) < 0
    Y = X[facing][:1500] + rng.normal(scale=0.001, size=(min(1500, int(facing.sum())), 3))
    axis = rng.normal(size=3)
    R0 = Rotation.from_rotvec(np.radians(rng.uniform(10.0, 25.0)) * axis / np.linalg.norm(axis)).as_matrix() @ R_true
    return dict(R=R0, t=t, s=s, C=C, Y=Y, g=g)


def _rounded(case: dict) -> dict:
    out = {k: _f32(v) for k, v in case.items() if k != "s"}
    out["s"] = float(np.float32(case["s"]))
    return out


@pytest.fixture(scope="module")
def cases() -> list[dict]:
    return [_box_case(k) for k in range(N_CASES)]


def test_float32_rounding_moves_no_refinement_beyond_the_bound(cases):
    """Max over every case, not a median: one view that jumps to another minimum is a flipped figure."""
    changes = []
    for case in cases:
        a = refine_rotation(**case)
        b = refine_rotation(**_rounded(case))
        changes.append(float(so3.angle_deg(a.R.T @ b.R)))
    assert max(changes) <= F32_BOUND_DEG, [f"{c:.4f}" for c in changes]


def test_float32_rounding_moves_no_tilt_beyond_the_bound(cases):
    """The upright axis (what gar_tilt_err_deg measures) moves even less than the whole rotation."""
    for case in cases:
        a = refine_rotation(**case).R[:, 2]
        b = refine_rotation(**_rounded(case)).R[:, 2]
        assert so3.vector_angle_deg(a, b) <= F32_BOUND_DEG


def test_result_is_a_converged_minimum(cases):
    """Restarting from the result does not move it: the solver stops at a minimum of its objective, not at
    a point its path reached (the old stop at a 1e-4 relative decrease left it several degrees short)."""
    for case in cases[:8]:
        a = refine_rotation(**case)
        b = refine_rotation(**{**case, "R": a.R})
        assert so3.angle_deg(a.R.T @ b.R) <= F32_BOUND_DEG
        assert b.loss_final <= a.loss_final + 1e-12


def test_one_soft_neighbour_is_the_hard_chamfer_loss(cases):
    """soft_neighbours=1 is the exact subsampled Chamfer objective of gar_loss (all points used here)."""
    from rotenv.pipeline.gar import gar_loss

    case = cases[0]
    res = refine_rotation(**case, config=GARConfig(soft_neighbours=1, n_points=4096, max_iters=0))
    assert res.loss_init == pytest.approx(gar_loss(case["R"], case["t"], case["s"], case["C"], case["Y"],
                                                   case["g"], 0.5), rel=1e-12)
