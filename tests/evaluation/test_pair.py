"""rotenv.evaluation.pair: the metrics of a (reference, rotated) view pair, against analytic cases and
independent computations (docs/env.md, docs/metrics.md).

* ``compare_views`` on hand-built layouts: zero drift for layouts that follow the camera, the camera's
  rotation for a layout stuck to the image, the accuracy and GAR channels, NaN for invalid and padded
  slots, ``pen_rate_delta`` = current - reference; ``scene_depth_errors`` on an analytic plane.
* In the env: the oracle has zero drift over a sweep (every valid object, the max, not a median) and the
  settled ground-truth scene no penetration; ``prior_bias`` with GAR does not count turns about a solid of
  revolution's axis; ``tilt_err_deg`` / ``gar_tilt_err_deg`` from the layouts and the simulator's truth;
  the PenRate family on a scene where a registered reconstructor pushes objects into each other and on
  ``geometric``'s boxes; the ``mde_*`` / ``lay_*`` propagation channels on known relative transforms (a
  registered depth source that scales and turns the rotated view's point map, a registered reconstructor
  that follows ``1 - alpha`` of the camera rotation and adds a known translation and scale).

Frames: OpenCV camera (x right, y down, z forward), metres; ``x_cur = R_a x_ref + t_a`` for the camera motion."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from helpers import BOX, BOX_SAMPLES, axis_action, box_result, make_env, sweep_rows, view_result
from rotenv.camera import R_rot_ref_from_action
from rotenv.errors import ReconstructionFailed
from rotenv.evaluation import pair as evaluation
from rotenv.evaluation.pair import SC_NIOD_ALIGN_POINTS
from rotenv.metrics.mde import sc_niod
from rotenv.metrics.physics import DEFAULT_PEN_THRESHOLD, pairwise_penetration
from rotenv.metrics.pointcloud import sample_surface
from rotenv.observation import ObjectTruth, Observation, PointMap
from rotenv.pipeline import pipeline
from rotenv.pipeline.pipeline import PipelineConfig
from rotenv.recon.base import ObjectRecon
from rotenv.recon.geometric import Geometric
from rotenv.registry import DEPTH_SOURCES, RECONSTRUCTORS


def _rot(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()


def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two vectors with atan2 (accurate near 0 and 180 deg)."""
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v)))


R0 = _rot((0.3, -1.0, 0.4), 35.0)
T0 = (np.array([0.12, 0.0, 1.0]), np.array([-0.12, 0.05, 1.1]))
S0 = (0.10, 0.08)
R_A = _rot((1.0, 2.0, -0.5), 12.0)        # reference -> current camera rotation (12 deg)
T_A = np.array([0.01, -0.02, 0.005])       # and a small camera translation (robot motion)


def _ref_view() -> pipeline.ViewResult:
    return view_result([box_result(R0, T0[k], S0[k]) for k in range(2)])


def test_compare_views_zero_for_layouts_that_follow_the_camera():
    """A reconstruction that moves exactly with the camera has zero drift in every channel."""
    cur = view_result([box_result(R_A @ R0, R_A @ T0[k] + T_A, S0[k], C=BOX_SAMPLES.copy()) for k in range(2)])
    m = evaluation.compare_views(_ref_view(), cur, np.array([True, True]), R_A, T_A, n_slots=2)
    assert m["valid"].tolist() == [True, True]
    # measured: rot_err 4e-15 deg, icp_c 3e-14 deg, trans_drift 8e-16, rot_can 2e-16 deg
    assert np.max(m["rot_err_deg"]) < 1e-12
    assert np.max(m["icp_c_deg"]) < 1e-10
    assert np.max(m["trans_drift"]) < 1e-13
    assert np.max(m["scale_drift"]) == 0.0
    assert np.max(m["rot_can_deg"]) < 1e-10  # equal canonical samples in distinct arrays: ICP from identity


def test_compare_views_stuck_layout_scores_the_camera_rotation():
    """A layout stuck to the image (R, t and s unchanged in camera coordinates while the camera turns by
    12 deg) scores 12 deg of rotation error and ICP-C, and a translation drift |t_0 - R_a^T (t_0 - t_a)| /
    L_diag, with L_diag computed here from the reference cloud."""
    cur = view_result([box_result(R0, T0[k], S0[k]) for k in range(2)])
    m = evaluation.compare_views(_ref_view(), cur, np.array([True, True]), R_A, T_A, n_slots=2)
    for k in range(2):
        assert m["rot_err_deg"][k] == pytest.approx(12.0, abs=1e-9)   # measured error 2e-15 deg
        assert m["icp_c_deg"][k] == pytest.approx(12.0, abs=1e-9)     # measured 2e-14 deg (paired samples)
        X0 = S0[k] * BOX_SAMPLES @ R0.T + T0[k]
        L = np.linalg.norm(X0.max(axis=0) - X0.min(axis=0))
        expect = np.linalg.norm(T0[k] - R_A.T @ (T0[k] - T_A)) / L
        assert m["trans_drift"][k] == pytest.approx(expect, rel=1e-12)
        assert m["scale_drift"][k] == 0.0
    grown = view_result([box_result(R_A @ R0, R_A @ T0[k] + T_A, S0[k] * 1.25) for k in range(2)])
    m = evaluation.compare_views(_ref_view(), grown, np.array([True, True]), R_A, T_A, n_slots=2)
    np.testing.assert_allclose(m["scale_drift"], [0.25, 0.25], atol=1e-12)
    np.testing.assert_allclose(m["rot_err_deg"], [0.0, 0.0], atol=1e-9)


def test_compare_views_accuracy_and_gar_channels():
    """tilt_err_deg is the angle between the predicted and the true upright axis R e_z in the current view;
    GAR's channels use gar_R (here: the true rotation, so 0 drift and 0 tilt)."""
    R_true = [R_A @ R0, R_A @ R0]
    tilt = _rot((1.0, 0.0, 0.0), 7.0)  # a 7 deg turn about an axis orthogonal to the object's upright axis
    R_pred = R_A @ R0 @ tilt
    ref = view_result([box_result(R0, T0[k], S0[k], gar_R=R0) for k in range(2)])
    cur = view_result([box_result(R_pred, R_A @ T0[k] + T_A, S0[k], gar_R=R_true[k]) for k in range(2)])
    truth = tuple(ObjectTruth("box", "box", "none", BOX, S0[k], R_true[k], R_A @ T0[k] + T_A) for k in range(2))
    m = evaluation.compare_views(ref, cur, np.array([True, True]), R_A, T_A, n_slots=2, truth_cur=truth)
    expect = _angle_deg(R_pred[:, 2], R_true[0][:, 2])
    assert expect == pytest.approx(7.0, abs=1e-9)
    np.testing.assert_allclose(m["tilt_err_deg"], [expect, expect], atol=1e-9)
    np.testing.assert_allclose(m["gar_tilt_err_deg"], [0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(m["rot_err_deg"], [7.0, 7.0], atol=1e-9)
    assert np.max(m["gar_rot_err_deg"]) < 1e-9 and np.max(m["gar_icp_c_deg"]) < 1e-6


def test_compare_views_invalid_and_padded_slots_are_nan():
    """An object the visibility filter rejected, one whose reconstruction failed and the padding slots get NaN
    (and valid False); PenRate needs two valid objects."""
    ref = view_result([box_result(R0, T0[0], S0[0]), box_result(R0, T0[1], S0[1]), box_result(R0, T0[1], S0[1])])
    cur = view_result([box_result(R_A @ R0, R_A @ T0[0], S0[0]), box_result(R_A @ R0, R_A @ T0[1], S0[1]),
                 pipeline.ObjectResult(None, error="boom")])
    m = evaluation.compare_views(ref, cur, np.array([True, False, True]), R_A, np.zeros(3), n_slots=5)
    assert m["valid"].tolist() == [True, False, False, False, False]
    for key in evaluation.PER_OBJECT_METRICS:
        assert np.isfinite(m[key][0]) and np.isnan(m[key][1:]).all(), key
    assert np.isnan(m["pen_rate"]) and np.isnan(m["pen_rate_delta"])


def test_compare_views_pen_rate_delta_is_current_minus_reference():
    """Two boxes apart in the reference view and interpenetrating in the current one: PenRate 1 now, 0 before,
    delta +1 (a penetration the rotation introduced); the GAR versions follow gar_R."""
    ref = view_result([box_result(np.eye(3), (0.0, 0.0, 1.0), 0.1, gar_R=np.eye(3)),
                 box_result(np.eye(3), (0.3, 0.0, 1.0), 0.1, gar_R=np.eye(3))])
    cur = view_result([box_result(np.eye(3), (0.0, 0.0, 1.0), 0.1, gar_R=np.eye(3)),
                 box_result(np.eye(3), (0.05, 0.0, 1.0), 0.1, gar_R=np.eye(3))])  # 50 % of 0.1 m overlap along x
    m = evaluation.compare_views(ref, cur, np.array([True, True]), np.eye(3), np.zeros(3), n_slots=2)
    assert (m["pen_rate"], m["pen_rate_ref"], m["pen_rate_delta"]) == (1.0, 0.0, 1.0)
    assert (m["gar_pen_rate"], m["gar_pen_rate_ref"], m["gar_pen_rate_delta"]) == (1.0, 0.0, 1.0)
    back = evaluation.compare_views(cur, ref, np.array([True, True]), np.eye(3), np.zeros(3), n_slots=2)
    assert back["pen_rate_delta"] == -1.0


def test_scene_depth_errors_analytic():
    """AbsRel of a depth 1 % too far is 0.01 when metric and 0 after median alignment; normals are unchanged
    by a global scale (0 deg)."""
    v, u = np.mgrid[0:48, 0:64]
    depth = (1.0 + 0.01 * u + 0.02 * v).astype(np.float32)  # a tilted plane
    K = np.array([[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]])
    far = (depth * np.float32(1.01)).astype(np.float32)
    rel, nerr = evaluation.scene_depth_errors(PointMap.from_depth(far, K), depth, K)
    assert rel == pytest.approx(0.01, abs=1e-6) and nerr < 1e-2
    rel, _ = evaluation.scene_depth_errors(PointMap.from_depth(far, K, is_metric=False), depth, K)
    assert rel < 1e-6


#: Tolerances a few times (to about 10x for the ICP's float rounding) the errors measured over the sweep below
#: (seeds 0, 1; 111 oracle and 111 prior_bias object views): rot_err_deg <= 5.9e-14 deg (matrix algebra), ICP-C
#: <= 7.8e-14 deg (exact ICP on the same paired samples; the symmetry tests measured up to 1.3e-12),
#: trans_drift <= 5.3e-15. A 3 % error in alpha (0.485) is 0.15-0.45 deg here.
ROT_TOL_DEG = 1e-12
ICP_TOL_DEG = 1e-10
TRANS_TOL = 1e-13


@pytest.fixture(scope="module")
def oracle_rows():
    env = make_env(reconstructor="oracle", gar=False)
    rows = sweep_rows(env, seeds=(0, 1))
    env.close()
    return rows


def test_oracle_has_zero_drift(oracle_rows):
    assert len(oracle_rows) > 40
    for axis in ("roll", "pitch", "yaw"):
        assert sum(x["axis"] == axis for x in oracle_rows) > 5, axis
    for key, tol in (("icp_c_deg", ICP_TOL_DEG), ("rot_err_deg", ROT_TOL_DEG), ("trans_drift", TRANS_TOL)):
        worst = max(oracle_rows, key=lambda x: abs(x[key]))
        assert abs(worst[key]) < tol, (key, worst["kind"], worst["axis"], worst["angle"], worst[key])
    assert all(x["scale_drift"] == 0.0 for x in oracle_rows)  # the same true scale in both views


def test_settled_ground_truth_scene_has_no_penetration(oracle_rows):
    vals = [x["pen_rate_ref"] for x in oracle_rows if np.isfinite(x["pen_rate_ref"])]
    assert vals and max(vals) == 0.0


#: a placement of the reference view's layout (canonical -> camera), 35 deg about a generic axis
R_LAYOUT = Rotation.from_rotvec(np.radians(35.0) * np.array([0.6, -0.3, 0.74]) / np.linalg.norm([0.6, -0.3, 0.74])).as_matrix()


def _env_tilt_deg(E) -> float:
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross([0.0, 0.0, 1.0], E[:, 2])), E[2, 2])))


def test_prior_bias_gar_icp_c_ignores_turns_about_the_axis_of_revolution():
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=True)
    _, info0 = env.reset(seed=0)
    _, _, _, _, info = env.step(axis_action("roll", -20.0))
    env.close()
    R_a = R_rot_ref_from_action(info["camera_rotation_rad"])
    turned = 0
    for i in np.flatnonzero(info["valid"]):
        for key, R_LAYOUT, Ra in (("icp_c_deg", info0["layout_R"][i], info["layout_R"][i]),
                            ("gar_icp_c_deg", info0["gar_R"][i], info["gar_R"][i])):
            E = R_LAYOUT.T @ R_a.T @ Ra  # the rotated view's error in the canonical frame (same mesh in both views)
            whole = float(np.degrees(Rotation.from_matrix(E).magnitude()))
            axial = info["object_symmetry"][i] == "axial_z"
            expected = _env_tilt_deg(E) if axial else whole
            assert info[key][i] == pytest.approx(expected, abs=1e-9), (info["object_kinds"][i], key)
            turned += int(axial and key == "gar_icp_c_deg" and whole - expected > 3.0)
    assert turned == 3  # the case this is about: GAR turned the can, cup and bottle by 3.6-9.5 deg about their axes


#: tilt_err from the layouts and the truth: the env and this file compute the same atan2 on the same
#: vectors (measured difference <= 1.8e-15 deg; 1.2e-14 deg for prior_bias's analytic value)
TILT_TOL_DEG = 1e-13


def _rotvec(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def _exp(w: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(w).as_matrix()


def _R_cur_ref(truth_ref, truth_cur) -> np.ndarray:
    """The camera motion x_cur = R_a x_ref from the simulator's truth of one (static) object in both views."""
    return truth_cur[0].R_cam_obj @ truth_ref[0].R_cam_obj.T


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
