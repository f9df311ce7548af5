"""Bootstrap intervals over scenes: the uncertainty a compared figure carries.

Scenes are the independent unit of a sweep (the views and objects of one scene share its layout, its
reconstruction and its reference view), so a figure's interval resamples *scenes*: each scene contributes one
value (e.g. its median ICP-C over valid rotated views), and the figure is a statistic of those values. A
difference between two pipelines is *paired*: both ran on the same scenes, and the interval resamples the
per-scene differences. Intervals are percentile bootstrap intervals (``scipy.stats.bootstrap``) with a fixed
seed, so a table is reproducible to the last digit.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from rotenv.errors import InvalidConfigError

__all__ = ["CONFIDENCE", "Interval", "N_RESAMPLES", "SCENE_KEY", "paired_difference", "scene_interval",
           "scene_values"]

#: confidence level of every interval rotenv prints
CONFIDENCE = 0.95
#: bootstrap resamples; at this size an interval's ends move by 2-4 % of its width between bootstrap seeds
#: (the seed is fixed, so a table reproduces exactly)
N_RESAMPLES = 4000
#: the record columns that identify one scene of a sweep (a scene file, an episode, its seed)
SCENE_KEY = ("scene", "episode", "seed")

_STATISTICS = {"mean": np.mean, "median": np.median}


@dataclass(frozen=True)
class Interval:
    """A figure and its bootstrap interval over scenes.

    Attributes:
        estimate: the statistic on all scenes (units of the values).
        low, high: the interval's ends (NaN with fewer than 2 scenes: there is no spread to resample).
        n_scenes: scenes the figure is computed over.
        confidence: the interval's level (0.95).
        statistic: ``"mean"`` or ``"median"`` of the per-scene values.
    """

    estimate: float
    low: float
    high: float
    n_scenes: int
    confidence: float = CONFIDENCE
    statistic: str = "mean"

    def excludes_zero(self) -> bool:
        """Whether the interval lies wholly on one side of 0 (False where it is undefined)."""
        return bool(np.isfinite(self.low) and np.isfinite(self.high) and (self.low > 0 or self.high < 0))

    def half_width(self) -> float:
        return float((self.high - self.low) / 2)

    def format(self, nd: int = 2) -> str:
        """``"3.25 [2.91, 3.60]"``; ``"3.25 [n=1]"`` where no interval exists; ``"n/a"`` for no scenes."""
        if not np.isfinite(self.estimate):
            return "n/a"
        if not (np.isfinite(self.low) and np.isfinite(self.high)):
            return f"{self.estimate:.{nd}f} [n={self.n_scenes}]"
        return f"{self.estimate:.{nd}f} [{self.low:.{nd}f}, {self.high:.{nd}f}]"

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(self).items()}


def scene_interval(values, statistic: str = "mean", confidence: float = CONFIDENCE,
                   n_resamples: int = N_RESAMPLES, seed: int = 0) -> Interval:
    """The ``statistic`` of per-scene ``values`` (S,) with its percentile bootstrap interval over scenes.
    NaN values (a scene with no valid view) are dropped first; no value gives NaN everywhere."""
    if statistic not in _STATISTICS:
        raise InvalidConfigError(f"statistic must be one of {sorted(_STATISTICS)}, got {statistic!r}")
    if not 0 < confidence < 1:
        raise InvalidConfigError(f"confidence must lie in (0, 1), got {confidence!r}")
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    fn = _STATISTICS[statistic]
    if len(v) == 0:
        return Interval(np.nan, np.nan, np.nan, 0, confidence, statistic)
    est = float(fn(v))
    if len(v) < 2:
        return Interval(est, np.nan, np.nan, 1, confidence, statistic)
    if np.ptp(v) == 0:  # every scene gives the same value: no spread to resample
        return Interval(est, est, est, len(v), confidence, statistic)
    from scipy.stats import bootstrap

    res = bootstrap((v,), fn, n_resamples=int(n_resamples), confidence_level=confidence, method="percentile",
                    vectorized=True, axis=-1, random_state=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return Interval(est, lo, hi, len(v), confidence, statistic)


def scene_values(df: pd.DataFrame, column: str, within: str = "median", key=SCENE_KEY) -> pd.Series:
    """One value per scene: the ``within`` (``"median"`` or ``"mean"``) of ``df[column]`` over the scene's rows
    (NaN rows skipped), indexed by the scene key columns present in ``df`` (:data:`SCENE_KEY`)."""
    if within not in _STATISTICS:
        raise InvalidConfigError(f"within must be one of {sorted(_STATISTICS)}, got {within!r}")
    if column not in df.columns:
        raise InvalidConfigError(f"no column {column!r} in the records (columns: {', '.join(map(str, df.columns))})")
    cols = [c for c in key if c in df.columns]
    if not cols:
        raise InvalidConfigError(f"the records have none of the scene key columns {list(key)}")
    return df.groupby(cols, sort=True)[column].agg(within)


def paired_difference(a: pd.Series, b: pd.Series, statistic: str = "mean", confidence: float = CONFIDENCE,
                      n_resamples: int = N_RESAMPLES, seed: int = 0) -> Interval:
    """The ``statistic`` of ``b - a`` over the scenes both have (series indexed by scene key, e.g. from
    :func:`scene_values`), with its paired bootstrap interval: the interval excludes 0 where the data say
    which of the two is larger."""
    a, b = a.dropna(), b.dropna()
    shared = a.index.intersection(b.index)
    d = (b.loc[shared] - a.loc[shared]).to_numpy(dtype=np.float64)
    return scene_interval(d, statistic, confidence, n_resamples, seed)
