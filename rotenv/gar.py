"""Gravity-Aware Refinement (GAR): rotation-only, per-object post-hoc refinement (DESIGN section 7).

For one object with canonical points ``C`` (N, 3) (canonical frame: bounding-box centred, +Z upright, inside
[-0.5, 0.5]^3), layout ``(R, t, s)`` (camera <- canonical rotation, translation in metres, isotropic scale in
metres) and its observed masked point-map segment ``Y`` (M, 3) in the camera frame (metres), GAR keeps ``t``
and ``s`` and minimises over rotations ``R'``::

    L(R') = CD(s R' C + t, Y) / L_diag(Y) + lambda_grav * (1 - (u'^T g)^2),   u' = R' e_z,

where ``CD`` is the symmetric Chamfer distance of :func:`rotenv.metrics.pointcloud.chamfer_distance` (mean of
the two directed means of nearest-neighbour Euclidean, not squared, distances), ``L_diag(Y)`` the length of
the axis-aligned bounding-box diagonal of ``Y`` (metres) and ``g`` the unit gravity direction in the camera
frame (``g_a = R_a g_0``). The gravity term only asks the upright axis to be *parallel* to gravity: both
``u' = g`` and ``u' = -g`` cost zero.

Where this differs from the paper (``paper/000_82371dc4fbaf4336.txt``, "Gravity-Aware Refinement"), chosen
deliberately:

* The paper writes row vectors, ``X_hat = s (C R_hat) + t``; rotenv uses column vectors (DESIGN section 2),
  ``X = s R C + t``, i.e. with points as rows ``X = s * C @ R.T + t``. The paper's ``R_hat`` is our ``R.T``.
* The paper's loss averages un-normalised CD over all objects plus ``lambda`` times the mean gravity term.
  Since ``t`` and ``s`` are fixed the objects decouple, so GAR solves one object at a time, and (as DESIGN
  section 7 says) divides CD by ``L_diag(Y)`` so that one ``lambda_grav`` fits objects of any size.

Solver (no autograd): subsample ``C`` and ``Y`` with a fixed seed; build one KD-tree on the observed points
and one on the scaled canonical points (rotation preserves distances, so data->model nearest neighbours are
found by rotating ``Y`` into the canonical frame instead of rebuilding a tree); then iterate
Levenberg-Marquardt on SO(3) with the left perturbation ``R' = Exp(w) R``: nearest-neighbour
correspondences in both directions, IRLS weights ``1 / |r|`` so the weighted squared residuals approximate
the non-squared mean distances, and the gravity residual ``sqrt(lambda) (u' x g)`` whose squared norm is
``lambda (1 - (u'^T g)^2)``. A step is accepted only if the exact subsampled objective decreases, so the
returned rotation is never worse than the start on that objective.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from rotenv.metrics.pointcloud import bbox_diagonal, chamfer_distance, subsample

__all__ = ["GARConfig", "GARResult", "gar_loss", "refine_rotation"]

#: Tolerance on ``|R^T R - I|`` (max abs entry) and on ``| |g| - 1 |`` for inputs to count as valid.
_ROT_TOL = 1e-5
_UNIT_TOL = 1e-3


@dataclass(frozen=True)
class GARConfig:
    """Settings of :func:`refine_rotation`. All fields are validated on construction.

    Attributes:
        lambda_grav: weight (dimensionless, >= 0) of the gravity term ``1 - (u'^T g)^2``. The paper gives no
            value. Default 1.0: with CD normalised by the bounding-box diagonal, a rotation of a typical
            object by an angle ``theta`` (radians) about an axis through its centre raises ``CD / L_diag`` by
            roughly ``0.1-0.2 * theta`` (measured on boxes and bumped boxes, full and partial views), while
            the gravity term of a tilt ``theta`` is ``sin(theta)^2 ~ theta^2``. With ``lambda_grav = 1`` the
            two are equal near a 6-11 deg tilt: small tilts are decided by the point map (the data term's
            linear growth dominates), large tilts by gravity, which is the "weak prior" role the paper
            describes, and the data fit keeps the yaw about gravity, which gravity does not constrain.
        n_points: at most this many points of ``C`` and of ``Y`` are used by the solver (drawn without
            replacement with ``seed``). 1024 keeps a refinement of 2000 + 2000 points at a few ms on two
            cores while the Chamfer estimate's sampling error stays far below a degree of rotation.
        max_iters: most Levenberg-Marquardt steps tried (accepted or rejected); 0 returns the start.
        ftol: stop when an accepted step lowers the subsampled loss by less than ``ftol`` times its value.
        xtol_rad: stop when an accepted step rotates by less than this angle (radians).
        irls_eps: floor of a residual's length in the IRLS weight ``1 / max(|r|, irls_eps * L_diag)``,
            relative to ``L_diag(Y)``; keeps weights finite where points coincide.
        seed: seed of the subsampling of ``C`` (``seed``) and ``Y`` (``seed + 1``).
    """

    lambda_grav: float = 1.0
    n_points: int = 1024
    n_tree_points: int = 4096
    coarse_points: int = 128
    max_iters: int = 30
    ftol: float = 1e-5
    xtol_rad: float = 1e-6
    irls_eps: float = 1e-6
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("lambda_grav", "ftol", "xtol_rad"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ValueError(f"GARConfig.{name} must be a finite number >= 0, got {v!r}")
        v = self.irls_eps
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
            raise ValueError(f"GARConfig.irls_eps must be a finite number > 0, got {v!r}")
        for name, lo in (("n_points", 1), ("n_tree_points", 1), ("coarse_points", 0), ("max_iters", 0), ("seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"GARConfig.{name} must be an int >= {lo}, got {v!r}")


@dataclass(frozen=True)
class GARResult:
    """Outcome of :func:`refine_rotation`.

    Attributes:
        R: (3, 3) float64 refined rotation, camera <- canonical (``X = s R C + t``).
        loss_init: GAR loss of the starting rotation on the solver's (subsampled) points; exact when both
            clouds have at most ``n_points`` points. Dimensionless.
        loss_final: the same loss of ``R``; always ``<= loss_init``.
        iterations: Levenberg-Marquardt steps tried (accepted and rejected), ``<= max_iters``.
    """

    R: np.ndarray
    loss_init: float
    loss_final: float
    iterations: int


def _as_points(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 1:
        raise ValueError(f"{name} must have shape (K, 3) with K >= 1, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} (shape {a.shape}) contains non-finite values")
    return a


def _validate(R, t, s, C, Y, g) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """Check shapes, finiteness and ranges; return float64 copies (g normalised to unit length)."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"R must have shape (3, 3), got shape {R.shape}")
    if not np.isfinite(R).all():
        raise ValueError("R contains non-finite values")
    ortho_err = float(np.abs(R.T @ R - np.eye(3)).max())
    if ortho_err > _ROT_TOL or np.linalg.det(R) <= 0:
        raise ValueError(
            f"R must be a rotation (R^T R = I within {_ROT_TOL}, det +1), got max|R^T R - I| = {ortho_err:.3g}, "
            f"det = {np.linalg.det(R):.6g}"
        )
    t = np.asarray(t, dtype=np.float64)
    if t.shape != (3,) or not np.isfinite(t).all():
        raise ValueError(f"t must be a finite vector of shape (3,), got shape {t.shape}")
    s_arr = np.asarray(s, dtype=np.float64)
    if s_arr.shape != () or not np.isfinite(s_arr) or s_arr <= 0:
        raise ValueError(f"s must be a finite positive scalar (metres), got {s!r} with shape {s_arr.shape}")
    g = np.asarray(g, dtype=np.float64)
    if g.shape != (3,) or not np.isfinite(g).all():
        raise ValueError(f"g must be a finite vector of shape (3,), got shape {g.shape}")
    g_norm = float(np.linalg.norm(g))
    if abs(g_norm - 1.0) > _UNIT_TOL:
        raise ValueError(f"g must be a unit direction (|g| = 1 within {_UNIT_TOL}), got |g| = {g_norm:.6g}")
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
        g: (3,) unit gravity direction, camera frame.
        lambda_grav: weight of the gravity term, >= 0.

    Returns:
        The dimensionless loss.
    """
    R, t, s, C, Y, g = _validate(R, t, s, C, Y, g)
    if not np.isfinite(lambda_grav) or lambda_grav < 0:
        raise ValueError(f"lambda_grav must be a finite number >= 0, got {lambda_grav!r}")
    diag = bbox_diagonal(Y)
    if diag <= 0:
        raise ValueError(f"Y (shape {Y.shape}) has a zero bounding-box diagonal; the loss is undefined")
    X = s * C @ R.T + t
    return float(chamfer_distance(X, Y) / diag + lambda_grav * _gravity_term(R, g))


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the axis-angle vector w (3,) (radians), by Rodrigues' formula."""
    theta = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (np.sin(theta) / theta) * K + ((1.0 - np.cos(theta)) / theta**2) * (K @ K)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (K, 3) arrays (np.cross has a large fixed overhead)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


_MODE = "scalar"
_KAPPA = 1.0
_GROW = 2.0
_SHRINK = 0.25
_AMAX = 16.0
_LEAF = 32


class _Problem:
    """A subsampled objective: fixed KD-trees plus one set of query points, relative to the centre ``t``.

    Tree points: up to ``n_tree_points`` of ``s C`` and of ``Y - t``. Query points: a subset of each. The
    subsampled loss averages the two directed means, each over its query points, of the distance to the
    other cloud's tree points, so each directed mean is an unbiased estimate of the full one.
    Model->data neighbours come from the tree on ``Y - t`` queried with ``R (s C_q)``; data->model
    neighbours from the tree on ``s C`` queried with ``R^T (Y_q - t)`` (a rotation preserves distances, so
    no tree is rebuilt while R changes).
    """

    def __init__(self, Pc_tree, tree_P, Q_tree, tree_Q, Pc, Q, g, lam: float, diag: float, eps: float):
        self.Pc_tree, self.tree_P, self.Q_tree, self.tree_Q = Pc_tree, tree_P, Q_tree, tree_Q
        self.Pc, self.Q = Pc, Q
        self.g, self.lam, self.diag, self.eps = g, lam, diag, eps
        n1, n2 = len(Pc), len(Q)
        # weight of each pair in the loss: 0.5 * mean over each direction, over L_diag
        self.c = np.concatenate([np.full(n1, 0.5 / (n1 * diag)), np.full(n2, 0.5 / (n2 * diag))])

    def evaluate(self, R: np.ndarray) -> tuple[float, tuple]:
        """Exact subsampled loss of R and the state needed to linearise at R."""
        P = self.Pc @ R.T
        d1, i1 = self.tree_Q.query(P)
        d2, i2 = self.tree_P.query(self.Q @ R)
        loss = 0.5 * (d1.mean() + d2.mean()) / self.diag + self.lam * _gravity_term(R, self.g)
        return float(loss), (R, P, d1, i1, d2, i2)

    def linearise(self, state: tuple) -> tuple[np.ndarray, np.ndarray]:
        """Gradient (3,) and IRLS Gauss-Newton matrix (3, 3) for the left perturbation ``R' = Exp(w) R``.

        Each matched pair (model point p about t, offset r = x - y, distance rho = |r|) contributes
        ``c rho(w)`` with ``r(w) = r - p x w`` (to first order), c its weight in the loss. Gradient:
        ``c (p x r) / rho``. IRLS: ``c rho = (c / rho) rho^2``, so with weights ``a = c / rho`` the
        weighted squared distances equal the loss at the linearisation point and Gauss-Newton on
        ``sqrt(a) rho`` gives ``H = sum a q q^T`` with ``q = p x r / rho``. The gravity residual
        ``e = sqrt(lam) (u x g)``, ``|e|^2 = lam (1 - (u.g)^2)``, has Jacobian
        ``sqrt(lam) (u g^T - (g.u) I)`` and adds its Gauss-Newton terms.
        """
        R, P, d1, i1, d2, i2 = state
        P2 = self.Pc_tree[i2] @ R.T
        p = np.concatenate([P, P2])
        r = np.concatenate([P - self.Q_tree[i1], P2 - self.Q])
        d = np.maximum(np.concatenate([d1, d2]), self.eps)
        q = _cross(p, r / d[:, None])
        grad = self.c @ q
        if _MODE == "scalar":
            a = self.c / (np.maximum(d, _KAPPA * d.mean()) if _KAPPA > 0 else d)
            H = (q * a[:, None]).T @ q
        else:
            a = self.c / (np.maximum(d, _KAPPA * d.mean()) if _KAPPA > 0 else d)
            ap = p * a[:, None]
            H = np.eye(3) * float(np.einsum("ij,ij->", ap, p)) - ap.T @ p
        if self.lam > 0:
            u = R[:, 2]
            Jg = np.outer(u, self.g) - float(u @ self.g) * np.eye(3)
            e = np.cross(u, self.g)
            grad = grad + (2.0 * self.lam) * (Jg.T @ e)
            H = H + (2.0 * self.lam) * (Jg.T @ Jg)
        # a tiny ridge keeps H invertible for degenerate clouds (all points on one line through t)
        return grad, H + (1e-9 * max(float(np.trace(H)), 1e-300)) * np.eye(3)


def _minimise(prob: _Problem, R: np.ndarray, loss: float, state: tuple, cfg: GARConfig):
    """IRLS Gauss-Newton on SO(3) from R (whose loss and state are given); steps only downhill.

    The Gauss-Newton step d is scaled by a multiplier alpha kept across iterations (x2 after an
    accepted step, up to 16; x1/4 after a rejected one): the Chamfer loss grows about linearly with the
    rotation error away from its rounded minimum, so the quadratic IRLS model is too stiff far out
    and plain Gauss-Newton steps would cover only a fraction of the way. Returns
    (R, loss, state, steps tried).
    """
    alpha = 1.0
    it = 0
    d = None
    while it < cfg.max_iters:
        if d is None:
            grad, H = prob.linearise(state)
            d = -np.linalg.solve(H, grad)
        it += 1
        w = alpha * d
        R_new = _exp_so3(w) @ R
        loss_new, state_new = prob.evaluate(R_new)
        if loss_new < loss:
            improvement = loss - loss_new
            R, loss, state = R_new, loss_new, state_new
            d = None
            alpha = min(alpha * _GROW, _AMAX)
            if improvement <= cfg.ftol * loss or np.linalg.norm(w) <= cfg.xtol_rad:
                break
        else:
            alpha *= _SHRINK
            if np.linalg.norm(w) <= cfg.xtol_rad:
                break
    return R, loss, state, it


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
        g: (3,) unit gravity direction in the camera frame (e.g. ``g_a = R_a g_0``).
        config: solver settings, see :class:`GARConfig`.

    Returns:
        :class:`GARResult` with the refined rotation and the subsampled loss before and after
        (``loss_final <= loss_init``). To score the result on all points use :func:`gar_loss`.

    Raises:
        ValueError: on inputs of the wrong shape, non-finite values, a non-rotation R, a non-unit g,
            non-positive s, or Y with a zero bounding-box diagonal.
    """
    R, t, s, C, Y, g = _validate(R, t, s, C, Y, g)
    diag = bbox_diagonal(Y)
    if diag <= 0:
        raise ValueError(f"Y (shape {Y.shape}) has a zero bounding-box diagonal; the loss is undefined")
    cfg = config
    Pc_tree = s * subsample(C, cfg.n_tree_points, seed=cfg.seed)
    Q_tree = subsample(Y, cfg.n_tree_points, seed=cfg.seed + 1) - t
    trees = (Pc_tree, cKDTree(Pc_tree, leafsize=_LEAF), Q_tree, cKDTree(Q_tree, leafsize=_LEAF))
    Pc = subsample(Pc_tree, cfg.n_points, seed=cfg.seed + 2)
    Q = subsample(Q_tree, cfg.n_points, seed=cfg.seed + 3)
    common = (g, float(cfg.lambda_grav), diag, cfg.irls_eps * diag)
    fine = _Problem(*trees, Pc, Q, *common)
    loss0, state = fine.evaluate(R)
    R_best, loss, it = R, loss0, 0
    if 0 < cfg.coarse_points < max(len(Pc), len(Q)):
        coarse = _Problem(*trees, subsample(Pc, cfg.coarse_points, seed=cfg.seed + 4),
                          subsample(Q, cfg.coarse_points, seed=cfg.seed + 5), *common)
        R_c, _, _, it = _minimise(coarse, R, *coarse.evaluate(R), cfg)
        if R_c is not R:
            loss_c, state_c = fine.evaluate(R_c)
            if loss_c < loss:
                R_best, loss, state = R_c, loss_c, state_c
    R_best, loss, _, it_fine = _minimise(fine, R_best, loss, state, cfg)
    it += it_fine
    return GARResult(R=np.array(R_best, dtype=np.float64), loss_init=loss0, loss_final=loss, iterations=it)
