"""rotenv.reporting.intervals: bootstrap intervals over scenes cover the truth at their level, have the width
the normal theory gives, are paired for differences, and do not move with float32 rounding."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rotenv.errors import InvalidConfigError
from rotenv.reporting.intervals import Interval, paired_difference, scene_interval, scene_values


def test_coverage_of_the_mean_is_near_its_level():
    # 300 samples of 30 scenes from N(2, 1): a 95 % interval holds the true mean about 95 % of the time
    # (measured 0.930 at these sizes: the percentile interval is a little short for n = 30)
    rng = np.random.default_rng(11)
    hits = [scene_interval(rng.normal(2.0, 1.0, 30), n_resamples=1000, seed=i) for i in range(300)]
    cover = np.mean([iv.low <= 2.0 <= iv.high for iv in hits])
    assert 0.89 <= cover <= 0.99


def test_width_is_the_normal_theory_width():
    v = np.random.default_rng(3).normal(0.0, 2.0, 400)
    iv = scene_interval(v)
    expected = 2 * 1.96 * v.std(ddof=1) / np.sqrt(len(v))
    assert iv.high - iv.low == pytest.approx(expected, rel=0.08)
    assert iv.estimate == pytest.approx(v.mean()) and iv.n_scenes == 400 and iv.low < iv.estimate < iv.high


def test_median_and_degenerate_cases():
    assert scene_interval([1.0, 1.0, 1.0]).format() == "1.00 [1.00, 1.00]"
    one = scene_interval([4.0, np.nan])
    assert one.n_scenes == 1 and np.isnan(one.low) and one.format() == "4.00 [n=1]" and not one.excludes_zero()
    assert scene_interval([]).format() == "n/a" and scene_interval([np.nan]).n_scenes == 0
    med = scene_interval([0.0, 1.0, 2.0, 3.0, 100.0], statistic="median")
    assert med.estimate == 2.0 and med.high <= 100.0 and med.statistic == "median"
    assert scene_interval([1.0, 2.0]).to_dict()["n_scenes"] == 2 and scene_interval([1.0]).to_dict()["low"] is None


def test_same_seed_same_interval_and_float32_rounding_moves_it_by_rounding_only():
    v = np.random.default_rng(5).gamma(2.0, 1.5, 60)
    a, b = scene_interval(v, seed=7), scene_interval(v, seed=7)
    assert a == b
    c = scene_interval(v.astype(np.float32), seed=7)
    assert abs(c.low - a.low) < 2e-7 and abs(c.high - a.high) < 2e-7  # measured 1.6e-8 on values ~3


def test_paired_difference_uses_the_shared_scenes_and_pairs_them():
    idx = pd.MultiIndex.from_tuples([("s", e, e) for e in range(40)], names=["scene", "episode", "seed"])
    rng = np.random.default_rng(0)
    a = pd.Series(rng.normal(5.0, 3.0, 40), index=idx)  # scenes differ a lot ...
    b = a + 0.3 + rng.normal(0.0, 0.05, 40)              # ... but b is 0.3 above a on every one
    d = paired_difference(a, b)
    assert d.excludes_zero() and d.low > 0.25 and d.high < 0.35 and d.n_scenes == 40
    # unpaired, the same shift is lost in the spread between scenes
    ia, ib = scene_interval(a.to_numpy()), scene_interval(b.to_numpy())
    assert ia.high > ib.low
    # a scene only one side has is left out
    assert paired_difference(a.iloc[:30], b).n_scenes == 30
    noise = paired_difference(a, a + rng.normal(0.0, 1.0, 40))
    assert not noise.excludes_zero()


def test_scene_values_takes_one_value_per_scene():
    df = pd.DataFrame({"scene": ["t"] * 6, "episode": [0, 0, 0, 1, 1, 1], "seed": [3, 3, 3, 4, 4, 4],
                       "icp_c_deg": [1.0, 2.0, 9.0, 4.0, np.nan, 6.0]})
    v = scene_values(df, "icp_c_deg")
    assert v.tolist() == [2.0, 5.0] and v.index.names == ["scene", "episode", "seed"]
    assert scene_values(df, "icp_c_deg", within="mean").tolist() == [4.0, 5.0]


def test_bad_settings_are_named():
    with pytest.raises(InvalidConfigError, match="statistic must be one of"):
        scene_interval([1.0, 2.0], statistic="mode")
    with pytest.raises(InvalidConfigError, match="confidence"):
        scene_interval([1.0, 2.0], confidence=95)
    with pytest.raises(InvalidConfigError, match="no column 'x'"):
        scene_values(pd.DataFrame({"scene": [1]}), "x")
    assert isinstance(scene_interval([1.0, 2.0]), Interval)
