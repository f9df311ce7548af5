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
        for name, lo in (("n_points", 1), ("n_tree_points", 1), ("max_iters", 0), ("seed", 0)):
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


class _Problem:
    """The subsampled objective with its two fixed KD-trees, relative to the object's centre ``t``.

    Model points of a rotation R are ``P = R (s C_sub)`` (camera axes, origin at t); observed points are
    ``Q = Y_sub - t``. Model->data neighbours come from the tree on Q; data->model neighbours from the tree
    on ``s C_sub`` queried with ``R^T Q`` (a rotation preserves distances, so the tree is built once).
    """

    def __init__(self, t, s, C, Y, g, diag: float, cfg: GARConfig) -> None:
        Pc_tree = s * subsample(C, cfg.n_tree_points, seed=cfg.seed)
        Q_tree = subsample(Y, cfg.n_tree_points, seed=cfg.seed + 1) - t
        self.Pc = subsample(Pc_tree, cfg.n_points, seed=cfg.seed + 2)
        self.Q = subsample(Q_tree, cfg.n_points, seed=cfg.seed + 3)
        self.Q_tree = Q_tree
        self.Pc_tree = Pc_tree
        self.tree_Q = cKDTree(Q_tree)
        self.tree_P = cKDTree(Pc_tree)
        self.g = g
        self.lam = float(cfg.lambda_grav)
        self.diag = diag
        self.eps = cfg.irls_eps * diag

    def evaluate(self, R: np.ndarray) -> tuple[float, tuple]:
        """Exact subsampled loss of R and the state needed to linearise at R."""
        P = self.Pc @ R.T
        d1, i1 = self.tree_Q.query(P)
        d2, i2 = self.tree_P.query(self.Q @ R)
        loss = 0.5 * (d1.mean() + d2.mean()) / self.diag + self.lam * _gravity_term(R, self.g)
        return float(loss), (R, P, d1, i1, d2, i2)

    def _pairs(self, state: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Matched pairs of both directions: model points p (K, 3), offsets r = x - y (K, 3), and the
        IRLS weights a = c / max(|r|, eps) (K,), c being the pair's weight in the mean."""
        R, P, d1, i1, d2, i2 = state
        n1, n2 = len(P), len(self.Q)
        P2 = self.Pc_tree[i2] @ R.T
        p = np.concatenate([P, P2])
        r = np.concatenate([P - self.Q_tree[i1], P2 - self.Q])
        d = np.concatenate([d1, d2])
        c = np.concatenate([np.full(n1, 0.5 / (n1 * self.diag)), np.full(n2, 0.5 / (n2 * self.diag))])
        return p, r, c / np.maximum(d, self.eps)

    def gradient(self, state: tuple) -> np.ndarray:
        """Gradient (3,) of the subsampled loss w.r.t. the left perturbation ``R' = Exp(w) R`` at w = 0.

        Each pair contributes ``c |r(w)|`` with ``r(w) = r + J w``, ``J = -[p]_x``, so its gradient is
        ``c J^T r / |r| = a (p x r)``. The gravity term ``lam |u x g|^2`` adds ``2 lam Jg^T (u x g)`` with
        ``Jg = u g^T - (g.u) I`` (d(u' x g)/dw for ``u' = Exp(w) u``).
        """
        p, r, a = self._pairs(state)
        grad = np.cross(p * a[:, None], r).sum(axis=0)
        if self.lam > 0:
            u = state[0][:, 2]
            Jg = np.outer(u, self.g) - float(u @ self.g) * np.eye(3)
            grad = grad + 2.0 * self.lam * (Jg.T @ np.cross(u, self.g))
        return grad

    MODE = 'floor'
    GROW = 2.0
    SHRINK = 0.25
    AMAX = 16.0
    KAPPA = 1.0
    def hessian(self, state: tuple) -> np.ndarray:
        """IRLS Gauss-Newton matrix (3, 3): ``sum a J^T J + 2 lam Jg^T Jg``, with ``J^T J = |p|^2 I - p p^T``.

        The weights ``a = c / |r|`` make ``a |r|^2 = c |r|``: the weighted squared residuals match the
        non-squared mean distances at the linearisation point (a majoriser of the objective for fixed
        correspondences, hence too stiff once correspondences slide; the solver rescales it).
        """
        p, r, a = self._pairs(state)
        R, P, d1, i1, d2, i2 = state
        d = np.concatenate([d1, d2])
        n1, n2 = len(d1), len(d2)
        c = np.concatenate([np.full(n1, 0.5 / (n1 * self.diag)), np.full(n2, 0.5 / (n2 * self.diag))])
        if self.MODE == 'irls':
            aa = a
        else:
            aa = c / np.maximum(d, self.KAPPA * d.mean())
        ap = p * aa[:, None]
        if self.MODE == 'plane':
            n = r / np.maximum(d, 1e-300)[:, None]
            q = np.cross(p, n)
            H = (q * aa[:, None]).T @ q
        else:
            H = np.eye(3) * float(np.einsum("ij,ij->", ap, p)) - ap.T @ p
        if self.lam > 0:
            u = state[0][:, 2]
            Jg = np.outer(u, self.g) - float(u @ self.g) * np.eye(3)
            H = H + 2.0 * self.lam * (Jg.T @ Jg)
        # a tiny ridge keeps H invertible for degenerate clouds (all points on the rotation axis)
        return H + (1e-12 * max(float(np.trace(H)), 1e-300)) * np.eye(3)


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
    prob = _Problem(t, s, C, Y, g, diag, config)
    loss0, state = prob.evaluate(R)
    R_best, loss = R, loss0
    alpha = 1.0
    it = 0
    d = None
    while it < config.max_iters:
        if d is None:
            b = prob.gradient(state)
            H = prob.hessian(state)
            d = -np.linalg.solve(H, b)
        it += 1
        w = alpha * d
        R_new = _exp_so3(w) @ R_best
        loss_new, state_new = prob.evaluate(R_new)
        if loss_new < loss:
            improvement = loss - loss_new
            R_best, loss, state = R_new, loss_new, state_new
            d = None
            alpha = min(alpha * _Problem.GROW, _Problem.AMAX)
            if improvement <= config.ftol * loss or np.linalg.norm(w) <= config.xtol_rad:
                break
        else:
            alpha *= _Problem.SHRINK
            if np.linalg.norm(w) <= config.xtol_rad:
                break
    return GARResult(R=np.array(R_best, dtype=np.float64), loss_init=loss0, loss_final=loss, iterations=it)
