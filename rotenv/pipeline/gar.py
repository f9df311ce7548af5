"""Gravity-Aware Refinement (GAR): rotation-only, per-object post-hoc refinement (docs/metrics.md).

For one object with canonical points ``C`` (N, 3) (canonical frame: bounding-box centred, +Z upright, inside
[-0.5, 0.5]^3), layout ``(R, t, s)`` (rotation camera <- canonical, translation in metres in the camera frame,
isotropic scale in metres) and its observed masked point-map segment ``Y`` (M, 3) in the camera frame
(metres), GAR keeps ``t`` and ``s`` and minimises over rotations ``R'``::

    L(R') = CD(s R' C + t, Y) / L_diag(Y) + lambda_grav * (1 - (u'^T g)^2),   u' = R' e_z,

where ``CD`` is the symmetric Chamfer distance of :func:`rotenv.metrics.pointcloud.chamfer_distance` (the
average of the two directed means of nearest-neighbour Euclidean, not squared, distances), ``L_diag(Y)`` the
length of the axis-aligned bounding-box diagonal of ``Y`` (metres) and ``g`` the unit gravity direction in the
camera frame (``g_a = R_a g_0``). The gravity term only asks the upright axis to be *parallel* to gravity:
``u' = g`` and ``u' = -g`` both cost zero, as in the paper.

Where this differs from the paper (arXiv 2606.22987, "Gravity-Aware Refinement"), chosen
deliberately:

* The paper writes row vectors, ``X_hat = s (C R_hat) + t``; rotenv uses column vectors (docs/conventions.md),
  ``X = s R C + t``, i.e. with points as rows ``X = s * C @ R.T + t``. The paper's ``R_hat`` is our ``R.T``.
* The paper's loss averages un-normalised CD over all objects plus ``lambda`` times the mean gravity term.
  With ``t`` and ``s`` fixed the objects decouple, so GAR solves one object at a time, and divides CD by
  ``L_diag(Y)`` so that one ``lambda_grav`` fits objects of any size.

Solver (no autograd), in :func:`refine_rotation`:

1. Subsample with a fixed seed: up to ``n_tree_points`` of ``s C`` and of ``Y - t`` go into two KD-trees
   (pykdtree),
   built once (a rotation preserves distances, so data->model neighbours are found by rotating ``Y - t``
   into the canonical axes instead of rebuilding a tree on the moving model); ``n_points`` of each are the
   query points whose nearest-neighbour distances are averaged.
2. The nearest-neighbour distance is replaced by a *soft* minimum over the ``soft_neighbours`` (8) nearest
   points, ``-h log sum_j exp(-d_j / h)``, with ``h`` a quarter (``soft_scale``) of the target cloud's mean
   point spacing. Why: the hard minimum switches neighbour as the model turns, which puts ripples into the
   loss at the scale of the point spacing (a few 1e-6 on losses of 0.07-0.1); along the turn about gravity,
   which the loss barely constrains, they are as deep as the bowl within a degree of its bottom and make
   local minima about a degree apart. Which one a solver stopped in then hung on its path, so a float32
   rounding of the inputs moved the result by up to 20 deg (docs/metrics.md, "GAR stability"). The soft
   minimum is smooth at that scale, lies within ``h log k`` (~0.5 of the point spacing) below the hard
   one, and ``soft_neighbours=1`` gives the hard minimum back (the exact subsampled Chamfer distance).
3. Gauss-Newton on SO(3) with the left perturbation ``R' = Exp(w) R``: softmax-weighted neighbour pairs
   both ways, IRLS weights ``~ 1 / distance`` so that weighted squared distances stand for the non-squared
   means, and the gravity residual ``sqrt(lambda) (u' x g)``, whose squared norm is ``lambda (1 - (u'^T g)^2)``.
4. Each iteration tries the full Gauss-Newton step (at most ``_MAX_STEP_RAD``) and halves it until the
   subsampled objective decreases; no state but R is carried between iterations. It runs to convergence:
   until the full step turns by less than ``xtol_rad`` or promises less than ``ftol`` of the loss, so
   where it stops is the minimum of the basin it starts in, not a point its path happened to reach.
   The returned rotation is never worse than the start on the subsampled objective.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pykdtree.kdtree import KDTree

from rotenv import so3
from rotenv.errors import InvalidConfigError, RotenvInputError
from rotenv.metrics.pointcloud import bbox_diagonal, chamfer_distance, subsample

__all__ = ["GARConfig", "GARResult", "gar_loss", "refine_rotation"]

#: How far the gravity cue may be from unit length, | |g| - 1 |, to count as valid.
_UNIT_TOL = 1e-3
#: Largest rotation (radians, ~11 deg) of one step; guards directions the data barely constrains (symmetric
#: shapes) and keeps the solver in the basin it starts in.
_MAX_STEP_RAD = 0.2
_EYE3 = np.eye(3)
#: Points over which a cloud's mean point spacing (the soft minimum's temperature scale) is measured.
_SPACING_POINTS = 512


class _NearestNeighbours:
    """Exact k-nearest-neighbour queries into a fixed (n, 3) float64 cloud, by pykdtree's KD-tree (OpenMP
    queries over ``OMP_NUM_THREADS`` threads). On GAR's sizes (512 queries into 500-1500 points) it gives the
    same neighbours and distances as open3d's nanoflann search (``open3d.core.nns``) at about the same query
    time and builds its tree ~4x faster (docs/performance.md)."""

    def __init__(self, points: np.ndarray) -> None:
        self._points = np.ascontiguousarray(points, np.float64)
        self._tree = KDTree(self._points, leafsize=32)  # 32: the fastest of 16-64 on GAR's sizes

    def query(self, queries: np.ndarray, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """(distances, indices) of each query row's k nearest points, nearest first: shape (m,) for k = 1,
        else (m, min(k, number of points))."""
        return self._tree.query(np.ascontiguousarray(queries, np.float64), k=min(int(k), len(self._points)))

    def spacing(self) -> float:
        """Mean distance (metres) from a point of the cloud to its nearest other point, over at most
        ``_SPACING_POINTS`` points (fixed seed); 0 for a single point."""
        if len(self._points) < 2:
            return 0.0
        d, _ = self._tree.query(subsample(self._points, _SPACING_POINTS, seed=0), k=2)
        return float(d[:, 1].mean())


@dataclass(frozen=True)
class GARConfig:
    """Settings of :func:`refine_rotation`; validated on construction (``ValueError`` naming the field).

    Attributes:
        lambda_grav: weight (dimensionless, >= 0) of the gravity term ``1 - (u'^T g)^2``. The paper gives no
            value; default 0.5, from measurements on 24 objects (bumped boxes, mugs, blobs; full views, and
            partial camera-facing views with 1 mm noise; upright objects, starts 10-15 deg off):

            * scale: rotating an object by ``theta`` raises ``CD / L_diag`` by about ``0.04 theta``
              (0.0027 at 5 deg, 0.007 at 10 deg), while a tilt costs ``lambda sin(theta)^2`` (0.0038 at
              5 deg for 0.5): gravity outweighs the point map for tilts beyond about 4 deg, the point map
              decides smaller ones and the yaw about gravity, which gravity cannot fix;
            * benefit with a correct gravity cue, partial views: median rotation error after GAR 1.05 deg
              at lambda 0, 0.69 at 0.25, 0.51 at 0.5, 0.44 at 1, 0.38 at 4;
            * cost with a cue 3 deg off (full views): the result's tilt error is 1.0 deg at 0.25, 1.5 at
              0.5, 2.1 at 1, 2.7 at 4.

            0.5 takes about 80% of the attainable gain while inheriting about half of a gravity error
            (single-image estimators such as GeoCalib are off by 1-3 deg); raise it when the cue is exact
            (the paper's ground-truth gravity) and the point map poor, lower it for estimated gravity.
        n_points: query points drawn from each of ``C`` and ``Y`` (at most; without replacement, fixed
            seed); the time grows about linearly with it. Another sample is another estimate of the
            Chamfer means, so single objects move between nearby minima: on the sweep in docs/metrics.md
            2048 points moved ``gar_icp_c_deg`` by a median 1.2 deg from 512 on ``geometric`` (0.11 on
            ``oracle``), 256 two to three times more, while the median over the sweep agreed within 0.11
            deg (512 vs 2048).
        n_tree_points: points of each cloud kept in the KD-trees (the nearest-neighbour targets). More
            targets than query points make each directed mean an unbiased, low-noise estimate of the full
            one (with 512-point trees instead, the spread above roughly doubles); the cap only bounds the
            cost for very large clouds.
        max_iters: most evaluations of a trial step (accepted or rejected); 0 returns the start. 60: on
            the 246 refinements of the sweep in docs/metrics.md ("GAR stability") the median took 16 and
            the 90th percentile 38; 10 reached the cap (still within 0.005 deg under float32 rounding).
        ftol: stop when the full Gauss-Newton step promises a decrease below ``ftol * |loss|``. Tiny on
            purpose: the loss is flat along the turn about gravity (it rises ~5e-6 within 1 deg), so a
            relative tolerance such as 1e-4 (the old default) stops anywhere in that valley.
        xtol_rad: stop when the full Gauss-Newton step turns by at most this angle (radians; 2e-5 is
            0.001 deg), or when no step longer than it along the Gauss-Newton direction decreases the loss.
        irls_eps: floor of a pair's distance in the IRLS weight, relative to ``L_diag(Y)``; keeps the
            weights finite where points coincide.
        seed: seed of the subsampling (fixed, so a refinement is deterministic).
        soft_neighbours: neighbours k over which the soft minimum of each query's distances is taken
            (int >= 1); 1 is the hard nearest-neighbour distance, i.e. the exact subsampled Chamfer loss.
        soft_scale: the soft minimum's temperature ``h`` as a fraction of the target cloud's mean point
            spacing (>= 0; 0 is the hard minimum). At 0.25 the 8th neighbour's weight averages 0.014, so
            the neighbour set changing leaves only small kinks; at 0.5 they were larger and stopped the
            solver early (float32 changes up to 0.13 deg on 123 GAR calls of a sweep; 0.25: <= 0.001 deg).
    """

    lambda_grav: float = 0.5
    n_points: int = 512
    n_tree_points: int = 4096
    max_iters: int = 60
    ftol: float = 1e-10
    xtol_rad: float = 2e-5
    irls_eps: float = 1e-6
    seed: int = 0
    soft_neighbours: int = 8
    soft_scale: float = 0.25

    def __post_init__(self) -> None:
        for name in ("lambda_grav", "ftol", "xtol_rad", "irls_eps", "soft_scale"):
            v = getattr(self, name)
            ok = not isinstance(v, bool) and isinstance(v, (int, float, np.floating, np.integer))
            if not ok or not np.isfinite(v) or v < 0 or (name == "irls_eps" and v == 0):
                bound = "> 0" if name == "irls_eps" else ">= 0"
                raise InvalidConfigError(f"GARConfig.{name} must be a finite number {bound}, got {v!r}")
        for name, lo in (("n_points", 1), ("n_tree_points", 1), ("max_iters", 0), ("seed", 0), ("soft_neighbours", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise InvalidConfigError(f"GARConfig.{name} must be an int >= {lo}, got {v!r}")


@dataclass(frozen=True)
class GARResult:
    """Outcome of :func:`refine_rotation`.

    Attributes:
        R: (3, 3) float64 refined rotation, camera <- canonical (``X = s R C + t``).
        loss_init: the solver's objective (dimensionless) at the starting rotation: the GAR loss on its
            subsampled points with soft-minimum distances; with ``soft_neighbours=1`` and neither cloud
            above ``n_points`` points, the exact :func:`gar_loss`.
        loss_final: the same loss of ``R``; always ``<= loss_init``.
        iterations: trial steps evaluated (accepted and rejected), ``<= max_iters``.
    """

    R: np.ndarray
    loss_init: float
    loss_final: float
    iterations: int


def _as_points(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 1:
        raise RotenvInputError(f"{name} must have shape (K, 3) with K >= 1, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise RotenvInputError(f"{name} (shape {a.shape}) contains non-finite values")
    return a


def _validate(R, t, s, C, Y, g) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """Check shapes, finiteness and ranges; return float64 copies (g normalised to unit length)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise RotenvInputError(f"R must have shape (3, 3), got shape {R.shape}")
    if not np.isfinite(R).all():
        raise RotenvInputError("R contains non-finite values")
    if not so3.is_rotation(R):
        raise RotenvInputError(
            f"R must be a rotation (R^T R = I within {so3.ROTATION_TOL}, det +1), got max|R^T R - I| = "
            f"{so3.orthonormality_error(R):.3g}, det = {np.linalg.det(R):.6g}"
        )
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (3,) or not np.isfinite(t).all():
        raise RotenvInputError(f"t must be a finite vector of shape (3,), got shape {t.shape}")
    s_arr = np.asarray(s, dtype=np.float64)
    if s_arr.shape != () or not np.isfinite(s_arr) or s_arr <= 0:
        raise RotenvInputError(f"s must be a finite positive scalar (metres), got {s!r} with shape {s_arr.shape}")
    g = np.asarray(g, dtype=np.float64)
    if g.shape != (3,) or not np.isfinite(g).all():
        raise RotenvInputError(f"g must be a finite vector of shape (3,), got shape {g.shape}")
    g_norm = float(np.linalg.norm(g))
    if abs(g_norm - 1.0) > _UNIT_TOL:
        raise RotenvInputError(f"g must be a unit direction (|g| = 1 within {_UNIT_TOL}), got |g| = {g_norm:.6g}")
    C = _as_points("C", C)
    Y = _as_points("Y", Y)
    return R, t, float(s_arr), C, Y, g / g_norm


def _gravity_term(R: np.ndarray, g: np.ndarray) -> float:
    c = float(R[:, 2] @ g)
    return 1.0 - c * c


def gar_loss(
    R: np.ndarray, t: np.ndarray, s: float, C: np.ndarray, Y: np.ndarray, g: np.ndarray, lambda_grav: float
) -> float:
    """Exact GAR objective on all given points (no subsampling).

    ``CD(s R C + t, Y) / L_diag(Y) + lambda_grav * (1 - ((R e_z)^T g)^2)``, with CD from
    :func:`rotenv.metrics.pointcloud.chamfer_distance` and L_diag from
    :func:`rotenv.metrics.pointcloud.bbox_diagonal`.

    Args:
        R: (3, 3) rotation, camera <- canonical.
        t: (3,) translation, camera frame, metres.
        s: isotropic scale, metres (the object's largest extent).
        C: (N, 3) canonical points (canonical frame, unitless, inside [-0.5, 0.5]^3).
        Y: (M, 3) observed points, camera frame, metres; its bounding box must not be a single point.
        g: (3,) unit gravity direction, camera frame (|g| = 1 within 1e-3; normalised).
        lambda_grav: weight of the gravity term, >= 0.

    Returns:
        The dimensionless loss.
    """
    R, t, s, C, Y, g = _validate(R, t, s, C, Y, g)
    if not np.isfinite(lambda_grav) or lambda_grav < 0:
        raise RotenvInputError(f"lambda_grav must be a finite number >= 0, got {lambda_grav!r}")
    diag = bbox_diagonal(Y)
    if diag <= 0:
        raise RotenvInputError(f"Y (shape {Y.shape}) has a zero bounding-box diagonal; the loss is undefined")
    X = s * C @ R.T + t
    return float(chamfer_distance(X, Y) / diag + lambda_grav * _gravity_term(R, g))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (K, 3) arrays (np.cross has a large fixed overhead)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    out = np.empty_like(a)
    np.subtract(a1 * b2, a2 * b1, out=out[:, 0])
    np.subtract(a2 * b0, a0 * b2, out=out[:, 1])
    np.subtract(a0 * b1, a1 * b0, out=out[:, 2])
    return out


class _Problem:
    """The subsampled, smoothed objective of one object, in camera axes with the origin at ``t``.

    Trees hold up to ``n_tree_points`` of ``s C`` (canonical axes) and of ``Y - t``; the loss averages the
    two directed means, each over ``n_points`` query points, of the *soft* nearest-neighbour distance to the
    other cloud's tree points (:meth:`_soft_min`), so each directed mean estimates the full one.
    Model->data neighbours: the tree on ``Y - t`` queried with ``R (s C_q)``. Data->model neighbours: the
    tree on ``s C`` queried with ``R^T (Y_q - t)``, which has the same distances as querying the rotated model.
    """

    def __init__(self, t, s, C, Y, g, diag: float, cfg: GARConfig) -> None:
        self.Pc_tree = s * subsample(C, cfg.n_tree_points, seed=cfg.seed)
        self.Q_tree = subsample(Y, cfg.n_tree_points, seed=cfg.seed + 1) - t
        self.tree_P = _NearestNeighbours(self.Pc_tree)
        self.tree_Q = _NearestNeighbours(self.Q_tree)
        self.Pc = subsample(self.Pc_tree, cfg.n_points, seed=cfg.seed + 2)
        self.Q = subsample(self.Q_tree, cfg.n_points, seed=cfg.seed + 3)
        self.g, self.lam, self.diag = g, float(cfg.lambda_grav), diag
        self.eps = cfg.irls_eps * diag
        self.k = int(cfg.soft_neighbours)
        # temperatures (metres): a fraction of each target cloud's own point spacing, which sets the scale of
        # the ripples that nearest-neighbour switching puts into the loss; 0 -> the hard minimum
        self.h_Q = cfg.soft_scale * self.tree_Q.spacing() if self.k > 1 else 0.0
        self.h_P = cfg.soft_scale * self.tree_P.spacing() if self.k > 1 else 0.0
        n1, n2 = len(self.Pc), len(self.Q)
        # weight c of each query in the loss: half of a mean over its direction, divided by L_diag
        self.c = np.concatenate([np.full(n1, 0.5 / (n1 * diag)), np.full(n2, 0.5 / (n2 * diag))])

    @staticmethod
    def _soft_min(d: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Soft minimum ``-h log sum_j exp(-d_j / h)`` of each row of ``d`` (m, k) (sorted ascending, as
        KD-tree queries return them) and its softmax weights (m, k); the hard minimum when ``h == 0``."""
        if h <= 0 or d.shape[1] == 1:
            w = np.zeros_like(d)
            w[:, 0] = 1.0
            return d[:, 0], w
        e = np.exp((d[:, :1] - d) / h)
        S = e.sum(axis=1)
        return d[:, 0] - h * np.log(S), e / S[:, None]

    def evaluate(self, R: np.ndarray) -> tuple[float, tuple]:
        """Exact subsampled (smoothed) loss of R, and the state to linearise at R."""
        P = self.Pc @ R.T
        d1, i1 = (a.reshape(len(P), -1) for a in self.tree_Q.query(P, self.k))
        d2, i2 = (a.reshape(len(self.Q), -1) for a in self.tree_P.query(self.Q @ R, self.k))
        s1, w1 = self._soft_min(d1, self.h_Q)
        s2, w2 = self._soft_min(d2, self.h_P)
        loss = 0.5 * (s1.mean() + s2.mean()) / self.diag + self.lam * _gravity_term(R, self.g)
        return float(loss), (R, P, d1, i1, w1, d2, i2, w2)

    def _directions(self, offsets: np.ndarray, d: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Softmax-weighted unit offsets (m, 3) and weighted mean distances (m,) of each query."""
        rho = np.maximum(d, self.eps)
        v = np.einsum("mk,mkc->mc", w / rho, offsets)
        return v, np.einsum("mk,mk->m", w, rho)

    def linearise(self, state: tuple) -> tuple[np.ndarray, np.ndarray]:
        """Gradient (3,) and IRLS Gauss-Newton matrix (3, 3) for the left perturbation ``R' = Exp(w) R``.

        A matched pair (model point p about t, offset r = x - y, distance rho = |r|) contributes
        ``c rho(w)`` with ``r(w) = r - p x w`` to first order, so its gradient is ``c p x r / rho``; a soft
        minimum's gradient is the softmax-weighted sum over its neighbours, ``q = p x v`` with
        ``v = sum_j w_j r_j / rho_j`` (for data->model pairs ``p_j = y + r_j``, so ``p_j x r_j = y x r_j``).
        IRLS writes ``c rho = a rho^2`` with ``a = c / rho``; Gauss-Newton on the residual ``sqrt(a) rho``
        gives ``H = sum a q q^T``, with rho the query's weighted mean distance. The weights are floored at
        the mean distance, ``a = c / max(rho, mean rho)``: pairs that nearly coincide would otherwise make H
        far too stiff (the summed distances grow like |angle|, not angle^2, there). The gravity residual
        ``e = sqrt(lam) (u x g)`` with ``|e|^2 = lam (1 - (u.g)^2)`` has Jacobian
        ``sqrt(lam) (u g^T - (g.u) I)`` and adds its own Gauss-Newton terms.
        """
        R, P, d1, i1, w1, d2, i2, w2 = state
        k = d1.shape[1]
        v1, rho1 = self._directions(P[:, None, :] - self.Q_tree[i1.reshape(-1)].reshape(-1, k, 3), d1, w1)
        P2 = (self.Pc_tree[i2.reshape(-1)] @ R.T).reshape(-1, k, 3)
        v2, rho2 = self._directions(P2 - self.Q[:, None, :], d2, w2)
        q = np.concatenate([_cross(P, v1), _cross(self.Q, v2)])
        rho = np.concatenate([rho1, rho2])
        grad = self.c @ q
        a = self.c / np.maximum(rho, rho.mean())
        H = (q * a[:, None]).T @ q
        if self.lam > 0:
            u = R[:, 2]
            Jg = np.outer(u, self.g) - float(u @ self.g) * _EYE3
            grad = grad + (2.0 * self.lam) * (Jg.T @ _cross(u[None], self.g[None])[0])
            H = H + (2.0 * self.lam) * (Jg.T @ Jg)
        # a tiny ridge keeps H invertible for degenerate clouds (all points on one line through t)
        return grad, H + (1e-9 * max(float(np.trace(H)), 1e-300)) * _EYE3


def _minimise(prob: _Problem, R: np.ndarray, cfg: GARConfig) -> tuple[np.ndarray, float, float, int]:
    """Gauss-Newton with a backtracking line search from R, run to convergence; returns (R_best, loss at R,
    loss at R_best, steps tried).

    Every iteration starts from the full Gauss-Newton step (at most ``_MAX_STEP_RAD``) and halves it until
    the loss decreases; nothing is carried from one iteration to the next but R, so where it stops depends
    on the objective near the minimum, not on the path: it stops when the full step turns by at most
    ``xtol_rad`` or promises less than ``ftol`` of the loss, or when no step longer than ``xtol_rad`` along
    it decreases the loss.
    """
    loss0, state = prob.evaluate(R)
    loss = loss0
    it = 0
    while it < cfg.max_iters:
        grad, H = prob.linearise(state)
        d = -np.linalg.solve(H, grad)
        n = float(np.linalg.norm(d))
        if n <= cfg.xtol_rad or -0.5 * float(grad @ d) <= cfg.ftol * abs(loss):
            break  # converged: the full step is negligible
        if n > _MAX_STEP_RAD:
            d, n = d * (_MAX_STEP_RAD / n), _MAX_STEP_RAD
        step, accepted = 1.0, False
        while it < cfg.max_iters and step * n > cfg.xtol_rad:
            it += 1
            R_new = so3.exp(step * d) @ R
            loss_new, state_new = prob.evaluate(R_new)
            if loss_new < loss:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break  # no decrease along the step down to xtol: a minimum to within xtol
        R, loss, state = R_new, loss_new, state_new
    return R, loss0, loss, it


def refine_rotation(
    R: np.ndarray,
    t: np.ndarray,
    s: float,
    C: np.ndarray,
    Y: np.ndarray,
    g: np.ndarray,
    config: GARConfig = GARConfig(),
) -> GARResult:
    """Refine one object's rotation by GAR, keeping its translation and scale.

    Args:
        R: (3, 3) starting rotation, camera <- canonical (``X = s R C + t``).
        t: (3,) translation (camera frame, metres), kept fixed.
        s: isotropic scale (metres, the object's largest extent), kept fixed.
        C: (N, 3) canonical points (canonical frame: bbox-centred, +Z upright, inside [-0.5, 0.5]^3).
        Y: (M, 3) the object's observed masked point-map segment, camera frame, metres.
        g: (3,) unit gravity direction, camera frame (e.g. ``g_a = R_a g_0``); |g| = 1 within 1e-3.
        config: solver settings, see :class:`GARConfig`.

    Returns:
        :class:`GARResult` with the refined rotation and the subsampled loss before and after
        (``loss_final <= loss_init``). :func:`gar_loss` scores a rotation on all points.

    Raises:
        ValueError: on inputs of the wrong shape, non-finite values, a non-rotation R, a non-unit g,
            non-positive s, or Y whose bounding box is a single point.
    """
    R, t, s, C, Y, g = _validate(R, t, s, C, Y, g)
    diag = bbox_diagonal(Y)
    if diag <= 0:
        raise RotenvInputError(f"Y (shape {Y.shape}) has a zero bounding-box diagonal; the loss is undefined")
    R_best, loss0, loss, it = _minimise(_Problem(t, s, C, Y, g, diag, config), R, config)
    return GARResult(R=np.array(R_best, dtype=np.float64), loss_init=loss0, loss_final=loss, iterations=it)
