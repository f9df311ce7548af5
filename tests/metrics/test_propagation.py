"""Error-propagation channels and correlations against hand-made and independent computations."""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from rotenv.errors import RotenvInputError
from rotenv.camera import R_rot_ref_from_action
from rotenv.metrics.layout import rot_err_deg, to_reference_frame, trans_drift
from rotenv.metrics.mde import Sim3
from rotenv.metrics.propagation import (
    CHANNELS,
    correlate,
    layout_relative,
    mde_relative,
    propagation_table,
    relative_channels,
    significance_stars,
)
from rotenv import so3


def _rot(axis: int, deg: float) -> np.ndarray:
    w = np.zeros(3)
    w[axis] = np.radians(deg)
    return so3.exp(w)


def test_channel_names() -> None:
    assert CHANNELS == ("t_y", "t_z", "r_yaw", "dr_norm", "dt_norm", "s_minus_1")


def test_relative_channels_hand_made() -> None:
    t = np.array([0.1, 0.2, -0.3])
    ch = relative_channels(_rot(1, 10.0), t, 1.1, L_diag=2.0)  # yaw = about the camera y axis
    assert set(ch) == set(CHANNELS)
    assert ch["r_yaw"] == pytest.approx(10.0)
    assert ch["dr_norm"] == pytest.approx(10.0)
    assert ch["t_y"] == pytest.approx(0.1)
    assert ch["t_z"] == pytest.approx(-0.15)
    assert ch["dt_norm"] == pytest.approx(np.linalg.norm(t) / 2.0)
    assert ch["s_minus_1"] == pytest.approx(0.1)
    # a pitch (about x) has no yaw component; a negative yaw is signed
    ch = relative_channels(_rot(0, 10.0), np.zeros(3), 0.9, L_diag=1.0)
    assert ch["r_yaw"] == pytest.approx(0.0, abs=1e-12)
    assert ch["dr_norm"] == pytest.approx(10.0)
    assert ch["s_minus_1"] == pytest.approx(-0.1)
    assert relative_channels(_rot(1, -7.0), np.zeros(3), 1.0, 1.0)["r_yaw"] == pytest.approx(-7.0)
    # a combined rotation: yaw is the y component of log R
    w = np.radians([3.0, -4.0, 12.0])
    ch = relative_channels(so3.exp(w), np.zeros(3), 1.0, 1.0)
    assert ch["r_yaw"] == pytest.approx(-4.0)
    assert ch["dr_norm"] == pytest.approx(np.degrees(np.linalg.norm(w)))


def test_relative_channels_about_a_centre() -> None:
    c = np.array([0.0, 0.0, 2.0])
    # a pure 20 % scaling about the camera centre moves the object centre 0.4 m away from the camera
    ch = relative_channels(np.eye(3), np.zeros(3), 1.2, L_diag=0.5, center=c)
    assert ch["t_z"] == pytest.approx(0.8)
    assert ch["t_y"] == pytest.approx(0.0)
    assert ch["dt_norm"] == pytest.approx(0.8)
    # a rotation about the object centre itself (t = c - R c) does not move it
    R = _rot(1, 15.0)
    ch = relative_channels(R, c - R @ c, 1.0, L_diag=0.5, center=c)
    assert ch["dt_norm"] == pytest.approx(0.0, abs=1e-12)
    assert relative_channels(R, c - R @ c, 1.0, L_diag=0.5)["dt_norm"] > 0.5  # raw t: a lever arm
    with pytest.raises(ValueError):
        relative_channels(np.eye(3), np.zeros(3), 1.0, L_diag=0.0)


def test_layout_relative_maps_reference_onto_rotated_points() -> None:
    rng = np.random.default_rng(0)
    C = rng.uniform(-0.5, 0.5, size=(50, 3))
    R0, t0, s0 = so3.exp(rng.normal(size=3)), np.array([0.1, 0.2, 1.5]), 0.3
    T = Sim3(_rot(2, 8.0) @ _rot(1, -5.0), np.array([0.02, -0.01, 0.05]), 1.1)
    # rotated-view layout (already in the reference frame) = T composed with the reference layout
    R1, s1 = T.R @ R0, T.s * s0
    t1 = T.s * T.R @ t0 + T.t
    X0 = s0 * C @ R0.T + t0
    X1 = s1 * C @ R1.T + t1
    R, t, s = layout_relative(R0, t0, s0, R1, t1, s1)
    np.testing.assert_allclose(R, T.R, atol=1e-12)
    np.testing.assert_allclose(t, T.t, atol=1e-12)
    assert s == pytest.approx(T.s)
    np.testing.assert_allclose(s * X0 @ R.T + t, X1, atol=1e-12)
    # identical layouts give the identity
    R, t, s = layout_relative(R0, t0, s0, R0, t0, s0)
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t, 0.0, atol=1e-12)
    assert s == 1.0


def test_layout_channels_agree_with_layout_metrics() -> None:
    """With centre = t_ref, dt_norm is trans_drift, dr_norm is rot_err_deg, s - 1 is s_rot / s_ref - 1."""
    rng = np.random.default_rng(1)
    R_ref_pred, t_ref, s_ref = so3.exp(rng.normal(size=3)), np.array([0.1, -0.1, 1.4]), 0.25
    R_cam = R_rot_ref_from_action(np.radians([0.0, 15.0, 0.0]))  # a pitch sweep, ref -> rotated
    # an imperfect rotated-view prediction in the rotated camera frame
    R_rot_pred = R_cam @ _rot(0, 4.0) @ R_ref_pred
    t_rot_pred = R_cam @ (t_ref + np.array([0.0, 0.03, -0.05]))
    s_rot = 0.27
    R_in_ref = R_cam.T @ R_rot_pred
    t_in_ref = to_reference_frame(t_rot_pred[None], R_cam)[0]
    L = 0.4
    R, t, s = layout_relative(R_ref_pred, t_ref, s_ref, R_in_ref, t_in_ref, s_rot)
    ch = relative_channels(R, t, s, L_diag=L, center=t_ref)
    # the constructed error, analytically: a 4 deg turn and a (0, 0.03, -0.05) m shift in the reference frame
    assert ch["dr_norm"] == pytest.approx(4.0, abs=1e-12)
    assert ch["dt_norm"] == pytest.approx(np.hypot(0.03, 0.05) / L, abs=1e-12)
    # and the layout metrics agree
    assert ch["dt_norm"] == pytest.approx(trans_drift(t_ref, t_rot_pred, R_cam, L), abs=1e-12)
    assert ch["dr_norm"] == pytest.approx(rot_err_deg(R_ref_pred, R_rot_pred, R_cam), abs=1e-12)
    assert ch["t_y"] == pytest.approx(0.03 / L, abs=1e-12)
    assert ch["t_z"] == pytest.approx(-0.05 / L, abs=1e-12)
    assert ch["s_minus_1"] == pytest.approx(s_rot / s_ref - 1.0, abs=1e-12)


def test_mde_relative_is_the_inverse_alignment() -> None:
    A = Sim3(_rot(1, 6.0), np.array([0.01, 0.02, -0.03]), 0.95)
    R, t, s = mde_relative(A)
    x = np.random.default_rng(2).normal(size=(5, 3))
    np.testing.assert_allclose(s * A.apply(x) @ R.T + t, x, atol=1e-12)
    assert relative_channels(R, t, s, 1.0)["r_yaw"] == pytest.approx(-6.0)
    assert s - 1.0 == pytest.approx(1.0 / 0.95 - 1.0)


def _p_from_r(r: float, n: int) -> float:
    tstat = abs(r) * np.sqrt((n - 2) / (1.0 - r * r))
    return float(2.0 * (1.0 - stats.t.cdf(tstat, n - 2)))


def test_correlate_matches_independent_computation() -> None:
    rng = np.random.default_rng(3)
    n = 40
    x = rng.normal(size=n)
    y = 2.0 * x + rng.normal(scale=1.5, size=n)
    c = correlate(x, y)
    r = np.corrcoef(x, y)[0, 1]
    assert c["n"] == n
    assert c["pearson_r"] == pytest.approx(r, abs=1e-12)
    assert c["pearson_p"] == pytest.approx(_p_from_r(r, n), rel=1e-6, abs=1e-15)
    assert 0.5 < c["pearson_r"] < 1.0 and c["pearson_p"] < 1e-3
    rho = np.corrcoef(stats.rankdata(x), stats.rankdata(y))[0, 1]
    assert c["spearman_rho"] == pytest.approx(rho, abs=1e-12)
    assert c["spearman_p"] == pytest.approx(_p_from_r(rho, n), rel=1e-6, abs=1e-15)
    # a weak relation: p well inside (0, 1) also matches
    y2 = 0.3 * x + rng.normal(scale=1.0, size=n)
    c2 = correlate(x, y2)
    r2 = np.corrcoef(x, y2)[0, 1]
    assert c2["pearson_p"] == pytest.approx(_p_from_r(r2, n), rel=1e-6)


def test_correlate_nan_safe_and_silent() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(size=20)
    y = -x + 0.1 * rng.normal(size=20)
    xn, yn = x.copy(), y.copy()
    xn[[1, 5]] = np.nan
    yn[7] = np.nan
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        c = correlate(xn, yn)
        keep = np.ones(20, dtype=bool)
        keep[[1, 5, 7]] = False
        assert c["n"] == 17
        assert c["pearson_r"] == pytest.approx(np.corrcoef(x[keep], y[keep])[0, 1])
        for bad in (correlate([1.0, 2.0], [3.0, 4.0]),  # n < 3
                    correlate(np.ones(10), rng.normal(size=10)),  # constant input
                    correlate([np.nan] * 5, np.arange(5.0))):
            for k in ("pearson_r", "pearson_p", "spearman_rho", "spearman_p"):
                assert np.isnan(bad[k])
        assert correlate([1.0, 2.0], [3.0, 4.0])["n"] == 2
    assert not caught, [str(w.message) for w in caught]
    with pytest.raises(ValueError):
        correlate(np.ones(3), np.ones(4))


def test_significance_stars() -> None:
    assert [significance_stars(p) for p in (0.2, 0.04, 0.009, 0.0005, np.nan)] == ["", "*", "**", "***", ""]


def test_propagation_table_two_axes() -> None:
    rng = np.random.default_rng(5)
    rows = []
    for axis, n in (("pitch", 30), ("roll", 25)):
        m = {ch: rng.normal(size=n) for ch in CHANNELS}
        lay = {ch: rng.normal(size=n) for ch in CHANNELS}
        if axis == "pitch":  # planted couplings: depth translation (+) and scale bias (-)
            lay["t_z"] = 2.0 * m["t_z"] + 0.2 * rng.normal(size=n)
            lay["s_minus_1"] = -m["s_minus_1"] + 0.2 * rng.normal(size=n)
        for i in range(n):
            rows.append({"axis": axis, **{f"mde_{c}": m[c][i] for c in CHANNELS},
                         **{f"lay_{c}": lay[c][i] for c in CHANNELS}})
    df = pd.DataFrame(rows)
    df.loc[3, "mde_t_y"] = np.nan  # one pitch pair is missing on the MDE side
    tab = propagation_table(df)
    assert list(tab.columns) == ["axis", "channel", "pearson_r", "pearson_p", "spearman_rho", "spearman_p",
                                 "n", "stars", "spearman_stars"]
    assert len(tab) == 2 * len(CHANNELS)
    assert list(tab["axis"].unique()) == ["pitch", "roll"]
    idx = tab.set_index(["axis", "channel"])
    assert idx.loc[("pitch", "t_z"), "pearson_r"] > 0.95
    assert idx.loc[("pitch", "t_z"), "stars"] == "***"
    assert idx.loc[("pitch", "t_z"), "spearman_stars"] == "***"
    assert idx.loc[("pitch", "s_minus_1"), "pearson_r"] < -0.95
    assert idx.loc[("pitch", "t_y"), "n"] == 29
    assert idx.loc[("roll", "t_z"), "n"] == 25
    sub = df[df.axis == "roll"]
    ref = correlate(sub["mde_dr_norm"].to_numpy(), sub["lay_dr_norm"].to_numpy())
    assert idx.loc[("roll", "dr_norm"), "pearson_r"] == pytest.approx(ref["pearson_r"])
    assert idx.loc[("roll", "dr_norm"), "spearman_p"] == pytest.approx(ref["spearman_p"])
    for _, row in tab.iterrows():
        assert row["stars"] == significance_stars(row["pearson_p"])
        assert row["spearman_stars"] == significance_stars(row["spearman_p"])
    with pytest.raises(RotenvInputError, match=r"missing columns \[.lay_t_y.\]"):
        propagation_table(df.drop(columns=["lay_t_y"]))
    # custom prefixes and axis column
    df2 = df.rename(columns=lambda c: c.replace("mde_", "m.").replace("lay_", "l.")).rename(
        columns={"axis": "sweep"})
    tab2 = propagation_table(df2, axis_col="sweep", mde_prefix="m.", layout_prefix="l.")
    pd.testing.assert_frame_equal(tab, tab2)
