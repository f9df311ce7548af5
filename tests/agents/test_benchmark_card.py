"""Score-card figures from records (against independent loops), the card schema, and compare's pairing."""
import copy

import numpy as np
import pandas as pd
import pytest
from helpers import BENCH_VIEWS as VIEWS
from helpers import benchmark_card as make_card
from helpers import benchmark_records as records

from rotenv.agents.benchmark_card import card_figures, gain_interval, per_scene_series
from rotenv.agents.benchmark_compare import leaderboard, paired
from rotenv.agents.benchmark_protocol import BenchProtocol
from rotenv.agents.benchmark_report import card_markdown
from rotenv.agents.benchmark_schema import validate_card
from rotenv.errors import InvalidConfigError


def test_headline_is_the_mean_over_scenes_of_rotated_view_medians():
    df = records()
    fig = card_figures(df, 640.0)
    for col in ("icp_c_deg", "gar_icp_c_deg"):
        per_scene = []
        for s in range(6):
            meds = []
            for axis, view, ang in VIEWS:
                if ang == 0:
                    continue  # the reference view is not a rotated view
                sel = (df.episode == s) & (df.view == view) & df.valid
                meds.append(np.median(df.loc[sel, col].to_numpy()))
            per_scene.append(np.mean(meds))
        h = fig["headline"][col]
        assert h["estimate"] == pytest.approx(np.mean(per_scene), rel=1e-12)
        assert h["low"] < h["estimate"] < h["high"] and h["n_scenes"] == 6
        assert fig["per_scene"]["values"][col] == pytest.approx(per_scene, rel=1e-12)


def test_gar_gain():
    b = pd.Series([2.0, 4.0, 6.0, 3.0])
    exact = gain_interval(b, b / 2)  # GAR halves every scene: 50 %, no spread
    assert exact["estimate"] == pytest.approx(50.0) and exact["low"] == pytest.approx(50.0)
    a = pd.Series([1.5, 1.0, 5.0, 2.5])
    g = gain_interval(b, a)
    assert g["estimate"] == pytest.approx(100 * (1 - a.mean() / b.mean()))
    assert g["low"] < g["estimate"] < g["high"]
    assert gain_interval(pd.Series([1e-14, 0.0]), pd.Series([0.2, 0.3]))["estimate"] is None  # nothing to gain


def test_recalls_count_failed_reconstructions_and_skip_the_visibility_filter():
    df = records(n_scenes=3)
    ref = df[df.angle_deg == 0].copy()
    ref["mssd_mm"] = [1.0, 1.0, 400.0, 1.0] * 3  # two below every threshold (0.05 x 100 mm), one above all
    ref.loc[ref.object == "o3", ["mssd_mm", "valid", "error"]] = [np.nan, False, "reconstruction failed: x"]
    ref.loc[ref.object == "o2", ["valid", "error"]] = [False, "not visible in the reference view (too small)"]
    rows = pd.concat([ref, df[df.angle_deg != 0]])
    acc = card_figures(rows, 640.0)["accuracy"]["reference"]
    # targets o0, o1 (correct), o3 (no estimate: wrong); o2 is dropped by the visibility filter
    assert acc["ar_mssd"]["estimate"] == pytest.approx(2 / 3)
    assert acc["ar"]["estimate"] == pytest.approx((acc["ar_mssd"]["estimate"] + acc["ar_mspd"]["estimate"]) / 2)


def test_failures_and_per_symmetry():
    fig = card_figures(records(), 640.0)
    f = fig["failures"]
    assert f["object_views"] == 6 * 5 * 4
    assert f["by_reason"]["reconstruction failed"]["count"] == 6
    assert f["by_reason"]["visibility"]["count"] == 6
    assert f["valid"] == 6 * 5 * 4 - 12
    assert set(fig["per_symmetry"]) == {"none", "z2", "axial_z"}
    assert fig["per_symmetry"]["axial_z"]["object_views"] == 6 * 4 * 2  # rotated views only
    assert [r["angle_deg"] for r in fig["per_axis"]["roll"]] == [-10.0, 0.0, 10.0]
    assert [r["view"] for r in fig["corners"]] == ["roll=+30,pitch=+20,yaw=+20"]


def test_schema_validates_and_names_what_is_wrong():
    card = make_card(records())
    validate_card(card)
    assert "# Score card: a" in card_markdown(card)
    bad = copy.deepcopy(card)
    del bad["accuracy"]["rotated"]["gar_ar_mssd"]
    with pytest.raises(InvalidConfigError, match=r"accuracy\.rotated: missing key 'gar_ar_mssd'"):
        validate_card(bad)
    bad = copy.deepcopy(card)
    bad["headline"]["icp_c_deg"]["estimate"] = "3.2"
    with pytest.raises(InvalidConfigError, match=r"headline\.icp_c_deg\.estimate: expected int or float or null"):
        validate_card(bad)
    bad = copy.deepcopy(card)
    bad["per_scene"]["values"]["icp_c_deg"].pop()
    with pytest.raises(InvalidConfigError, match="5 values for 6 scenes"):
        validate_card(bad)
    with pytest.raises(InvalidConfigError, match="reads 'rotenv-card/1'"):
        validate_card({**card, "schema": "rotenv-card/0"})


def test_compare_pairs_scenes_and_refuses_other_fingerprints():
    a, b = make_card(records(seed=0), "a"), make_card(records(seed=1, scale=2.0), "b")
    pr = paired(a, b, "icp_c_deg")
    d = per_scene_series(b, "icp_c_deg") - per_scene_series(a, "icp_c_deg")
    assert pr["difference"]["estimate"] == pytest.approx(d.mean())
    assert pr["difference"]["low"] > 0  # b's ICP-C is about twice a's on every scene
    text, pairs = leaderboard([b, a])
    assert text.index("| a |") < text.index("| b |")  # ordered by the GAR headline
    assert len(pairs) == 2
    full = make_card(records(seed=2), "c", BenchProtocol.make())
    with pytest.raises(InvalidConfigError, match="different protocols"):
        paired(a, full)
    with pytest.raises(InvalidConfigError, match="different protocols"):
        leaderboard([a, full])
    text, pairs = leaderboard([a, b, full])  # three cards: each fingerprint its own table, pairs within one
    assert text.count("Protocol **") == 2 and len(pairs) == 2


def test_view_angle_counts_the_views_with_a_valid_object():
    df = records(n_scenes=2)
    df.loc[(df.episode == 0) & (df.axis == "grid"), ["valid", "error"]] = [False, "not visible in the rotated view"]
    v = card_figures(df, 640.0)["per_scene"]["values"]["view_angle_deg"]
    assert v == pytest.approx([(10 + 10 + 10) / 3, (10 + 10 + 10 + 43.4) / 4])


def _intervals(d, path=""):
    if isinstance(d, dict) and "estimate" in d and "n_scenes" in d:
        yield path, d
    elif isinstance(d, dict):
        for k, v in d.items():
            yield from _intervals(v, f"{path}.{k}")
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _intervals(v, f"{path}[{i}]")


def test_float32_records_move_no_figure_past_a_tenth_of_its_interval():
    """Records read back as float32 (as through a PLY, HTTP or a BOP file) change no interval's estimate or ends
    by more than a tenth of its width (checked on every interval of the card)."""
    df = records()
    cols = [c for c in df.columns if df[c].dtype == np.float64 and c not in ("angle_deg",)]
    df32 = df.copy()
    df32[cols] = df32[cols].astype(np.float32).astype(np.float64)
    a, b = dict(_intervals(card_figures(df, 640.0))), dict(_intervals(card_figures(df32, 640.0)))
    assert a.keys() == b.keys() and len(a) > 30
    for k in a:
        if a[k]["estimate"] is None:
            continue
        width = (a[k]["high"] - a[k]["low"]) if a[k]["high"] is not None else 0.0
        for end in ("estimate", "low", "high"):
            if a[k][end] is not None:
                assert abs(a[k][end] - b[k][end]) <= max(0.1 * width, 1e-6 * abs(a[k][end])), (k, end)
