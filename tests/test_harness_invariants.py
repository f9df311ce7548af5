"""The harness measures what it should: zero drift for the oracle, alpha*theta for prior_bias, GAR helps."""
import numpy as np
import pytest

from helpers import axis_action, make_env

SWEEP = [("roll", a) for a in (-30, -20, -10, 10, 20, 30)] + \
        [(ax, a) for ax in ("pitch", "yaw") for a in (-20, -10, 10, 20)]


def _sweep(env, seeds, sweep=SWEEP):
    rows = []
    for seed in seeds:
        _, info0 = env.reset(seed=seed)
        for axis, angle in sweep:
            _, r, _, _, info = env.step(axis_action(axis, angle))
            for i in np.flatnonzero(info["valid"]):
                rows.append(dict(seed=seed, axis=axis, angle=angle, sym=info["object_symmetry"][i],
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


def test_oracle_has_zero_drift(oracle_rows):
    assert len(oracle_rows) > 40
    for axis in ("roll", "pitch", "yaw"):
        r = [x for x in oracle_rows if x["axis"] == axis]
        assert len(r) > 5, axis
        assert np.median([x["icp_c_deg"] for x in r]) < 0.2
        assert np.median([x["trans_drift"] for x in r]) < 0.002
        assert np.max([x["rot_err_deg"] for x in r]) < 1e-3
        assert np.max([x["scale_drift"] for x in r]) < 1e-9


def test_settled_ground_truth_scene_has_no_penetration(oracle_rows):
    vals = [x["pen_rate_ref"] for x in oracle_rows if np.isfinite(x["pen_rate_ref"])]
    assert vals and max(vals) == 0.0


@pytest.fixture(scope="module")
def bias_rows():
    env = make_env(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=True)
    rows = _sweep(env, seeds=(0, 1))
    env.close()
    return rows


def test_prior_bias_rotation_error_is_alpha_theta(bias_rows):
    assert len(bias_rows) > 40
    for x in bias_rows:
        assert x["rot_err_deg"] == pytest.approx(0.5 * abs(x["angle"]), abs=0.5)


def test_prior_bias_icp_c_agrees_for_asymmetric_objects(bias_rows):
    asym = [x for x in bias_rows if x["sym"] == "none"]
    assert len(asym) > 10
    err = np.array([x["icp_c_deg"] - 0.5 * abs(x["angle"]) for x in asym])
    assert np.abs(err).max() < 0.05, err  # every asymmetric object, not just the median (measured ~1e-12)
    # symmetric objects hide the part of the rotation about their axis: ICP-C can only be lower
    sym = [x for x in bias_rows if x["sym"] != "none"]
    assert all(x["icp_c_deg"] <= 0.5 * abs(x["angle"]) + 0.5 for x in sym)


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
    assert rows and max(x["rot_err_deg"] for x in rows) < 1e-3
