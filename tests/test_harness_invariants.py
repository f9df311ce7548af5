"""The harness measures what it should: zero drift for the oracle, alpha*theta for prior_bias, GAR helps.

Every valid object of every view is checked (the max, not a median, so one broken object fails). Expected
values are exact: 0 for the oracle; for prior_bias ``alpha * |theta|`` (its construction) for ``rot_err_deg``
and for ICP-C of objects without an axis of revolution, and for solids of revolution (``object_symmetry ==
"axial_z"``) the tilt of the axis computed from the layouts (docs/metrics.md, "ICP-C").
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helpers import axis_action, make_env

ALPHA = 0.5
#: Tolerances a few times (to about 10x for the ICP's float rounding) the errors measured over the sweep below
#: (seeds 0, 1; 111 oracle and 111 prior_bias object views): rot_err_deg <= 5.9e-14 deg (matrix algebra), ICP-C
#: <= 7.8e-14 deg (exact ICP on the same paired samples; the symmetry tests measured up to 1.3e-12),
#: trans_drift <= 5.3e-15. A 3 % error in alpha (0.485) is 0.15-0.45 deg here.
ROT_TOL_DEG = 1e-12
ICP_TOL_DEG = 1e-10
TRANS_TOL = 1e-13

SWEEP = [("roll", a) for a in (-30, -20, -10, 10, 20, 30)] + \
        [(ax, a) for ax in ("pitch", "yaw") for a in (-20, -10, 10, 20)]


def _sweep(env, seeds, sweep=SWEEP):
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


@pytest.fixture(scope="module")
def oracle_rows():
    env = make_env(reconstructor="oracle", gar=False)
    rows = _sweep(env, seeds=(0, 1))
    env.close()
    return rows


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


@pytest.fixture(scope="module")
def bias_rows():
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": ALPHA}, gar=True)
    rows = _sweep(env, seeds=(0, 1))
    env.close()
    return rows


def test_prior_bias_rotation_error_is_alpha_theta(bias_rows):
    assert len(bias_rows) > 40
    err = np.array([x["rot_err_deg"] - ALPHA * abs(x["angle"]) for x in bias_rows])
    assert np.abs(err).max() < ROT_TOL_DEG, err
    # its translation and scale are the truth's
    assert max(x["trans_drift"] for x in bias_rows) < TRANS_TOL
    assert all(x["scale_drift"] == 0.0 for x in bias_rows)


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


def test_gar_lowers_prior_bias_tilt_and_does_not_hurt_on_average(bias_rows):
    pitch = [x for x in bias_rows if x["axis"] == "pitch"]
    before = np.mean([x["icp_c_deg"] for x in pitch])
    after = np.mean([x["gar_icp_c_deg"] for x in pitch])
    assert after < 0.8 * before, (before, after)
    for axis in ("roll", "yaw"):
        r = [x for x in bias_rows if x["axis"] == axis]
        assert np.mean([x["gar_icp_c_deg"] for x in r]) <= np.mean([x["icp_c_deg"] for x in r]) + 0.5, axis


def test_prior_bias_alpha_zero_is_the_oracle():
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.0}, gar=False, num_objects=4)
    rows = _sweep(env, seeds=(7,), sweep=[("roll", 25), ("pitch", -20)])
    env.close()
    assert rows and max(x["rot_err_deg"] for x in rows) < ROT_TOL_DEG
    assert max(x["icp_c_deg"] for x in rows) < ICP_TOL_DEG
