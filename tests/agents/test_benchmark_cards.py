"""The committed score cards (benchmarks/cards/): they validate, are on the current protocol, pass the
protocol's sanity checks (oracle zero, prior_bias analytic), make the docs' leaderboard, and reproduce."""
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from rotenv import so3
from rotenv.agents.benchmark import read_card
from rotenv.agents.benchmark_protocol import BenchProtocol

ROOT = Path(__file__).resolve().parents[2]
CARDS = ROOT / "benchmarks" / "cards"
sys.path.insert(0, str(ROOT / "scripts"))
try:
    import benchmark_leaderboard as lb
finally:
    sys.path.pop(0)


def _card(name: str) -> dict:
    p = CARDS / name / "card.json"
    if not p.is_file():
        pytest.fail(f"no committed card {p}")
    return read_card(p)


def test_every_committed_card_validates_on_the_current_protocol():
    fps = {BenchProtocol.make().fingerprint(), BenchProtocol.make(quick=True).fingerprint()}
    paths = lb.card_paths()
    assert len(paths) >= 2
    for p in paths:
        card = read_card(p)
        assert card["protocol"]["fingerprint"] in fps, (p, "made on another protocol: regenerate it")


def test_docs_leaderboard_is_the_committed_cards():
    assert lb.docs_table() == lb.table()
    assert lb.docs_cost_table() == lb.cost_table()
    # a check of data against prose, not of code: what the docs say of the geometric cards' cost ("the quick one
    # in under N minutes ... the full protocol in under M", sweep + search, 2 workers) holds for the cards
    text = (ROOT / "docs" / "benchmark.md").read_text()
    said = re.search(r"the quick one in\s+under (\d+) minutes.*?the full protocol in under (\d+)", text, re.S)
    assert said, "docs/benchmark.md no longer states the geometric cards' cost"
    for name, minutes in (("geometric", int(said[1])), ("geometric_full", int(said[2]))):
        t = _card(name)["time"]
        assert t["workers"] == 2 and t["sweep_wall_s_this_run"] + t["search_wall_s_this_run"] < 60 * minutes, t
    for quick in (True, False):  # the fingerprints the docs quote are the protocol's
        assert BenchProtocol.make(quick=quick).fingerprint()[:19] in text


def test_oracle_card_is_zero_before_gar():
    c = _card("oracle")
    for k in ("icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "rot_can_deg", "tilt_err_deg",
              "pen_rate_delta"):
        m = c["metrics"][k]
        assert abs(m["estimate"]) < 1e-6 and m["low"] <= 1e-6 and abs(m["high"]) < 1e-6, (k, m)
    assert c["headline"]["icp_c_deg"]["high"] < 1e-6
    for where in ("reference", "rotated"):
        for k in ("ar_mssd", "ar_mspd", "ar"):
            assert c["accuracy"][where][k]["estimate"] == 1.0 and c["accuracy"][where][k]["low"] == 1.0


def test_prior_bias_rotation_error_is_alpha_theta():
    """prior_bias's rotation error is exactly alpha x theta in every view: a scene's value is alpha times the
    mean angle of the views it averages over, and so is the card's figure, inside its interval."""
    c = _card("prior_bias")
    assert json.loads(json.dumps(c["pipeline"]["reconstructor_kwargs"])) == {"alpha": 0.5}
    angles = np.array(c["per_scene"]["values"]["view_angle_deg"], dtype=float)
    want = 0.5 * angles.mean()
    m = c["metrics"]["rot_err_deg"]
    assert abs(m["estimate"] - want) < 1e-6 * want and m["low"] <= want <= m["high"]
    # every rotated view of the protocol has its angle among those the scenes average over
    views = BenchProtocol.make(quick=True).sweep_config({}).views()
    assert angles.max() <= max(v.angle_deg for v in views) and angles.min() > 0


def _swing_deg(E: np.ndarray, u: np.ndarray) -> float:
    """The angle of E left after the best turn about ``u`` (swing-twist): what ICP-C counts for an object of
    revolution about ``u``."""
    rv = so3.log(E)
    theta = np.linalg.norm(rv)
    if theta < 1e-12:
        return 0.0
    n = rv / theta
    c = np.sqrt(np.cos(theta / 2) ** 2 + (np.sin(theta / 2) * (n @ u)) ** 2)
    return float(np.degrees(2 * np.arccos(min(1.0, c))))


@pytest.mark.slow
def test_quick_cards_reproduce_and_prior_bias_icp_c_is_analytic(tmp_path):
    """Rerun the first 2 scenes of the quick protocol for oracle and prior_bias: the per-scene values equal the
    committed cards' (a run is deterministic; timing aside); and prior_bias's ICP-C is, object by object,
    alpha x theta, or for an object of revolution the swing of that rotation about its axis."""
    from dataclasses import replace

    import gymnasium as gym

    import rotenv
    from rotenv.agents.benchmark_card import PER_SCENE_KEYS, card_figures
    from rotenv.agents.benchmark_pose import pose_error_columns
    from rotenv.agents.sweep import run_sweep
    from rotenv.camera import R_rot_ref_from_action
    from rotenv.io.records import load_records

    p = BenchProtocol.make(quick=True)
    p2 = replace(p, seeds=p.seeds[:2])
    for name in ("oracle", "prior_bias"):
        card = _card(name)
        pipe = {k: v for k, v in card["pipeline"].items()}
        paths = run_sweep(p2.sweep_config(pipe, workers=2), tmp_path / name, progress=False,
                          object_columns=pose_error_columns)
        df = load_records(paths["records_parquet"])
        got = card_figures(df, 640.0)["per_scene"]["values"]
        for k in PER_SCENE_KEYS:
            want = card["per_scene"]["values"][k][:2]
            assert np.allclose(np.array(got[k], float), np.array(want, float), atol=1e-9, equal_nan=True), (name, k)
        if name != "prior_bias":
            continue
        env = gym.make(rotenv.ENV_ID, reconstructor="oracle", gar=False, scene=p.scene).unwrapped
        try:
            worst, analytic = 0.0, []
            for seed in p2.seeds:
                env.reset(seed=seed)
                up = {o.name: o.R_cam_obj[:, 2] for o in env.last_truth}  # canonical Z, reference camera frame
                rows = df[(df.seed == seed) & df.valid & (df.angle_deg != 0)]
                want = []
                for r in rows.itertuples():
                    R_cur_ref = R_rot_ref_from_action(np.radians([r.roll_deg, r.pitch_deg, r.yaw_deg]))
                    E = so3.exp(-0.5 * so3.log(R_cur_ref))  # the error, in either frame (it commutes)
                    want.append(_swing_deg(E, up[r.object]) if r.symmetry == "axial_z"
                                else np.degrees(np.linalg.norm(so3.log(E))))
                rows = rows.assign(analytic=want)
                worst = max(worst, float(np.max(np.abs(rows["icp_c_deg"] - rows["analytic"]))))
                analytic.append(rows.groupby("view")["analytic"].median().mean())
            assert worst < 1e-10, worst  # measured: 7e-13 deg
            # the headline's scene values are the analytic ones
            assert np.allclose(card["per_scene"]["values"]["icp_c_deg"][:2], analytic, rtol=0, atol=1e-10)
        finally:
            env.close()


def test_docs_gar_points_figures_are_the_scripts():
    """docs/benchmark.md's n_points 512 vs 2048 figures are benchmarks/gar_points_geometric.json's (written by
    scripts/benchmark_gar_points.py), and its 512 run is the geometric card's first scenes, run again."""
    r = json.loads((ROOT / "benchmarks" / "gar_points_geometric.json").read_text())
    text = " ".join((ROOT / "docs" / "benchmark.md").read_text().split())
    f = lambda d: f"{d['estimate']:.2f} deg [{d['low']:.2f}, {d['high']:.2f}]"  # noqa: E731
    for n in ("512", "2048"):
        assert f"{f(r['n_points'][n]['gar_icp_c_deg'])} at {n}" in text
    assert f"(2048 - 512) is {f(r['difference'])} over the {len(r['scenes'])} scenes" in text
    assert r["agree_within_interval"] and not r["difference"]["low"] > 0 and not r["difference"]["high"] < 0
    ms = [r["n_points"][n]["step_ms_median"] / 1e3 for n in ("512", "2048")]
    assert f"the median step was {ms[0]:.1f} s at 512 and {ms[1]:.1f} s at 2048" in text
    card = _card("geometric")
    n = len(r["scenes"])
    assert [s[2] for s in card["per_scene"]["scenes"][:n]] == r["scenes"]
    first = np.mean(card["per_scene"]["values"]["gar_icp_c_deg"][:n])
    assert abs(first - r["n_points"]["512"]["gar_icp_c_deg"]["estimate"]) < 1e-9
