"""The reference reconstructors ``oracle`` and ``prior_bias`` (rotenv.recon.reference): directly on a view's
truth, and over a sweep in the env, where the measured values must be their construction.

Every valid object of every view is checked (the max, not a median, so one broken object fails). Expected
values are exact: for prior_bias ``alpha * |theta|`` (its construction) for ``rot_err_deg`` and for ICP-C of
objects without an axis of revolution, and for solids of revolution (``object_symmetry == "axial_z"``) the
tilt of the axis computed from the layouts (docs/metrics.md, "ICP-C"); alpha 0 is the oracle."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from helpers import make_env, sweep_rows
from rotenv.observation import ObjectTruth, Privileged
from rotenv.recon.reference import Oracle, PriorBias


def _rot(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()


#: canonical box of unequal extents (no symmetry of revolution), inside [-0.5, 0.5]^3
_BOX = trimesh.creation.box(extents=(1.0, 0.6, 0.3))

R0 = _rot((0.3, -1.0, 0.4), 35.0)

R_A = _rot((1.0, 2.0, -0.5), 12.0)        # reference -> current camera rotation (12 deg)


def _truth(R, t=(0.0, 0.1, 0.9), s=0.07):
    return Privileged(truth=(ObjectTruth("box", "box", "none", _BOX, s, R, np.asarray(t, float)),),
                      R_cur_ref=R_A, t_cur_ref=np.zeros(3), gravity_cam=np.array([0.0, 0.0, 1.0]))


def test_oracle_returns_the_truth_as_copies():
    priv = _truth(R_A @ R0)
    r = Oracle().reconstruct(None, 0, privileged=priv)
    np.testing.assert_array_equal(r.R, priv.truth[0].R_cam_obj)
    np.testing.assert_array_equal(r.t, priv.truth[0].t_cam_obj)
    assert r.s == 0.07 and r.canonical_mesh is _BOX
    r.R[0, 0] = 99.0  # the reconstruction does not alias the simulator's truth
    assert priv.truth[0].R_cam_obj[0, 0] != 99.0


@pytest.mark.parametrize("alpha", [0.0, 0.25, 0.5, 1.0])
def test_prior_bias_lags_alpha_of_the_camera_rotation(alpha):
    """R_pred(a) = Exp(-alpha Log R_a) R_gt(a), checked with scipy's rotation vectors: the prediction lags the
    truth by alpha * 12 deg about R_a's own axis, and after undoing R_a the error against the reference truth
    is the same angle."""
    priv = _truth(R_A @ R0)
    r = PriorBias(alpha=alpha).reconstruct(None, 0, privileged=priv)
    lag = Rotation.from_matrix(r.R @ priv.truth[0].R_cam_obj.T).as_rotvec()
    np.testing.assert_allclose(lag, -alpha * Rotation.from_matrix(R_A).as_rotvec(), atol=1e-12)
    err = Rotation.from_matrix(R0.T @ (R_A.T @ r.R)).magnitude()
    assert np.degrees(err) == pytest.approx(alpha * 12.0, abs=1e-9)


ALPHA = 0.5
#: Tolerances a few times (to about 10x for the ICP's float rounding) the errors measured over the sweep below
#: (seeds 0, 1; 111 oracle and 111 prior_bias object views): rot_err_deg <= 5.9e-14 deg (matrix algebra), ICP-C
#: <= 7.8e-14 deg (exact ICP on the same paired samples; the symmetry tests measured up to 1.3e-12),
#: trans_drift <= 5.3e-15. A 3 % error in alpha (0.485) is 0.15-0.45 deg here.
ROT_TOL_DEG = 1e-12
ICP_TOL_DEG = 1e-10
TRANS_TOL = 1e-13


def _R_cur_ref(axis: str, angle_deg: float) -> np.ndarray:
    """The study's ``R_a = Rot(a)^T``, from scipy (docs/conventions.md: ``Rot = from_euler("ZXY", ...)``)."""
    a = np.zeros(3)
    a[("roll", "pitch", "yaw").index(axis)] = angle_deg
    return Rotation.from_euler("ZXY", a, degrees=True).as_matrix().T


def _axis_tilt_deg(row) -> float:
    """Tilt of a solid of revolution's canonical +Z between the views: ``E = R_0^T R_a^T R_pred(a)`` is the
    rotated view's error in the canonical frame (the same mesh in both views); turns about Z do not count."""
    E = row["R0"].T @ _R_cur_ref(row["axis"], row["angle"]).T @ row["Ra"]
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross([0.0, 0.0, 1.0], E[:, 2])), E[2, 2])))


@pytest.fixture(scope="module")
def bias_rows():
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": ALPHA}, gar=True)
    rows = sweep_rows(env, seeds=(0, 1))
    env.close()
    return rows


@pytest.mark.slow
def test_prior_bias_rotation_error_is_alpha_theta(bias_rows):
    assert len(bias_rows) > 40
    err = np.array([x["rot_err_deg"] - ALPHA * abs(x["angle"]) for x in bias_rows])
    assert np.abs(err).max() < ROT_TOL_DEG, err
    # its translation and scale are the truth's
    assert max(x["trans_drift"] for x in bias_rows) < TRANS_TOL
    assert all(x["scale_drift"] == 0.0 for x in bias_rows)


@pytest.mark.slow
def test_prior_bias_icp_c_is_alpha_theta_or_the_tilt_of_the_axis_of_revolution(bias_rows):
    plain = [x for x in bias_rows if x["sym"] != "axial_z"]  # no axis of revolution (boxes' half turns count)
    axial = [x for x in bias_rows if x["sym"] == "axial_z"]
    assert len(plain) > 10 and len(axial) > 10
    err = np.array([x["icp_c_deg"] - ALPHA * abs(x["angle"]) for x in plain])
    assert np.abs(err).max() < ICP_TOL_DEG, err  # every object, not just the median
    tilt = np.array([_axis_tilt_deg(x) for x in axial])
    assert tilt.max() > 2.0  # the layouts really tilt the axes (measured 2.5-10 deg)
    err = np.array([x["icp_c_deg"] for x in axial]) - tilt
    assert np.abs(err).max() < ICP_TOL_DEG, err


def test_prior_bias_alpha_zero_is_the_oracle():
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.0}, gar=False, num_objects=4)
    rows = sweep_rows(env, seeds=(7,), sweep=[("roll", 25), ("pitch", -20)])
    env.close()
    assert rows and max(x["rot_err_deg"] for x in rows) < ROT_TOL_DEG
    assert max(x["icp_c_deg"] for x in rows) < ICP_TOL_DEG
