"""Adversarial worst-angle search: the camera rotation (roll, pitch, yaw within the action bounds) that
maximises a failure metric for one scene (episode seed) and one pipeline.

Method (``run_search``), for an evaluation budget ``B``:

1. **Warm start**: ``round(warm_start_fraction * B)`` points: the 8 corners of the action box first
   (``warm_start_corners``: the largest rotations, where a failure that grows with the angle peaks), then a
   scrambled Sobol sequence (``scipy.stats.qmc.Sobol``, seeded) over the box; or a regular grid
   (``warm_start="grid"``, which holds the corners when it has 2 or more angles on every axis). A Sobol
   warm start with the corners that would get fewer than 8 points is raised to the 8 corners when the budget
   has room (``B >= 9``); below that the corners are not used. Either case, and a grid without the corners,
   is said in ``worst.json`` (``warm_start.note``); when the corners are not used, with a warning too.
2. **CMA-ES refinement** (``cma.CMAEvolutionStrategy``, seeded, maximising) for the rest of the budget,
   started from the best warm-start point, in coordinates normalised to ``[-1, 1]`` per axis, with the box
   as ``bounds``. The boundary handler is ``cma.BoundPenalty``: a candidate is clipped into the box, the
   clipped rotation is what gets evaluated, and CMA sees a penalty for the distance it was clipped. So the
   faces and corners of the box (where a failure that grows with the angle peaks) are reached exactly;
   ``cma.BoundTransform`` (``cma_boundary="transform"``) reaches them only asymptotically. When a run
   stops (cma's own criteria, ``cma_patience`` generations without improving its best, or
   ``cma_stall_generations`` generations that propose only rotations already evaluated, or a flat start:
   no spread of values in the generations told so far, which ``cma.BoundPenalty`` refuses) CMA-ES restarts
   from the next-best warm-start point that lies at least ``sigma0`` from the earlier starts and run bests
   (the failure landscapes are rugged: objects leave the view, GAR switches hypotheses).
3. **Baselines on the same env and scene, same budget**: uniform random search (seeded) and, with
   ``grid_baseline=True``, the best point of a regular grid (``grid_shape``: the grid with the most points
   <= B, endpoints included, ties broken by the smallest largest spacing).
4. **Landscape** (only with ``out_dir``): three 2-D slices through the worst rotation (roll-pitch at the
   worst yaw, roll-yaw at the worst pitch, pitch-yaw at the worst roll), each a ``landscape_grid`` x
   ``landscape_grid`` grid spanning the bounds: ``3 * landscape_grid**2`` extra evaluations (0 turns the
   slices off), recorded in the trace as method ``"landscape"``.

Why the corners: a failure that grows with the rotation angle peaks on corners of the box (for
``prior_bias``, on 4 of the 8: 43.4 deg of total rotation; the other 4, 38.3 deg, are local maxima), and a
regular grid with its endpoints holds them all. CMA-ES is a local method: without the corners
(``warm_start_corners=False``) it converges in the corner basin it starts from, and within the budget often
stops on an edge next to a corner. Measured on ``prior_bias`` (alpha 0.5, 160x120, optimiser seeds 0-7 x
scenes 0-2): the search without corners matched the same-budget grid in 17 of 24 pairs at budget 60 and 22
of 24 at 120, and random search in 23 and 24 of 24; with the corners, in all of them.

Every env evaluation is recorded once (an exact repeat of an evaluated rotation is served from a cache and
costs no budget). The search's worst is the maximum over the warm start and CMA-ES only (``value``, what the
baselines are compared with); the worst of every evaluation, baselines and landscape included, is
``worst_any_method`` (with the method that found it), and ``rotenv search`` prints both. The budget counts
the search's evaluations only: ``worst.json`` gives ``search_evaluations`` (= the budget),
``baseline_evaluations`` (random, grid: the same budget each), ``landscape_evaluations`` (the slices,
outside every budget) and ``env_steps`` (distinct rotations rendered).

Value of an evaluation (``evaluate``): metric ``"reward"`` is the env's reward (by default the mean
``icp_c_deg`` over valid objects, 0 when none is valid). A per-object info term (``icp_c_deg``,
``gar_icp_c_deg``, ``rot_err_deg``, ``trans_drift``, ...) is its mean over valid objects (as
``env.reward_from_info``); a scene term (``pen_rate_delta``, ``gar_pen_rate_delta``, ``abs_rel_delta``, ...)
is taken as is. A term the pipeline does not compute (the MDE terms with ground-truth depth) raises
``InvalidConfigError`` at the first evaluation.

A view where the metric is undefined (no valid object; for the scene terms, fewer than two, where the env
reports NaN), or with fewer than ``min_valid`` valid objects (default 1), has the value ``invalid_value``
(default 0): a view that loses every object is not counted as a failure of the reconstruction. (With one
valid object the value is that object's alone, so spikes are common; ``min_valid=2`` asks for more.)
``n_valid`` is recorded with every evaluation.

One env instance and one ``reset(seed=episode_seed)``: the action is the absolute rotation relative to the
reference view and the view noise is keyed by the action, so evaluations are independent of their order.

Outputs in ``out_dir``: ``worst.json``, ``trace.parquet`` and ``trace.csv`` (every evaluation) and
``landscape.png``.
"""
from __future__ import annotations

import itertools
import json
import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

import rotenv
from rotenv.errors import InvalidActionError, InvalidConfigError, UnknownNameError
from rotenv.io.records import METRIC_COLUMNS, check_output_dir, write_json

AXES = ("roll", "pitch", "yaw")
#: metric names ``SearchConfig.metric`` accepts: the env reward, then every per-object and scene info term
METRICS = ("reward",) + tuple(METRIC_COLUMNS)
METHODS = ("warm_start", "cma", "random", "grid", "landscape")
SEARCH_METHODS = ("warm_start", "cma")
WARM_STARTS = ("sobol", "grid")
CMA_BOUNDARIES = ("penalty", "transform")
N_CORNERS = 8  # corners of the (roll, pitch, yaw) action box


@dataclass(frozen=True)
class SearchConfig:
    budget: int = 60                      # env evaluations for the search (warm start + CMA-ES), and per baseline
    warm_start_fraction: float = 0.35     # share of the budget spent on the warm start
    metric: str = "reward"                # one of METRICS; maximised
    seed: int = 0                         # the search's randomness (Sobol scramble, CMA-ES, random baseline)
    episode_seed: int = 0                 # the scene: env.reset(seed=episode_seed)
    env_kwargs: dict = field(default_factory=dict)  # pipeline and scene (rotenv env kwargs), as for the sweep
    warm_start: str = "sobol"             # "sobol" | "grid"
    warm_start_corners: bool = True       # the box's 8 corners open a Sobol warm start (raised to 8 points if needed)
    cma_sigma0_frac: float = 0.3          # CMA-ES initial step size, as a fraction of each axis's range
    cma_popsize: int | None = None        # None: cma's default (7 in 3-D)
    cma_boundary: str = "penalty"         # "penalty" (clip + penalty; bounds reachable) | "transform"
    cma_stall_generations: int = 2        # restart after this many generations with no new rotation
    cma_patience: int = 3                 # restart after this many generations not improving the run (0: off)
    random_baseline: bool = True          # same-budget uniform random search
    grid_baseline: bool = False           # same-budget regular-grid best (``--best-grid``)
    landscape_grid: int = 7               # points per axis of each landscape slice (0: no slices)
    invalid_value: float = 0.0            # value of a view where the metric is undefined
    min_valid: int = 1                    # fewer valid objects than this: the view counts invalid_value

    def __post_init__(self) -> None:
        if not isinstance(self.budget, (int, np.integer)) or isinstance(self.budget, bool) or self.budget < 2:
            raise InvalidConfigError(f"budget must be an integer >= 2 (env evaluations), got {self.budget!r}")
        for name in ("seed", "episode_seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise InvalidConfigError(f"{name} must be an integer >= 0, got {v!r}")
        if not (0.0 < float(self.warm_start_fraction) <= 1.0):
            raise InvalidConfigError(f"warm_start_fraction must be in (0, 1], got {self.warm_start_fraction}")
        if self.metric not in METRICS:
            raise UnknownNameError("metric", str(self.metric), METRICS,
                                   "'reward' is the env reward; per-object terms are averaged over valid objects")
        if self.warm_start not in WARM_STARTS:
            raise UnknownNameError("warm start", str(self.warm_start), WARM_STARTS)
        if self.cma_boundary not in CMA_BOUNDARIES:
            raise UnknownNameError("cma boundary handler", str(self.cma_boundary), CMA_BOUNDARIES)
        if not (0.0 < float(self.cma_sigma0_frac) <= 1.0):
            raise InvalidConfigError(f"cma_sigma0_frac must be in (0, 1], got {self.cma_sigma0_frac}")
        if self.cma_popsize is not None and not (isinstance(self.cma_popsize, (int, np.integer))
                                                 and self.cma_popsize >= 2):
            raise InvalidConfigError(f"cma_popsize must be None or an integer >= 2, got {self.cma_popsize!r}")
        if not (isinstance(self.cma_stall_generations, (int, np.integer)) and self.cma_stall_generations >= 1):
            raise InvalidConfigError(f"cma_stall_generations must be an integer >= 1, got {self.cma_stall_generations!r}")
        if not (isinstance(self.cma_patience, (int, np.integer)) and self.cma_patience >= 0):
            raise InvalidConfigError(f"cma_patience must be an integer >= 0, got {self.cma_patience!r}")
        if not (isinstance(self.landscape_grid, (int, np.integer)) and (self.landscape_grid == 0
                                                                         or self.landscape_grid >= 2)):
            raise InvalidConfigError(f"landscape_grid must be 0 (off) or an integer >= 2, got {self.landscape_grid!r}")
        if not (isinstance(self.min_valid, (int, np.integer)) and self.min_valid >= 1):
            raise InvalidConfigError(f"min_valid must be an integer >= 1, got {self.min_valid!r}")
        if not math.isfinite(float(self.invalid_value)):
            raise InvalidConfigError(f"invalid_value must be finite, got {self.invalid_value}")
        if not isinstance(self.env_kwargs, dict):
            raise InvalidConfigError(f"env_kwargs must be a dict of rotenv env kwargs, got {type(self.env_kwargs).__name__}")
        try:
            json.dumps(self.env_kwargs)
        except (TypeError, ValueError) as e:
            raise InvalidConfigError(f"env_kwargs must be JSON-serialisable, got {self.env_kwargs!r} ({e})") from e
        if "control" in self.env_kwargs and self.env_kwargs["control"] != "camera":
            raise InvalidConfigError(f"the search drives the camera rotation: env_kwargs control must be 'camera', "
                                     f"got {self.env_kwargs['control']!r}")

    @property
    def n_warm_requested(self) -> int:
        """``warm_start_fraction * budget``, rounded: at least 1, leaving at least 1 for CMA-ES unless the
        fraction is 1."""
        n = int(round(self.warm_start_fraction * self.budget))
        return self.budget if self.warm_start_fraction >= 1.0 else min(max(n, 1), self.budget - 1)

    @property
    def _warm_room(self) -> int:
        """The most warm-start points the budget allows (all of it with fraction 1, else all but one)."""
        return self.budget if self.warm_start_fraction >= 1.0 else self.budget - 1

    @property
    def n_warm(self) -> int:
        """Warm-start evaluations: :attr:`n_warm_requested`, raised to 8 when a Sobol warm start with the
        corners asks for fewer and the budget has room for them (the corners are kept, CMA-ES gets the rest)."""
        n = self.n_warm_requested
        if self.warm_start == "sobol" and self.warm_start_corners and n < N_CORNERS <= self._warm_room:
            return N_CORNERS
        return n

    def warm_start_note(self, lo: np.ndarray | None = None, hi: np.ndarray | None = None) -> str | None:
        """Why the warm start differs from what the settings ask for (None when it does not): the corners
        raised it to 8 points, or there is no room for them (``lo``/``hi``: the action bounds, rad, which a
        grid warm start's shape depends on)."""
        if not self.warm_start_corners:
            return None
        req = self.n_warm_requested
        if self.warm_start == "sobol":
            if req >= N_CORNERS:
                return None
            if N_CORNERS <= self._warm_room:
                return (f"warm_start_fraction {self.warm_start_fraction:g} of budget {self.budget} gives {req} "
                        f"warm-start point(s), fewer than the {N_CORNERS} corners of the action box: the warm start "
                        f"is raised to the {N_CORNERS} corners (no Sobol point), CMA-ES gets the other "
                        f"{self.budget - N_CORNERS}")
            cma = " (CMA-ES needs one)" if self.warm_start_fraction < 1.0 else ""
            need = N_CORNERS + (1 if self.warm_start_fraction < 1.0 else 0)
            return (f"budget {self.budget} has room for at most {self._warm_room} warm-start point(s){cma}, fewer "
                    f"than the {N_CORNERS} corners of the action box: the corners are not used and the warm start "
                    f"is {req} Sobol point(s) (a budget >= {need} holds them)")
        if lo is not None and hi is not None:
            shape = grid_shape(self.n_warm, lo, hi)
            if min(shape) < 2:
                return (f"the grid warm start ({'x'.join(map(str, shape))} = {int(np.prod(shape))} points for "
                        f"{self.n_warm} evaluations) has a single angle on some axis, so it holds none of the "
                        f"{N_CORNERS} corners of the action box; warm_start='sobol' opens with them")
        return None


@dataclass
class SearchResult:
    metric: str
    worst_deg: np.ndarray                 # (3,) roll, pitch, yaw of the search's worst
    value: float
    n_valid: int
    random_best_deg: np.ndarray | None
    random_best_value: float | None
    grid_best_deg: np.ndarray | None
    grid_best_value: float | None
    trace: pd.DataFrame                   # one row per env evaluation
    summary: dict                         # what worst.json holds
    paths: dict = field(default_factory=dict)
    worst_any: dict | None = None         # the worst of every evaluation (search, baselines, landscape), its method

    @property
    def worst_any_value(self) -> float:
        return self.worst_any["value"] if self.worst_any else self.value

    @property
    def worst_rad(self) -> np.ndarray:
        return np.radians(self.worst_deg)


# -- evaluation --------------------------------------------------------------------------------------

def _bounds(env) -> tuple[np.ndarray, np.ndarray]:
    sp = env.action_space
    return np.asarray(sp.low, dtype=np.float64), np.asarray(sp.high, dtype=np.float64)


def _clip(env, angles_rad) -> np.ndarray:
    try:
        a = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as e:
        raise InvalidActionError(f"angles {angles_rad!r} are not numeric; expected (roll, pitch, yaw) rad") from e
    if a.shape != (3,) or not np.isfinite(a).all():
        raise InvalidActionError(f"angles {angles_rad!r}: expected 3 finite floats (roll, pitch, yaw) in radians")
    lo, hi = _bounds(env)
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
    a = _clip(env, angles_rad)
    base = env.unwrapped  # the search steps one episode far past the registered TimeLimit
    _, reward, _, _, info = base.step(a)
    value, n_valid = metric_value(info, reward, metric, invalid_value, min_valid)
    extras = {m: metric_value(info, reward, m, np.nan)[0] for m in METRIC_COLUMNS if m in info}
    return a, value, n_valid, extras


def evaluate(env, angles_rad, metric: str = "reward", invalid_value: float = 0.0, min_valid: int = 1) -> float:
    """The metric at the absolute rotation ``angles_rad`` (roll, pitch, yaw; clipped into the action bounds)
    of an env that has been reset. See the module doc for the value of a view with no valid object."""
    return _evaluate_full(env, angles_rad, metric, invalid_value, min_valid)[1]


# -- point sets ---------------------------------------------------------------------------------------

def grid_shape(budget: int, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int]:
    """Points per axis of the regular grid used with ``budget`` evaluations: the most points <= budget,
    ties broken by the smallest largest spacing, then by the order of the axes."""
    span = np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)
    best, best_key = (1, 1, 1), None
    for n in itertools.product(range(1, budget + 1), repeat=3):
        p = n[0] * n[1] * n[2]
        if p > budget:
            continue
        spacing = max(span[i] / (n[i] - 1) if n[i] > 1 else 2 * span[i] for i in range(3))
        key = (-p, round(float(spacing), 12))
        if best_key is None or key < best_key:
            best, best_key = n, key
    return best


def grid_points(budget: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n, 3) rad: the regular grid of ``grid_shape`` (endpoints included; one point: the centre)."""
    n = grid_shape(budget, lo, hi)
    axes = [np.linspace(lo[i], hi[i], n[i]) if n[i] > 1 else np.array([(lo[i] + hi[i]) / 2]) for i in range(3)]
    return np.array(list(itertools.product(*axes)), dtype=np.float64)


def sobol_points(n: int, lo: np.ndarray, hi: np.ndarray, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    eng = qmc.Sobol(d=3, scramble=True, rng=np.random.default_rng([int(seed), 0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "balance properties ... n=2^m": fine for a warm start
        u = eng.random(n)
    return lo + u * (hi - lo)


def corner_points(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) rad: the corners of the action box."""
    return np.array(list(itertools.product(*[(lo[i], hi[i]) for i in range(3)])), dtype=np.float64)


def warm_start_points(cfg: SearchConfig, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The warm start's rotations (rad) and the point set each comes from ("corner", "sobol", "grid")."""
    n = cfg.n_warm
    if cfg.warm_start == "grid":
        g = grid_points(n, lo, hi)
        return g, ["grid"] * len(g)
    corners = corner_points(lo, hi) if cfg.warm_start_corners and n >= 8 else np.zeros((0, 3))
    sob = sobol_points(n - len(corners), lo, hi, cfg.seed) if n > len(corners) else np.zeros((0, 3))
    return np.vstack([corners, sob]), ["corner"] * len(corners) + ["sobol"] * len(sob)


def random_points(n: int, lo: np.ndarray, hi: np.ndarray, seed: int) -> np.ndarray:
    return np.random.default_rng([int(seed), 2]).uniform(lo, hi, size=(n, 3))


# -- the search ---------------------------------------------------------------------------------------

class _Recorder:
    """Evaluates, caches exact repeats, and keeps the trace."""

    def __init__(self, env, cfg: SearchConfig, bar) -> None:
        self.env, self.cfg, self.bar = env, cfg, bar
        self.rows: list[dict] = []
        self.cache: dict[tuple, tuple[float, int, dict]] = {}
        self.counts = {m: 0 for m in METHODS}
        self.cache_hits = 0

    def __call__(self, angles_rad, method: str, **extra) -> tuple[float, bool]:
        """(value, new): ``new`` is False when the clipped rotation was evaluated before (no env step)."""
        a = _clip(self.env, angles_rad)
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


def _next_start(rec: _Recorder, used: list[np.ndarray], centre, half, min_dist: float) -> np.ndarray:
    """The best warm-start point not used yet and at least ``min_dist`` (normalised units) from every start
    and run best so far; failing that the best unused one; failing that the best rotation so far."""
    warm = sorted((r for r in rec.rows if r["method"] == "warm_start"), key=lambda r: (-r["value"], r["index"]))
    pts = [(np.radians([r["roll_deg"], r["pitch_deg"], r["yaw_deg"]]) - centre) / half for r in warm]
    unused = [u for u in pts if all(np.linalg.norm(u - v) > 1e-12 for v in used)]
    for u in unused:
        if all(np.linalg.norm(u - v) >= min_dist for v in used):
            return u
    if unused:
        return unused[0]
    best = max((r for r in rec.rows if r["method"] in SEARCH_METHODS), key=lambda r: (r["value"], -r["index"]))
    return (np.radians([best["roll_deg"], best["pitch_deg"], best["yaw_deg"]]) - centre) / half


def _tell(es, U: list, fit: list[float]) -> bool:
    """``es.tell(U, fit)``; False when cma refuses a flat start (``cma.BoundPenalty`` raises ValueError when no
    generation told so far had any spread of fitness values, e.g. every view invalid, worth ``invalid_value``):
    the run then ends and CMA-ES restarts from the next warm-start point."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # cma's median of its empty history, on a flat start
            es.tell(U, fit)
    except ValueError as e:
        if "no feasible solution sampled" not in str(e):
            raise
        return False
    return True


def _cma_refine(rec: _Recorder, cfg: SearchConfig, lo: np.ndarray, hi: np.ndarray, n_evals: int) -> dict:
    """CMA-ES (maximising) in normalised coordinates u = (a - centre) / half_range in [-1, 1]^3, restarted
    from the next-best distinct warm-start point when a run stops, stalls or stops improving."""
    import cma

    centre, half = (lo + hi) / 2, (hi - lo) / 2
    sigma0 = 2.0 * float(cfg.cma_sigma0_frac)
    spent, restart, generations = 0, 0, 0
    handler = cma.BoundPenalty if cfg.cma_boundary == "penalty" else cma.BoundTransform
    used: list[np.ndarray] = []
    runs = []
    max_generations = 50 * cfg.budget + 50  # a hard stop; never reached in practice
    while spent < n_evals and generations < max_generations:
        u0 = np.clip(_next_start(rec, used, centre, half, sigma0), -1.0, 1.0)
        used.append(u0)
        opts = {"bounds": [[-1.0] * 3, [1.0] * 3], "BoundaryHandler": handler, "verbose": -9,
                "seed": int(np.random.SeedSequence([int(cfg.seed), 1, restart]).generate_state(1)[0] % (2**31 - 2)) + 1,
                "maxfevals": 10 * n_evals + 100}
        if cfg.cma_popsize is not None:
            opts["popsize"] = int(cfg.cma_popsize)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma warns when x0 lies on a bound
            es = cma.CMAEvolutionStrategy(u0.tolist(), sigma0, opts)
        stall, since_best, run_best, run_best_u, reason, run_spent = 0, 0, -np.inf, u0, "budget", 0
        while spent < n_evals and generations < max_generations:
            if es.stop():
                reason = ",".join(sorted(es.stop()))
                break
            U = es.ask()
            fit, new_count, improved = [], 0, False
            for u in U:
                if spent >= n_evals:
                    break
                u = np.asarray(u, dtype=np.float64)  # on a bound: exactly the bound (centre + half may be 1 ulp off)
                a = np.where(u >= 1.0, hi, np.where(u <= -1.0, lo, centre + u * half))
                v, new = rec(a, "cma", restart=restart, generation=es.countiter)
                spent += int(new)
                run_spent += int(new)
                new_count += int(new)
                if v > run_best:
                    run_best, run_best_u, improved = v, (a - centre) / half, True
                fit.append(-v)  # cma minimises
            generations += 1
            if len(fit) < len(U):
                break  # budget spent mid-generation
            if not _tell(es, U, fit):
                reason = "flat"
                break
            stall = 0 if new_count else stall + 1
            since_best = 0 if improved else since_best + 1
            if stall >= cfg.cma_stall_generations:
                reason = "stall"
                break
            if cfg.cma_patience and since_best >= cfg.cma_patience:
                reason = "patience"
                break
        used.append(run_best_u)
        runs.append({"start_deg": np.degrees(centre + u0 * half).round(4).tolist(), "best": float(run_best),
                     "evaluations": run_spent, "generations_told": int(es.countiter), "stop": reason})
        restart += 1
    return {"restarts": restart, "generations": generations, "runs": runs}


def _best(df: pd.DataFrame, methods) -> dict | None:
    d = df[df["method"].isin(methods)]
    if not len(d):
        return None
    r = d.loc[d["value"].idxmax()]  # first of equal maxima: the earliest evaluation
    return {"roll_deg": float(r["roll_deg"]), "pitch_deg": float(r["pitch_deg"]), "yaw_deg": float(r["yaw_deg"]),
            "value": float(r["value"]), "n_valid": int(r["n_valid"]), "method": str(r["method"]),
            "index": int(r["index"])}


def _landscape(rec: _Recorder, worst_rad: np.ndarray, lo: np.ndarray, hi: np.ndarray, g: int) -> list[dict]:
    slices = []
    for i, j in ((0, 1), (0, 2), (1, 2)):
        xs, ys = np.linspace(lo[i], hi[i], g), np.linspace(lo[j], hi[j], g)
        Z = np.zeros((g, g))
        for iy, y in enumerate(ys):
            for ix, x in enumerate(xs):
                a = worst_rad.copy()
                a[i], a[j] = x, y
                Z[iy, ix] = rec(a, "landscape")[0]
        slices.append({"axes": (i, j), "x_deg": np.degrees(xs), "y_deg": np.degrees(ys), "Z": Z})
    return slices


def plot_landscape(slices: list[dict], trace: pd.DataFrame, worst_deg: np.ndarray, lo_deg, hi_deg, metric: str,
                   path: Path, title: str = "") -> Path:
    """Three panels (roll-pitch, roll-yaw, pitch-yaw) through the worst rotation: the metric on the slice
    grid (when computed), the evaluated rotations projected on the plane, the worst marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15.0, 4.9), layout="constrained")
    axs = fig.subplots(1, 3)
    pts = trace[trace["method"] != "landscape"]
    zs = [s["Z"] for s in slices]
    vals = [float(z.min()) for z in zs] + [float(z.max()) for z in zs] + trace["value"].astype(float).tolist()
    vmin, vmax = (min(vals), max(vals)) if vals else (0.0, 1.0)
    if vmax <= vmin:
        vmax = vmin + 1e-9
    cols = ("roll_deg", "pitch_deg", "yaw_deg")
    styles = {"warm_start": ("s", "tab:cyan", "warm start"), "cma": ("o", "lime", "CMA-ES"),
              "random": ("^", "white", "random"), "grid": ("D", "tab:blue", "grid")}
    mappable = None
    for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        ax = axs[k]
        ax.set_facecolor("0.85")
        if slices:
            s = slices[k]
            mappable = ax.pcolormesh(s["x_deg"], s["y_deg"], s["Z"], shading="nearest", cmap="magma", vmin=vmin,
                                     vmax=vmax)
        for m, (mk, colour, label) in styles.items():
            d = pts[pts["method"] == m]
            if len(d):
                fill = ({"c": d["value"], "cmap": "magma", "vmin": vmin, "vmax": vmax} if not slices
                        else {"facecolors": "none"})  # without slices the points carry the values
                sc = ax.scatter(d[cols[i]], d[cols[j]], marker=mk, s=20 if slices else 28, edgecolors=colour,
                                linewidths=0.9, label=f"{label} ({len(d)})", **fill)
                if not slices:
                    mappable = sc
        ax.scatter([worst_deg[i]], [worst_deg[j]], marker="*", s=300, c="gold", edgecolors="black", linewidths=0.9,
                   label="worst", zorder=5)
        fixed = [a for a in range(3) if a not in (i, j)][0]
        ax.set_xlim(lo_deg[i] - 1.5, hi_deg[i] + 1.5)
        ax.set_ylim(lo_deg[j] - 1.5, hi_deg[j] + 1.5)
        ax.set_xlabel(f"{AXES[i]} (deg)")
        ax.set_ylabel(f"{AXES[j]} (deg)")
        ax.set_title(f"{AXES[i]}-{AXES[j]} slice at {AXES[fixed]} = {worst_deg[fixed]:+.1f} deg"
                     + ("" if slices else " (evaluations only)"), fontsize=9)
    fig.legend(*axs[0].get_legend_handles_labels(), loc="outside lower center", ncol=5, fontsize=8, facecolor="0.6")
    if mappable is None:  # nothing but the worst point to show
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        mappable = ScalarMappable(Normalize(vmin, vmax), cmap="magma")
    fig.colorbar(mappable, ax=list(axs), label=f"{metric} (slice grid; points: evaluations)", shrink=0.95)
    fig.suptitle(title or f"worst-angle search: {metric}", fontsize=9)
    fig.savefig(path, dpi=110)
    return path


def run_search(cfg: SearchConfig, out_dir: str | Path | None = None, progress: bool = True) -> SearchResult:
    """Warm start + CMA-ES for the rotation maximising ``cfg.metric``, with same-budget baselines; writes
    ``worst.json``, ``trace.parquet``/``trace.csv`` and ``landscape.png`` into ``out_dir`` when given."""
    if out_dir is not None:
        check_output_dir(out_dir)  # before the search runs: its results must have somewhere to go
    n_land = 3 * cfg.landscape_grid ** 2 if out_dir is not None else 0
    total = cfg.budget * (1 + int(cfg.random_baseline) + int(cfg.grid_baseline)) + n_land
    env = gym.make(rotenv.ENV_ID, **cfg.env_kwargs)
    np_state = np.random.get_state()  # cma seeds numpy's global generator; leave it as found
    bar = tqdm(total=total, desc="search", unit="view", disable=not progress, dynamic_ncols=True)
    try:
        env.reset(seed=int(cfg.episode_seed))
        lo, hi = _bounds(env)
        note = cfg.warm_start_note(lo, hi)
        if note and (cfg.warm_start == "grid" or cfg.n_warm < N_CORNERS):  # the corners are not used
            warnings.warn(note, stacklevel=2)
        rec = _Recorder(env, cfg, bar)
        # 1. warm start
        bar.set_description("search: warm start")
        warm, sources = warm_start_points(cfg, lo, hi)
        spent = 0
        for a, src in zip(warm, sources):
            spent += int(rec(a, "warm_start", source=src)[1])
        # 2. CMA-ES
        bar.set_description("search: CMA-ES")
        cma_info = _cma_refine(rec, cfg, lo, hi, cfg.budget - spent) if cfg.budget > spent else {"restarts": 0}
        # 3. baselines
        if cfg.random_baseline:
            bar.set_description("search: random baseline")
            for a in random_points(cfg.budget, lo, hi, cfg.seed):
                rec(a, "random")
        if cfg.grid_baseline:
            bar.set_description("search: grid baseline")
            for a in grid_points(cfg.budget, lo, hi):
                rec(a, "grid")
        df = rec.frame()
        worst = _best(df, SEARCH_METHODS)
        worst_rad = np.radians([worst["roll_deg"], worst["pitch_deg"], worst["yaw_deg"]])
        # 4. landscape
        slices = []
        if n_land:
            bar.set_description("search: landscape")
            slices = _landscape(rec, worst_rad, lo, hi, cfg.landscape_grid)
            df = rec.frame()
    finally:
        bar.close()
        env.close()
        np.random.set_state(np_state)

    rand, grid = _best(df, ["random"]), _best(df, ["grid"])
    any_best = _best(df, list(METHODS))
    land = _best(df, ["landscape"])
    n_eval = {m: int((df["method"] == m).sum()) for m in METHODS}
    sources = df.loc[df["method"] == "warm_start", "source"].value_counts()
    kw = cfg.env_kwargs
    summary = {
        "metric": cfg.metric,
        "reward_term": kw.get("reward", "icp_c_deg") if cfg.metric == "reward" else None,
        "roll_deg": worst["roll_deg"], "pitch_deg": worst["pitch_deg"], "yaw_deg": worst["yaw_deg"],
        "value": worst["value"], "n_valid": worst["n_valid"], "found_by": worst["method"],
        "random_best": rand, "random_best_value": rand["value"] if rand else None,
        "grid_best": grid, "grid_best_value": grid["value"] if grid else None,
        "grid_shape": list(grid_shape(cfg.budget, lo, hi)) if cfg.grid_baseline else None,
        "worst_any_method": any_best,
        "landscape_best": land,
        "budget": cfg.budget, "evaluations": n_eval,
        "search_evaluations": n_eval["warm_start"] + n_eval["cma"],
        "baseline_evaluations": {"random": n_eval["random"], "grid": n_eval["grid"]},
        "landscape_evaluations": n_eval["landscape"],
        "env_steps": len(rec.cache),
        "warm_start": {"kind": cfg.warm_start, "points_requested": cfg.n_warm_requested, "points": cfg.n_warm,
                       "corners": int(sources.get("corner", 0)), "sobol": int(sources.get("sobol", 0)),
                       "grid": int(sources.get("grid", 0)), "note": note},
        "cache_hits": rec.cache_hits, "cma": cma_info,
        "bounds_deg": {"low": np.degrees(lo).tolist(), "high": np.degrees(hi).tolist()},
        "scene": kw.get("scene", "tabletop"), "episode_seed": cfg.episode_seed, "seed": cfg.seed,
        "invalid_value": cfg.invalid_value, "min_valid": cfg.min_valid,
        "config": json.loads(json.dumps(asdict(cfg), default=list)),
        "rotenv_version": rotenv.__version__,
    }
    res = SearchResult(metric=cfg.metric, worst_deg=np.degrees(worst_rad), value=worst["value"],
                       n_valid=worst["n_valid"],
                       random_best_deg=np.array([rand[c] for c in ("roll_deg", "pitch_deg", "yaw_deg")]) if rand else None,
                       random_best_value=rand["value"] if rand else None,
                       grid_best_deg=np.array([grid[c] for c in ("roll_deg", "pitch_deg", "yaw_deg")]) if grid else None,
                       grid_best_value=grid["value"] if grid else None, trace=df, summary=summary,
                       worst_any=any_best)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"worst": out / "worst.json", "trace_parquet": out / "trace.parquet", "trace_csv": out / "trace.csv",
                 "landscape": out / "landscape.png"}
        write_json(paths["worst"], summary)
        df.to_parquet(paths["trace_parquet"], index=False)
        df.to_csv(paths["trace_csv"], index=False)
        pipe = ", ".join(f"{k}={v}" for k, v in kw.items() if k not in ("width", "height"))
        title = (f"worst {cfg.metric} = {worst['value']:.3g} at (roll, pitch, yaw) = ({worst['roll_deg']:+.1f}, "
                 f"{worst['pitch_deg']:+.1f}, {worst['yaw_deg']:+.1f}) deg; random best "
                 f"{rand['value'] if rand else float('nan'):.3g}" + (f", grid best {grid['value']:.3g}" if grid else "")
                 + (f"; worst of any evaluation {any_best['value']:.3g} ({any_best['method']})"
                    if any_best["value"] > worst["value"] else "")
                 + f"\n{pipe or 'default pipeline'}; episode seed {cfg.episode_seed}, budget {cfg.budget} "
                 f"(+ {n_eval['landscape']} landscape evaluations)")
        plot_landscape(slices, df, res.worst_deg, np.degrees(lo), np.degrees(hi), cfg.metric, paths["landscape"], title)
        res.paths = paths
    return res


def _rpy(d: dict) -> str:
    return f"roll {d['roll_deg']:+.2f}, pitch {d['pitch_deg']:+.2f}, yaw {d['yaw_deg']:+.2f} deg"


def format_result(res: SearchResult, out: str | Path) -> str:
    """What ``rotenv search`` prints: the worst of every evaluation first (and the method that found it, as
    trace.parquet's ``method`` names it), then the search's own worst, the baselines, the landscape, and how
    the evaluations split."""
    s = res.summary
    ev, ws = s["evaluations"], s["warm_start"]
    lines = [f"\nrotenv search ({s['metric']}, budget {s['budget']}) wrote {out}/ worst.json, trace.parquet, "
             "landscape.png"]
    anyw = s["worst_any_method"]
    lines.append(f"  worst of any evaluation: {anyw['value']:.3f} at {_rpy(anyw)}, found by {anyw['method']}")
    lines.append(f"  search (warm start + CMA-ES, {s['search_evaluations']} evaluations = the budget): "
                 f"{s['value']:.3f} at {_rpy(s)}, found by {s['found_by']}")
    if s["random_best"] is not None:
        lines.append(f"  random search (same budget, {ev['random']} evaluations) best: {s['random_best_value']:.3f}")
    if s["grid_best"] is not None:
        lines.append(f"  grid ({'x'.join(map(str, s['grid_shape']))}, {ev['grid']} evaluations) best: "
                     f"{s['grid_best_value']:.3f}")
    if s["landscape_evaluations"]:
        lines.append(f"  landscape slices ({s['landscape_evaluations']} evaluations, not in the budget) best: "
                     f"{s['landscape_best']['value']:.3f}")
    lines.append(f"  warm start: {ws['points']} point{'s' if ws['points'] != 1 else ''} ({ws['corners']} corners, "
                 f"{ws['sobol']} Sobol, "
                 f"{ws['grid']} grid); {ev['cma']} CMA-ES evaluations; {s['env_steps']} distinct views rendered "
                 f"in all")
    if ws["note"]:
        lines.append(f"  note: {ws['note']}")
    return "\n".join(lines)
