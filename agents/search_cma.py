"""CMA-ES refinement of the worst-angle search (``cma.CMAEvolutionStrategy``, seeded, maximising), restarted
from the next-best distinct warm-start point when a run stops, stalls, stops improving or starts flat (see
:mod:`rotenv.agents.search` for the method).
"""
from __future__ import annotations

import warnings

import numpy as np

from rotenv.agents.search_eval import SEARCH_METHODS, Recorder


def _next_start(rec: Recorder, used: list[np.ndarray], centre, half, min_dist: float) -> np.ndarray:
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


def cma_refine(rec: Recorder, cfg, lo: np.ndarray, hi: np.ndarray, n_evals: int) -> dict:
    """CMA-ES (maximising) in normalised coordinates u = (a - centre) / half_range in [-1, 1]^3, restarted
    from the next-best distinct warm-start point when a run stops, stalls or stops improving. ``cfg``: the
    search's :class:`~rotenv.agents.search.SearchConfig` (its budget, seed and ``cma_*`` settings)."""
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
