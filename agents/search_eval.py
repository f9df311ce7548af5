"""One evaluation of the worst-angle search: the value of a failure metric at a camera rotation, and the
recorder that caches exact repeats and keeps the trace.

Metric ``"reward"`` is the env's reward (by default the mean ``icp_c_deg`` over valid objects, 0 when none
is valid). A per-object info term (``icp_c_deg``, ``gar_icp_c_deg``, ``rot_err_deg``, ``trans_drift``, ...)
is its mean over valid objects (as ``env.reward_from_info``); a scene term (``pen_rate_delta``,
``gar_pen_rate_delta``, ``abs_rel_delta``, ...) is taken as is. A term the pipeline does not compute (the
MDE terms with ground-truth depth) raises ``InvalidConfigError`` at the first evaluation.

A view where the metric is undefined (no valid object; for the scene terms, fewer than two, where the env
reports NaN), or with fewer than ``min_valid`` valid objects (default 1), has the value ``invalid_value``
(default 0): a view that loses every object is not counted as a failure of the reconstruction. (With one
valid object the value is that object's alone, so spikes are common; ``min_valid=2`` asks for more.)
``n_valid`` is recorded with every evaluation.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from rotenv.errors import InvalidActionError, InvalidConfigError, UnknownNameError
from rotenv.io.records import METRIC_COLUMNS

#: metric names ``SearchConfig.metric`` accepts: the env reward, then every per-object and scene info term
METRICS = ("reward",) + tuple(METRIC_COLUMNS)
#: the trace's ``method`` values, and those of the search itself (the budget counts these)
METHODS = ("warm_start", "cma", "random", "grid", "landscape")
SEARCH_METHODS = ("warm_start", "cma")


def action_bounds(env) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the env's action box, rad."""
    sp = env.action_space
    return np.asarray(sp.low, dtype=np.float64), np.asarray(sp.high, dtype=np.float64)


def clip_action(env, angles_rad) -> np.ndarray:
    """``angles_rad`` (roll, pitch, yaw) clipped into the action bounds; refused when not 3 finite floats."""
    try:
        a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise InvalidActionError(f"angles {angles_rad!r} are not numeric; expected (roll, pitch, yaw) rad") from e
    if a.shape != (3,) or not np.isfinite(a).all():
        raise InvalidActionError(f"angles {angles_rad!r}: expected 3 finite floats (roll, pitch, yaw) in radians")
    lo, hi = action_bounds(env)
    return np.clip(a, lo, hi) + 0.0  # -0.0 -> +0.0


def metric_value(info: dict, reward: float, metric: str, invalid_value: float = 0.0,
                 min_valid: int = 1) -> tuple[float, int]:
    """(value, n_valid) of one step's ``info`` (and env ``reward``) for ``metric`` (see the module doc)."""
    if metric not in METRICS:
        raise UnknownNameError("metric", str(metric), METRICS)
    valid = np.asarray(info["valid"], dtype=bool)
    n_valid = int(valid.sum())
    if metric == "reward":
        v = float(reward)
    elif metric not in info:
        raise InvalidConfigError(
            f"metric {metric!r} is not computed by this pipeline (info holds "
            f"{', '.join(m for m in METRIC_COLUMNS if m in info)}); the MDE terms need a depth source other than "
            f"'gt' or env_kwargs mde_metrics=True")
    elif np.ndim(info[metric]) == 1:  # per object: the mean over valid objects, as env.reward_from_info
        x = np.asarray(info[metric], dtype=np.float64)[valid]
        x = x[np.isfinite(x)]
        v = float(x.mean()) if len(x) else float("nan")
    else:  # scene level
        v = float(info[metric])
    if n_valid < max(int(min_valid), 1) or not math.isfinite(v):
        v = float(invalid_value)
    return v, n_valid


def _evaluate_full(env, angles_rad, metric: str, invalid_value: float,
                   min_valid: int = 1) -> tuple[np.ndarray, float, int, dict]:
    a = clip_action(env, angles_rad)
    base = env.unwrapped  # the search steps one episode far past the registered TimeLimit
    _, reward, _, _, info = base.step(a)
    value, n_valid = metric_value(info, reward, metric, invalid_value, min_valid)
    extras = {m: metric_value(info, reward, m, np.nan)[0] for m in METRIC_COLUMNS if m in info}
    return a, value, n_valid, extras


def evaluate(env, angles_rad, metric: str = "reward", invalid_value: float = 0.0, min_valid: int = 1) -> float:
    """The metric at the absolute rotation ``angles_rad`` (roll, pitch, yaw; clipped into the action bounds)
    of an env that has been reset. See the module doc for the value of a view with no valid object."""
    return _evaluate_full(env, angles_rad, metric, invalid_value, min_valid)[1]


class Recorder:
    """Evaluates, caches exact repeats, and keeps the trace. ``cfg``: the search's
    :class:`~rotenv.agents.search.SearchConfig` (its metric, ``invalid_value`` and ``min_valid``)."""

    def __init__(self, env, cfg, bar) -> None:
        self.env, self.cfg, self.bar = env, cfg, bar
        self.rows: list[dict] = []
        self.cache: dict[tuple, tuple[float, int, dict]] = {}
        self.counts = {m: 0 for m in METHODS}
        self.cache_hits = 0

    def __call__(self, angles_rad, method: str, **extra) -> tuple[float, bool]:
        """(value, new): ``new`` is False when the clipped rotation was evaluated before (no env step)."""
        a = clip_action(self.env, angles_rad)
        key = tuple(a.tolist())
        if key in self.cache and method in SEARCH_METHODS:
            self.cache_hits += 1
            return self.cache[key][0], False
        if key in self.cache:
            value, n_valid, extras = self.cache[key]
        else:
            a, value, n_valid, extras = _evaluate_full(self.env, a, self.cfg.metric, self.cfg.invalid_value,
                                                        self.cfg.min_valid)
            self.cache[key] = (value, n_valid, extras)
        d = np.degrees(a)
        self.rows.append({"index": len(self.rows), "method": method, "method_index": self.counts[method],
                          "roll_deg": d[0], "pitch_deg": d[1], "yaw_deg": d[2], "value": value,
                          "n_valid": n_valid, "restart": extra.get("restart", -1),
                          "generation": extra.get("generation", -1), "source": extra.get("source", method),
                          **extras})
        self.counts[method] += 1
        self.bar.update(1)
        return value, True

    def frame(self) -> pd.DataFrame:
        cols = ["index", "method", "method_index", "roll_deg", "pitch_deg", "yaw_deg", "value", "n_valid",
                "restart", "generation", "source"]
        cols += [m for m in METRIC_COLUMNS if self.rows and m in self.rows[0]]  # the terms this pipeline computes
        return pd.DataFrame(self.rows, columns=cols)
