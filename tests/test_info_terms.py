"""Info terms asserted against independent computations or analytic cases (docs/env.md, docs/metrics.md):
``tilt_err_deg`` / ``gar_tilt_err_deg`` from the layouts and the simulator's truth, the PenRate family on a
scene where a registered reconstructor pushes objects into each other, and the ``mde_*`` / ``lay_*``
propagation channels on known relative transforms (a registered depth source that scales and turns the
rotated view's point map, a registered reconstructor that follows ``1 - alpha`` of the camera rotation and
adds a known translation and scale)."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from rotenv.evaluation.pair import SC_NIOD_ALIGN_POINTS
from rotenv.metrics.mde import sc_niod
from rotenv.metrics.physics import DEFAULT_PEN_THRESHOLD, pairwise_penetration
from rotenv.metrics.pointcloud import sample_surface
from rotenv.observation import Observation, PointMap
from rotenv.pipeline.pipeline import PipelineConfig
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed
from rotenv.recon.geometric import Geometric
from rotenv.registry import DEPTH_SOURCES, RECONSTRUCTORS
from helpers import axis_action, make_env

#: tilt_err from the layouts and the truth: the env and this file compute the same atan2 on the same
#: vectors (measured difference <= 1.8e-15 deg; 1.2e-14 deg for prior_bias's analytic value)
TILT_TOL_DEG = 1e-13


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v)))


def _rotvec(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def _exp(w: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(w).as_matrix()


def _R_cur_ref(truth_ref, truth_cur) -> np.ndarray:
    """The camera motion x_cur = R_a x_ref from the simulator's truth of one (static) object in both views."""
    return truth_cur[0].R_cam_obj @ truth_ref[0].R_cam_obj.T


# -- plugins ----------------------------------------------------------------------------------------------

def _is_reference(privileged) -> bool:
    return bool(np.array_equal(privileged.R_cur_ref, np.eye(3)))


class PushInto:
    """The simulator's meshes and poses (as ``oracle``), except that the objects of ``ref_pushed`` (in the
    reference view) and of ``cur_pushed`` (in every other view) are shrunk to half the smallest extent of
    ``target`` and moved onto its centre, inside it: a known set of penetrating pairs in each view (each
    pushed object with the target, and the pushed objects with each other), touching no other object."""

    name = "push_into"
    uses_privileged = True

    def __init__(self, target: int = 0, ref_pushed=(1,), cur_pushed=(1, 2)) -> None:
        self.target, self.ref_pushed, self.cur_pushed = int(target), tuple(ref_pushed), tuple(cur_pushed)

    def reconstruct(self, observation, i, privileged):
        o = privileged.truth[i]
        if i not in (self.ref_pushed if _is_reference(privileged) else self.cur_pushed):
            return ObjectRecon(o.canonical_mesh, o.R_cam_obj.copy(), o.t_cam_obj.copy(), float(o.scale_m))
        tgt = privileged.truth[self.target]
        s = 0.5 * float(np.min(tgt.canonical_mesh.extents)) * float(tgt.scale_m)
        return ObjectRecon(o.canonical_mesh, o.R_cam_obj.copy(), tgt.t_cam_obj.copy(), s)


class ShiftedPriorBias:
    """``prior_bias`` (the rotation follows ``1 - alpha`` of the camera rotation) that also moves every object
    by ``delta_ref_m`` (reference camera frame, metres) and scales it by ``1 + scale_bias`` in every view but
    the reference one: the layout side's relative similarity is known exactly,
    ``(Exp(-alpha log R_a), delta, 1 + scale_bias)`` about the reference object's centre."""

    name = "shifted_prior_bias"
    uses_privileged = True

    def __init__(self, alpha: float = 0.5, delta_ref_m=(0.004, -0.006, 0.01), scale_bias: float = 0.03) -> None:
        self.alpha, self.delta, self.scale_bias = float(alpha), np.asarray(delta_ref_m, float), float(scale_bias)

    def reconstruct(self, observation, i, privileged):
        o = privileged.truth[i]
        Ra = privileged.R_cur_ref
        R = _exp(-self.alpha * _rotvec(Ra)) @ o.R_cam_obj
        if _is_reference(privileged):
            return ObjectRecon(o.canonical_mesh, R, o.t_cam_obj.copy(), float(o.scale_m))
        return ObjectRecon(o.canonical_mesh, R, o.t_cam_obj + Ra @ self.delta,
                           float(o.scale_m) * (1.0 + self.scale_bias))


class ScaledTurnedDepth:
    """The true depth back-projected; in every view but the reference one the point map is then moved by the
    similarity ``x -> k Q x`` of the *reference* camera frame (about the camera centre): the MDE side's
    relative similarity is ``(Q, 0, k)``."""

    name = "scaled_turned"
    uses_privileged = True

    def __init__(self, k: float = 1.15, turn_deg: float = 8.0, axis=(0.3, 1.0, 0.2)) -> None:
        u = np.asarray(axis, float) / np.linalg.norm(axis)
        self.k, self.Q = float(k), _exp(np.radians(turn_deg) * u)
        self.last: PointMap | None = None  # the last point map returned (the test reads it)

    def __call__(self, observation, rng, privileged):
        pm = PointMap.from_depth(privileged.depth_gt_m, observation.K)
        if not _is_reference(privileged):
            Ra = privileged.R_cur_ref
            M = self.k * Ra @ self.Q @ Ra.T  # in the current frame: R_a (k Q) R_a^T
            pts = (pm.points_cam.reshape(-1, 3).astype(np.float64) @ M.T).astype(np.float32)
            pm = PointMap(pts.reshape(pm.points_cam.shape), pm.valid, pm.K_used)
        self.last = pm
        return pm


@pytest.fixture(scope="module", autouse=True)
def plugins():
    RECONSTRUCTORS.register("push_into", PushInto)
    RECONSTRUCTORS.register("shifted_prior_bias", ShiftedPriorBias)
    DEPTH_SOURCES.register("scaled_turned", ScaledTurnedDepth)
    yield
    RECONSTRUCTORS.unregister("push_into")
    RECONSTRUCTORS.unregister("shifted_prior_bias")
    DEPTH_SOURCES.unregister("scaled_turned")


VIEWS = [("roll", 20.0), ("pitch", 12.0), ("yaw", -12.0)]


# -- tilt_err_deg, gar_tilt_err_deg -----------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1])
def test_tilt_err_from_layouts_and_truth(seed):
    """``geometric`` (its up axis is a fixed image direction, so its tilt error grows with the camera
    rotation) with GAR: for every valid object, tilt_err_deg is the angle between the layout's and the
    truth's upright axes (R e_z) in the current view, gar_tilt_err_deg the same for GAR's rotation."""
    env = make_env()
    try:
        env.reset(seed=seed)
        checked, gar_differs = 0, False
        for axis, deg in VIEWS:
            _, _, _, _, info = env.step(axis_action(axis, deg))
            truth = env.last_truth
            for i in range(len(info["valid"])):
                if not info["valid"][i]:
                    assert np.isnan(info["tilt_err_deg"][i]) and np.isnan(info["gar_tilt_err_deg"][i])
                    continue
                up_true = truth[i].R_cam_obj[:, 2]
                want = _angle_deg(info["layout_R"][i][:, 2], up_true)
                want_gar = _angle_deg(info["gar_R"][i][:, 2], up_true)
                assert abs(info["tilt_err_deg"][i] - want) < TILT_TOL_DEG, (axis, i)
                assert abs(info["gar_tilt_err_deg"][i] - want_gar) < TILT_TOL_DEG, (axis, i)
                gar_differs |= abs(want - want_gar) > 1.0
                checked += 1
        assert checked >= 8 and gar_differs  # GAR's value is not the layout's: the two are told apart
    finally:
        env.close()


def test_tilt_err_of_prior_bias_is_analytic():
    """``prior_bias`` predicts ``R = B R_true`` with ``B = Exp(-alpha log R_a)``: its tilt error is the angle
    between ``B u`` and ``u`` for the true upright axis ``u``, from the truth and the camera motion alone."""
    alpha = 0.5
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": alpha}, gar=False)
    try:
        env.reset(seed=2)
        truth_ref = env.last_truth
        checked = 0
        for axis, deg in VIEWS + [("roll", -30.0)]:
            _, _, _, _, info = env.step(axis_action(axis, deg))
            truth = env.last_truth
            B = _exp(-alpha * _rotvec(_R_cur_ref(truth_ref, truth)))
            for i in np.flatnonzero(info["valid"]):
                u = truth[i].R_cam_obj[:, 2]
                assert abs(info["tilt_err_deg"][i] - _angle_deg(B @ u, u)) < 1e-12, (axis, i)
                checked += 1
            assert np.isnan(info["gar_tilt_err_deg"]).all()  # gar=False
        assert checked >= 8
    finally:
        env.close()


# -- PenRate family ---------------------------------------------------------------------------------------

def _placed(mesh: trimesh.Trimesh, R, t, s) -> trimesh.Trimesh:
    T = np.eye(4)
    T[:3, :3] = s * np.asarray(R)
    T[:3, 3] = t
    return mesh.copy().apply_transform(T)


def _pen_rate_independent(meshes, info, idx, rot_key="layout_R") -> tuple[float, int]:
    """(PenRate, penetrating pairs) over the objects ``idx``, from the canonical meshes placed by the info's
    layouts (``rot_key``: ``layout_R`` or ``gar_R``), with the exact pairwise depths of
    ``pairwise_penetration`` (no FCL pre-filter, unlike the env's ``pen_rate``)."""
    placed = [_placed(meshes[i], info[rot_key][i], info["layout_t"][i], info["layout_s"][i]) for i in idx]
    phi = pairwise_penetration(placed)
    iu = np.triu_indices(len(idx), 1)
    hits = int((phi[iu] > DEFAULT_PEN_THRESHOLD).sum())
    return hits / len(iu[0]), hits


def test_pen_rate_detects_objects_pushed_into_each_other():
    """Reference view: object 1 pushed inside object 0 (1 penetrating pair); rotated views: objects 1 and 2
    (pairs 0-1, 0-2, 1-2). With P pairs of valid objects: pen_rate = 3 / P, pen_rate_ref = 1 / P,
    pen_rate_delta = 2 / P, the same with GAR (which keeps t and s), each also equal to the exact pairwise
    depths of the info's layouts."""
    env = make_env(reconstructor="push_into")
    try:
        _, info0 = env.reset(seed=0)
        meshes = [o.canonical_mesh for o in env.last_truth]
        for axis, deg in [("roll", 20.0), ("roll", -10.0), ("yaw", 6.0)]:
            _, _, _, _, info = env.step(axis_action(axis, deg))
            idx = np.flatnonzero(info["valid"])
            assert {0, 1, 2} <= set(idx), (axis, info["errors"])  # this scene keeps them valid
            P = len(idx) * (len(idx) - 1) / 2
            want = {"pen_rate": 3 / P, "pen_rate_ref": 1 / P, "pen_rate_delta": 2 / P}
            for k, v in want.items():
                assert info[k] == pytest.approx(v, abs=1e-15), (axis, k)
                assert info["gar_" + k] == pytest.approx(v, abs=1e-15), (axis, k)
            for key, view in (("pen_rate", info), ("pen_rate_ref", info0)):
                for pre, rot in (("", "layout_R"), ("gar_", "gar_R")):
                    rate, _ = _pen_rate_independent(meshes, view, idx, rot)
                    assert info[pre + key] == rate, (axis, pre + key)
    finally:
        env.close()


def _boxes(obs: dict, n: int) -> list:
    """``geometric``'s canonical boxes, rebuilt from an observation with ground-truth depth."""
    K = obs["intrinsics"].astype(np.float64)
    o = Observation(obs["rgb"], obs["segmentation"], K, n).with_point_map(PointMap.from_depth(obs["depth"], K))
    out = []
    for i in range(n):
        try:
            out.append(Geometric().reconstruct(o, i).canonical_mesh)
        except ReconstructionFailed:
            out.append(None)
    return out


def test_pen_rate_of_geometric_boxes_matches_exact_pairwise_depths():
    """``geometric``'s boxes on a scene where they penetrate (seed 1; measured: pen_rate 1/6 after roll 20
    and 1/3 after yaw -15, 0 in the reference view and 0 for GAR in all): each of the six terms equals the
    exact pairwise depths of the info's layouts (layout_R or gar_R) over the pair-valid objects, and the
    layout and GAR terms differ (so a mix-up of the two rotations is seen)."""
    env = make_env()
    try:
        obs0, info0 = env.reset(seed=1)
        n = len(env.source.scene.objects)
        ref_boxes = _boxes(obs0, n)
        seen = []
        for axis, deg in [("roll", 20.0), ("yaw", -15.0)]:
            obs, _, _, _, info = env.step(axis_action(axis, deg))
            idx = np.flatnonzero(info["valid"])
            boxes = _boxes(obs, n)
            for pre, rot in (("", "layout_R"), ("gar_", "gar_R")):
                cur, _ = _pen_rate_independent(boxes, info, idx, rot)
                ref, _ = _pen_rate_independent(ref_boxes, info0, idx, rot)
                assert info[pre + "pen_rate"] == cur, (axis, pre)
                assert info[pre + "pen_rate_ref"] == ref, (axis, pre)
                assert info[pre + "pen_rate_delta"] == pytest.approx(cur - ref, abs=1e-15), (axis, pre)
            seen.append((info["pen_rate"], info["pen_rate_ref"], info["gar_pen_rate"], info["gar_pen_rate_ref"]))
        assert any(a != c or b != d for a, b, c, d in seen), seen
        assert any(v > 0 for row in seen for v in row), seen
    finally:
        env.close()


# -- mde_* / lay_* propagation channels -------------------------------------------------------------------

def _channels(R, d, s, L) -> dict:
    """Eq. 8's channels of a relative similarity with rotation R, displacement d of the reference point
    (metres) and scale s (docs/metrics.md), computed here from scipy's rotation vector."""
    w = np.degrees(_rotvec(R))
    return {"t_y": d[1] / L, "t_z": d[2] / L, "r_yaw": w[1], "dr_norm": float(np.linalg.norm(w)),
            "dt_norm": float(np.linalg.norm(d)) / L, "s_minus_1": s - 1.0}


#: layout side: exact up to rounding (measured <= 2.4e-14 in every channel, deg or unitless)
LAY_TOL = 1e-12
#: MDE side from SC-nIoD's own fit, recomputed here from the clouds: the same arithmetic (measured <= 8.4e-14)
MDE_WIRING_TOL = 1e-12
#: MDE side against the known similarity (Q 8 deg, k 1.15): SC-nIoD's similarity ICP between two pixel
#: samplings of one surface (320x240, ground-truth depth, seed 0, 16 pairs) recovers it only to a measured
#: t_y 0.0047, t_z 0.0124, r_yaw 1.87 deg, dr_norm 2.66 deg, dt_norm 0.0124, s_minus_1 0.058; the limits are
#: about twice that, still well below what an inverted or sign-flipped similarity gives (s - 1 = -0.13
#: instead of 0.15, r_yaw -7.5 instead of 7.5 deg)
MDE_TOL = {"t_y": 0.01, "t_z": 0.025, "r_yaw": 4.0, "dr_norm": 5.5, "dt_norm": 0.025, "s_minus_1": 0.12}


def _object_points(pm: PointMap, seg: np.ndarray, i: int) -> np.ndarray:
    """Object i's point-map points (M, 3) in row-major pixel order, as the pipeline takes them."""
    return pm.points_cam[(seg == i + 1) & pm.valid].astype(np.float64)


def test_propagation_channels_on_known_relative_transforms():
    """Rotated views whose point map is moved by ``x -> k Q x`` (reference frame) and whose layouts follow
    ``1 - alpha`` of the camera rotation plus a known shift ``delta`` and scale ``1 + sigma``:

    * ``lay_*`` equal the channels of ``(Exp(-alpha log R_a), d = delta, 1 + sigma)``, ``L`` the reference
      cloud's bounding-box diagonal, and the same computed here from the info's layouts (docs/metrics.md);
    * ``mde_*`` equal the channels computed here from SC-nIoD's alignment ``A`` of the two views' object
      clouds (inverted, about the reference centroid, over the reference cloud's diagonal), and are near
      those of the known ``(Q, d = k Q c - c, k)`` within SC-nIoD's fitting error."""
    alpha, delta, sigma = 0.5, np.array([0.004, -0.006, 0.01]), 0.03
    k, turn, axis_u = 1.15, 8.0, (0.3, 1.0, 0.2)
    env = make_env(reconstructor="shifted_prior_bias",
                   reconstructor_kwargs={"alpha": alpha, "delta_ref_m": delta.tolist(), "scale_bias": sigma},
                   depth="scaled_turned", depth_kwargs={"k": k, "turn_deg": turn, "axis": list(axis_u)}, gar=False)
    source = env.pipeline.depth_source
    Q = source.Q
    n_canon = PipelineConfig().n_canonical_points
    try:
        obs0, info0 = env.reset(seed=0)
        pm0, seg0 = source.last, obs0["segmentation"]
        truth_ref = env.last_truth
        checked = 0
        for axis, deg in VIEWS:
            obs, _, _, _, info = env.step(axis_action(axis, deg))
            Ra = _R_cur_ref(truth_ref, env.last_truth)
            for i in np.flatnonzero(info["valid"]):
                # layout side: analytic, and from the info's layouts
                X0 = (info0["layout_s"][i] * sample_surface(truth_ref[i].canonical_mesh, n_canon, seed=i)
                      @ info0["layout_R"][i].T + info0["layout_t"][i])
                L = float(np.linalg.norm(X0.max(axis=0) - X0.min(axis=0)))
                analytic = _channels(_exp(-alpha * _rotvec(Ra)), delta, 1.0 + sigma, L)
                R1, t1 = Ra.T @ info["layout_R"][i], Ra.T @ info["layout_t"][i]
                s = info["layout_s"][i] / info0["layout_s"][i]
                from_layouts = _channels(R1 @ info0["layout_R"][i].T, t1 - info0["layout_t"][i], s, L)
                # MDE side: the two views' object clouds, the rotated one carried into the reference frame
                P0 = _object_points(pm0, seg0, i)
                Pa0 = _object_points(source.last, obs["segmentation"], i) @ Ra  # R_a^T x, row form
                c = P0.mean(axis=0)
                L_p = float(np.linalg.norm(P0.max(axis=0) - P0.min(axis=0)))
                _, A = sc_niod(P0, Pa0, align_points=SC_NIOD_ALIGN_POINTS)
                R_inv, s_inv = A.R.T, 1.0 / A.s
                t_inv = -(A.R.T @ A.t) / A.s
                wiring = _channels(R_inv, s_inv * R_inv @ c + t_inv - c, s_inv, L_p)
                known = _channels(Q, k * Q @ c - c, k, L_p)
                for ch in MDE_TOL:
                    got = info[f"lay_{ch}"][i]
                    assert abs(got - analytic[ch]) < LAY_TOL, (axis, i, ch, got, analytic[ch])
                    assert abs(got - from_layouts[ch]) < LAY_TOL, (axis, i, ch, got, from_layouts[ch])
                    got = info[f"mde_{ch}"][i]
                    assert abs(got - wiring[ch]) < MDE_WIRING_TOL, (axis, i, ch, got, wiring[ch])
                    assert abs(got - known[ch]) < MDE_TOL[ch], (axis, i, ch, got, known[ch])
                checked += 1
        assert checked >= 10
    finally:
        env.close()
