"""Helpers the test modules share: ``from helpers import make_env, axis_action, SMALL, ...``.

A plain module, not ``conftest.py``: pytest imports conftest files itself, and under
``--import-mode=importlib`` by a name of its own, so ``from conftest import ...`` either fails there or runs
conftest.py a second time as another module. This module is found in every import mode through pyproject's
``pythonpath = ["tests"]``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np
import trimesh

import rotenv  # registers the env id

if TYPE_CHECKING:
    from rotenv.envs.rotation_env import RotationEnv

#: a small test resolution (pixels)
SMALL = dict(width=320, height=240)


def make_env(**kw) -> RotationEnv:
    """An unwrapped env at the small test resolution (no TimeLimit wrapper in the way)."""
    return gym.make(rotenv.ENV_ID, **{**SMALL, **kw}).unwrapped


def axis_action(axis: str, angle_deg: float) -> np.ndarray:
    """The action (3,) rad that rotates the camera by ``angle_deg`` about one axis ("roll", "pitch", "yaw")."""
    a = np.zeros(3)
    a[("roll", "pitch", "yaw").index(axis)] = np.radians(angle_deg)
    return a


def nan_aware_equivalence(a, b, exact: bool = False) -> bool:
    """gymnasium's data_equivalence, except that NaN equals NaN (its np.allclose has no equal_nan)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(nan_aware_equivalence(a[k], b[k], exact) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(nan_aware_equivalence(x, y, exact) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        if a.dtype == object:
            return all(nan_aware_equivalence(x, y, exact) for x, y in zip(a, b))
        if a.dtype.kind not in "fc":
            return bool(np.all(a == b))
        return bool(np.array_equal(a, b, equal_nan=True)) if exact else np.allclose(a, b, 1e-5, 1e-5, equal_nan=True)
    if isinstance(a, float) and np.isnan(a):
        return isinstance(b, float) and np.isnan(b)
    return bool(a == b)


# ------------------------------------------------------------------------------------------ env sweeps

#: single-axis views of a sweep: roll +-10..30, pitch and yaw +-10..20 deg
SWEEP = [("roll", a) for a in (-30, -20, -10, 10, 20, 30)] + \
        [(ax, a) for ax in ("pitch", "yaw") for a in (-20, -10, 10, 20)]


def sweep_rows(env, seeds, sweep=SWEEP):
    """One row per valid (seed, view, object), with the reference and rotated layouts (``R0``, ``Ra``)."""
    rows = []
    for seed in seeds:
        _, info0 = env.reset(seed=seed)
        for axis, angle in sweep:
            _, r, _, _, info = env.step(axis_action(axis, angle))
            for i in np.flatnonzero(info["valid"]):
                rows.append(dict(seed=seed, axis=axis, angle=angle, sym=info["object_symmetry"][i],
                                 kind=info["object_kinds"][i], R0=info0["layout_R"][i], Ra=info["layout_R"][i],
                                 **{k: info[k][i] for k in ("icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift",
                                                             "gar_icp_c_deg", "gar_rot_err_deg")},
                                 pen_rate_ref=info["pen_rate_ref"]))
    return rows


def same_info(a: dict, b: dict) -> None:
    """Two step infos are equal, bit for bit, but for the wall-clock timings."""
    assert set(a) == set(b)
    for k in a:
        if k == "timings_ms":
            continue
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x, y, err_msg=k)
        else:
            assert x.tolist() == y.tolist(), k


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on (now)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ------------------------------------------------------------------------------------------ the command line

def run_main(argv, capsys) -> tuple[int, str, str]:
    """``main(argv)`` in this process: (exit code, stdout, stderr); argparse's exit is caught too. Paths in
    ``argv`` are passed as strings."""
    from rotenv.cli.main import main

    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def one_error_line(err: str, command: str) -> str:
    """The one line ``rotenv <command>: error: ...`` that stderr must be (no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rotenv {command}: error: "), lines[0]
    assert "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------------------------------ SAM 3D outputs

#: OpenCV <-> PyTorch3D camera (x left, y up)
F_P3D = np.diag([-1.0, -1.0, 1.0])


def quat_wxyz(Rm: np.ndarray) -> np.ndarray:
    """A rotation's quaternion, scalar first, from its axis and angle (not via the quaternion routines)."""
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_matrix(Rm).as_rotvec()
    th = np.linalg.norm(rv)
    axis = rv / th if th > 0 else np.array([1.0, 0.0, 0.0])
    return np.concatenate([[np.cos(th / 2)], np.sin(th / 2) * axis])


def to_sam3d_output(C: np.ndarray, faces: np.ndarray, R: np.ndarray, t: np.ndarray, s: float,
                    e0: float = 0.93, c0=(0.02, -0.015, 0.03), wrong: str = "") -> dict:
    """SAM 3D's output for an object with canonical vertices C (rotenv: X = s R C + t, OpenCV camera), written
    in SAM 3D's conventions: a Z-up local mesh p_zup = e0 C + c0 (not normalised, as SAM 3D's is not exactly),
    exported Y-up (x, z, -y); layout in PyTorch3D's camera frame, row vectors p_p3d = (s_sam p_zup) R(q) + t_sam,
    q scalar first. ``wrong`` builds it with one convention wrong, for the tests that must catch it."""
    import torch
    import trimesh

    c0 = np.asarray(c0, dtype=np.float64)
    p_zup = e0 * C + c0
    Fw = np.eye(3) if wrong == "opencv_frame" else F_P3D
    # camera-frame column form: p_p3d = Fw (s R C + t) = s_sam A p_zup + t_sam with A = Fw R, s_sam = s / e0
    A = Fw @ R
    s_sam = s / e0
    t_sam = Fw @ t - s_sam * A @ c0
    Rq = A if wrong == "transposed" else A.T  # row vectors: p @ Rq = (Rq^T p)^T, so Rq = A^T
    q = quat_wxyz(Rq)
    if wrong == "xyzw":
        q = np.roll(q, -1)
    glb_v = p_zup if wrong == "glb_zup" else np.column_stack([p_zup[:, 0], p_zup[:, 2], -p_zup[:, 1]])
    glb = trimesh.Trimesh(glb_v, faces, process=False)
    # the fixture itself: applying SAM 3D's row-vector composition and the frame change gives the truth back
    if not wrong:
        p_p3d = s_sam * p_zup @ Rq + t_sam
        assert np.abs(p_p3d @ F_P3D - (s * C @ R.T + t)).max() < 1e-12
    return {"rotation": torch.tensor(q[None], dtype=torch.float64),
            "translation": torch.tensor(t_sam[None], dtype=torch.float64),
            "scale": torch.tensor([[s_sam] * 3], dtype=torch.float64), "glb": glb,
            "coords": torch.zeros((1, 4), dtype=torch.int64), "downsample_factor": 1.0}


def bop_sweep_config():
    """The small oracle sweep the BOP tests export and score: seed 4, 4 objects, roll in 15 deg steps, 320x240."""
    from rotenv.agents.sweep import SweepConfig

    return SweepConfig(axes=("roll",), step_deg=15.0, seeds=(4,),
                       env_kwargs={**SMALL, "num_objects": 4, "reconstructor": "oracle"})


def bop_scene_files(export):
    """(scene folder, scene_camera, scene_gt, scene_gt_info, rotenv_views) of the ``bop_export`` fixture's scene."""
    import json

    d = export / "views" / "test" / "000000"
    load = lambda name: json.loads((d / name).read_text())  # noqa: E731
    return d, load("scene_camera.json"), load("scene_gt.json"), load("scene_gt_info.json"), load("rotenv_views.json")


#: the depth-adapter tests' view: 160 x 120 px, f = 150 px, principal point at the image centre
DEPTH_H, DEPTH_W = 120, 160
DEPTH_K = np.array([[150.0, 0.0, (DEPTH_W - 1) / 2], [0.0, 150.0, (DEPTH_H - 1) / 2], [0.0, 0.0, 1.0]])


def depth_observation(depth_m=None):
    """A seeded (DEPTH_H, DEPTH_W) RGB view with some structure (a darker left half), no objects, ``DEPTH_K``."""
    from rotenv.observation import Observation

    rng = np.random.default_rng(7)
    rgb = (rng.random((DEPTH_H, DEPTH_W, 3)) * 255).astype(np.uint8)
    rgb[:, : DEPTH_W // 2] //= 3  # some structure
    return Observation(rgb=rgb, instance=np.zeros((DEPTH_H, DEPTH_W), np.int32), K=DEPTH_K, n_objects=0,
                       depth_m=depth_m)


def privileged_depth(depth_gt):
    """Privileged data holding only a true depth image (no objects, the reference view, gravity +y)."""
    from rotenv.observation import Privileged

    return Privileged(truth=(), R_cur_ref=np.eye(3), t_cur_ref=np.zeros(3), gravity_cam=np.array([0.0, 1.0, 0.0]),
                      depth_gt_m=depth_gt)


#: the stage-1 perturbation of the true pose (deg, mm) that the pose-stage tests ask a stage to undo
PERTURB_DEG, PERTURB_MM = 3.0, 4.0


class PerturbedTruth:
    """Stage 1 for the pose-stage tests: the true mesh and scale, the true pose turned by PERTURB_DEG about a
    seeded axis and shifted by PERTURB_MM (reads the truth, so declares it). The ``perturbed_stage1`` fixture
    registers it."""

    uses_privileged = True

    def reconstruct(self, observation, i, privileged):
        from rotenv.recon.base import ObjectRecon

        o = privileged.truth[i]
        return ObjectRecon(o.canonical_mesh, *perturb(o, i), float(o.scale_m))


def perturb(o, i):
    """(R, t) of truth ``o`` (object index ``i``) turned by PERTURB_DEG about, and shifted by PERTURB_MM along,
    seeded directions."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(100 + i)
    ax = rng.normal(size=3)
    d = rng.normal(size=3)
    R = Rotation.from_rotvec(np.radians(PERTURB_DEG) * ax / np.linalg.norm(ax)).as_matrix() @ o.R_cam_obj
    return R, o.t_cam_obj + PERTURB_MM * 1e-3 * d / np.linalg.norm(d)


# ------------------------------------------------------------------------------------------ view results by hand

#: canonical box of unequal extents (no symmetry of revolution), inside [-0.5, 0.5]^3, and 500 seeded samples of
#: its surface (shared by the views a test compares)
BOX = trimesh.creation.box(extents=(1.0, 0.6, 0.3))
BOX_SAMPLES = trimesh.sample.sample_surface(BOX, 500, seed=1)[0]


def box_result(R, t, s, C=BOX_SAMPLES, gar_R=None):
    """A pipeline ObjectResult of :data:`BOX` at layout (R camera <- canonical, t m, s m), canonical points C."""
    from rotenv.metrics.physics import convex_hull3
    from rotenv.pipeline import pipeline
    from rotenv.recon.base import ObjectRecon

    return pipeline.ObjectResult(ObjectRecon(BOX, np.asarray(R, float), np.asarray(t, float), float(s)),
                                 canonical_points=C, canonical_hull=convex_hull3(BOX.vertices), gar_R=gar_R,
                                 segment_points=np.zeros((0, 3)), observed_points=np.zeros((0, 3)))


def view_result(objs):
    """A pipeline ViewResult holding ``objs`` (ObjectResults) over an empty 2 x 2 point map."""
    from rotenv.observation import PointMap
    from rotenv.pipeline import pipeline

    return pipeline.ViewResult(PointMap(np.zeros((2, 2, 3), np.float32), np.zeros((2, 2), bool), np.eye(3)),
                               list(objs), {})


def depth_only_view(depth, K):
    """(Observation, Privileged) of a view without a depth channel (as in simulation) whose truth holds
    ``depth`` (H, W) metres; no objects, intrinsics ``K``."""
    from rotenv.observation import Observation, Privileged

    h, w = depth.shape
    obs = Observation(rgb=np.zeros((h, w, 3), np.uint8), instance=np.zeros((h, w), np.int32), K=K, n_objects=0)
    return obs, Privileged(truth=(), R_cur_ref=np.eye(3), t_cur_ref=np.zeros(3), gravity_cam=np.array([0, 1.0, 0]),
                           depth_gt_m=depth)


def unit(v) -> np.ndarray:
    """``v`` divided by its norm (float64)."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def asymmetric_cloud(n: int = 1500, seed: int = 0) -> np.ndarray:
    """(~4n/3, 3) surface samples of an asymmetric object (a box with an off-centre block on top), centred near
    the origin, ~0.4 m."""
    from rotenv.metrics.pointcloud import sample_surface

    body = trimesh.creation.box((0.30, 0.18, 0.10))
    knob = trimesh.creation.box((0.08, 0.06, 0.12))
    knob.apply_translation((0.09, 0.04, 0.11))
    return np.vstack([sample_surface(body, n, seed), sample_surface(knob, n // 3, seed + 1)])


# -- the real RGB-D frames of tests/data/real_rgbd (README there: sources, licences)
REAL_RGBD = Path(__file__).parent / "data" / "real_rgbd"
#: per real frame folder, the depth unit its import needs (None: the intrinsics file says it)
REAL_RGBD_UNITS = {"graspnet_kinect": None, "tum_desk": 0.0002}


def real_rgbd_reference() -> dict:
    """The hand annotation of the real frames (objects' boxes and points, bare-table rectangles)."""
    return json.loads((REAL_RGBD / "reference_objects.json").read_text())


def import_real_rgbd(name: str, out_dir) -> Path:
    """The real RGB-D folder ``name`` imported into the frame folder ``out_dir`` (no masks); its index path."""
    from rotenv.io.frame_import import import_frames

    unit = REAL_RGBD_UNITS[name]
    return import_frames(REAL_RGBD / name, out_dir, options={} if unit is None else {"depth_unit_m": unit})[0]


def hand_table_gravity(depth_m: np.ndarray, K: np.ndarray, name: str) -> tuple[np.ndarray, float]:
    """(down (3,), rms m): minus the normal (towards the camera) of the least-squares plane through the points
    of the hand-picked bare-table rectangles of frame ``name``, and the plane's rms residual."""
    from rotenv.camera import backproject

    P = backproject(depth_m, K)
    pts = np.concatenate([P[v0:v1, u0:u1][depth_m[v0:v1, u0:u1] > 0]
                          for u0, v0, u1, v1 in real_rgbd_reference()["table_regions"][name]]).astype(np.float64)
    c = pts.mean(axis=0)
    n = np.linalg.svd(pts - c, full_matrices=False)[2][2]
    n = n if n @ -c > 0 else -n
    return -n, float(np.sqrt(np.mean(((pts - c) @ n) ** 2)))


def pose_with_down(g_cam: np.ndarray) -> np.ndarray:
    """(4, 4) a ``T_world_cam`` whose world gravity (0, 0, -1) is the camera-frame down ``g_cam``."""
    z = -np.asarray(g_cam, dtype=np.float64)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z])
    return T


# ------------------------------------------------------------------------------------------ benchmark cards

#: the views of :func:`benchmark_records`: (axis, label, angle_deg)
BENCH_VIEWS = [("roll", "roll=+0,pitch=+0,yaw=+0", 0.0), ("roll", "roll=+10,pitch=+0,yaw=+0", 10.0),
               ("roll", "roll=-10,pitch=+0,yaw=+0", -10.0), ("pitch", "roll=+0,pitch=+10,yaw=+0", 10.0),
               ("grid", "roll=+30,pitch=+20,yaw=+20", 43.4)]


def benchmark_records(n_scenes=6, seed=0, scale=1.0):
    """Synthetic benchmark records (:mod:`rotenv.agents.benchmark_card`'s input): 4 objects per view (one
    asymmetric box, one z2, two axial), random metrics; object 3 fails its reconstruction in one view per
    scene, object 2 is truncated in another."""
    import pandas as pd

    from rotenv.agents.benchmark_protocol import RESERVED_SEEDS

    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_scenes):
        for k, (axis, view, ang) in enumerate(BENCH_VIEWS):
            for o, sym in enumerate(("none", "z2", "axial_z", "axial_z")):
                err = ""
                if o == 3 and k == 1:
                    err = "reconstruction failed: too few points"
                if o == 2 and k == 2:
                    err = "not visible in the rotated view (truncated)"
                valid = err == ""
                m = {c: (scale * rng.gamma(2.0, 1.0 + abs(ang) / 10) if valid else np.nan)
                     for c in ("icp_c_deg", "gar_icp_c_deg", "trans_drift", "gar_trans_drift", "scale_drift",
                               "gar_scale_drift", "tilt_err_deg", "gar_tilt_err_deg", "rot_can_deg", "rot_err_deg",
                               "gar_rot_err_deg")}
                m.update({c: rng.uniform(0, 60) if valid else np.nan
                          for c in ("mssd_mm", "gar_mssd_mm", "mspd_px", "gar_mspd_px")}, diameter_mm=100.0)
                rows.append(dict(scene="tabletop", episode=s, seed=RESERVED_SEEDS.start + s, axis=axis, view=view,
                                 angle_deg=ang, object=f"o{o}", symmetry=sym, valid=valid, error=err, step_ms=100.0 + k,
                                 pen_rate_delta=0.01 * k, gar_pen_rate_delta=0.005 * k, **m))
    return pd.DataFrame(rows)


def benchmark_card(df, label="a", protocol=None) -> dict:
    """A complete score card (schema rotenv-card/1) of the records ``df`` on ``protocol`` (default: quick)."""
    from rotenv.agents.benchmark_card import CARD_SCHEMA, card_figures
    from rotenv.agents.benchmark_protocol import RESERVED_SEEDS, BenchProtocol

    p = protocol or BenchProtocol.make(quick=True)
    return {"schema": CARD_SCHEMA, "label": label,
            "protocol": {"name": p.name, "fingerprint": p.fingerprint(), **p.to_dict(), "views_per_scene": 39},
            "pipeline": {"reconstructor": "oracle", "depth": "gt", "gar": True},
            **card_figures(df, 640.0),
            "worst_case": {"metric": "icp_c_deg", "roll_deg": 30.0, "pitch_deg": -20.0, "yaw_deg": 20.0, "value": 3.0,
                           "n_valid": 4, "budget": 16, "seed": 0, "episode_seed": RESERVED_SEEDS.start},
            "provenance": {"rotenv_version": "0.1.0", "components": {}, "weights": {}, "served": {},
                           "machine": {}, "date_utc": "2026-01-01T00:00:00Z"}}
