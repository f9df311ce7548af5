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
4. **Landscape** (opt-in: ``landscape_grid`` > 0, and only with ``out_dir``): three 2-D slices through the worst rotation (roll-pitch at the
   worst yaw, roll-yaw at the worst pitch, pitch-yaw at the worst roll), each a ``landscape_grid`` x
   ``landscape_grid`` grid spanning the bounds: ``3 * landscape_grid**2`` extra evaluations (the default 0
   draws none, so a search costs its budget and its baselines' only), recorded in the trace as method
   ``"landscape"``.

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

The value of one evaluation (the metric, views without enough valid objects): :mod:`rotenv.agents.search_eval`.

One env instance and one ``reset(seed=episode_seed)``: the action is the absolute rotation relative to the
reference view and the view noise is keyed by the action, so evaluations are independent of their order.

Outputs in ``out_dir``: ``worst.json``, ``trace.parquet`` and ``trace.csv`` (every evaluation) and
``landscape.png`` (the slices where computed, the evaluated rotations projected on the three planes).
"""
from __future__ import annotations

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
from rotenv.agents.search_cma import cma_refine
from rotenv.agents.search_eval import METHODS, METRICS, SEARCH_METHODS, Recorder, action_bounds
from rotenv.agents.search_plot import plot_landscape
from rotenv.agents.search_points import corner_points, grid_points, grid_shape, random_points, sobol_points
from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.io.records import check_output_dir, write_json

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
    landscape_grid: int = 0               # points per axis of each landscape slice (0: no slices; opt-in)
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


def warm_start_points(cfg: SearchConfig, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The warm start's rotations (rad) and the point set each comes from ("corner", "sobol", "grid")."""
    n = cfg.n_warm
    if cfg.warm_start == "grid":
        g = grid_points(n, lo, hi)
        return g, ["grid"] * len(g)
    corners = corner_points(lo, hi) if cfg.warm_start_corners and n >= 8 else np.zeros((0, 3))
    sob = sobol_points(n - len(corners), lo, hi, cfg.seed) if n > len(corners) else np.zeros((0, 3))
    return np.vstack([corners, sob]), ["corner"] * len(corners) + ["sobol"] * len(sob)


def _best(df: pd.DataFrame, methods) -> dict | None:
    d = df[df["method"].isin(methods)]
    if not len(d):
        return None
    r = d.loc[d["value"].idxmax()]  # first of equal maxima: the earliest evaluation
    return {"roll_deg": float(r["roll_deg"]), "pitch_deg": float(r["pitch_deg"]), "yaw_deg": float(r["yaw_deg"]),
            "value": float(r["value"]), "n_valid": int(r["n_valid"]), "method": str(r["method"]),
            "index": int(r["index"])}


def _landscape(rec: Recorder, worst_rad: np.ndarray, lo: np.ndarray, hi: np.ndarray, g: int) -> list[dict]:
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
        lo, hi = action_bounds(env)
        note = cfg.warm_start_note(lo, hi)
        if note and (cfg.warm_start == "grid" or cfg.n_warm < N_CORNERS):  # the corners are not used
            warnings.warn(note, stacklevel=2)
        rec = Recorder(env, cfg, bar)
        # 1. warm start
        bar.set_description("search: warm start")
        warm, sources = warm_start_points(cfg, lo, hi)
        spent = 0
        for a, src in zip(warm, sources):
            spent += int(rec(a, "warm_start", source=src)[1])
        # 2. CMA-ES
        bar.set_description("search: CMA-ES")
        cma_info = cma_refine(rec, cfg, lo, hi, cfg.budget - spent) if cfg.budget > spent else {"restarts": 0}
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
        # the action space holds float32 bounds: 30 deg reads 30.000000834826057; say what was set
        "bounds_deg": {"low": [round(float(x), 4) for x in np.degrees(lo)],
                       "high": [round(float(x), 4) for x in np.degrees(hi)]},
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
