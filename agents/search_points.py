"""The point sets of the worst-angle search, rotations (rad) in the action box ``[lo, hi]``: the box's corners
and scrambled Sobol points (the warm start), a regular grid with its endpoints (a warm start, and the grid
baseline) and uniform random points (the random baseline).
"""
from __future__ import annotations

import itertools
import warnings

import numpy as np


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
    """(n, 3) rad: a scrambled Sobol sequence over the box, seeded."""
    from scipy.stats import qmc

    eng = qmc.Sobol(d=3, scramble=True, rng=np.random.default_rng([int(seed), 0]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "balance properties ... n=2^m": fine for a warm start
        u = eng.random(n)
    return lo + u * (hi - lo)


def corner_points(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) rad: the corners of the action box."""
    return np.array(list(itertools.product(*[(lo[i], hi[i]) for i in range(3)])), dtype=np.float64)


def random_points(n: int, lo: np.ndarray, hi: np.ndarray, seed: int) -> np.ndarray:
    """(n, 3) rad: uniform random points in the box, seeded."""
    return np.random.default_rng([int(seed), 2]).uniform(lo, hi, size=(n, 3))
