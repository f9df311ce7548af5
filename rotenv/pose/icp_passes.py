"""The numpy ICP passes of the ``icp`` pose stage: the batched coarse pass over all hypotheses and the
bidirectional fine pass, both damped Gauss-Newton on point-to-plane, point-to-point and overhang residuals.

Poses ``(R, t)`` place the :class:`rotenv.pose.icp_model.MeshModel` in the OpenCV camera frame (metres,
``X = R x + t``); a step ``(omega, v)`` moves the segment in the canonical frame by ``q' = q + omega x q + v``.
Nearest neighbours of the coarse pass come from voxel grids (:func:`nearest_grid`), those of the fine pass
from exact closest points on the mesh (open3d) and a kd-tree of the segment.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from rotenv import so3
from rotenv.pose.icp_model import MeshModel, visibility

_W_POINT = 0.1      # weight of the point-to-point residuals in the coarse pass
_DAMPING = 1e-6     # Levenberg damping of the coarse pass, x (number of correspondences)
_CONVERGED = 1e-4   # a bidirectional step below this (rad, and x s) ends the pass
_MAX_GRID = 64      # voxels per axis at most (the cell grows beyond)
_N_BACKWARD = 200   # coarse model samples (the first ones) that look for overhang in the coarse pass
_MIN_COS = 0.25     # samples seen more obliquely than this do not look for overhang


def nearest_grid(points: np.ndarray, margin: float, cell: float) -> tuple:
    """Voxel grid over the box of ``points`` (n, 3) plus ``margin`` (metres): per voxel the index of a point
    in the nearest occupied voxel (Euclidean distance transform), so a nearest-point look-up is one array
    read, accurate to about a cell. Returns ``(lo, cell, dims, nearest)``."""
    lo = points.min(axis=0) - margin
    span = points.max(axis=0) + margin - lo
    cell = max(cell, float(span.max()) / _MAX_GRID)
    dims = np.maximum(np.ceil(span / cell).astype(int), 1)
    vox = np.minimum(((points - lo) / cell).astype(int), dims - 1)
    rep = np.full(int(np.prod(dims)), -1, dtype=np.int64)
    rep[np.ravel_multi_index(vox.T, dims)] = np.arange(len(points))  # deterministic: the last point wins
    ind = ndimage.distance_transform_edt((rep < 0).reshape(dims), return_distances=False, return_indices=True)
    return lo, cell, dims, rep[np.ravel_multi_index(ind.reshape(3, -1), dims)]


def _lookup(grid: tuple, x: list[np.ndarray]) -> np.ndarray:
    """Indices of the nearest grid points for coordinates ``x = [x0, x1, x2]`` (arrays of one shape)."""
    lo, cell, dims, nearest = grid
    v = [np.clip((x[k] - lo[k]) * (1.0 / cell), 0, dims[k] - 1).astype(np.int64) for k in range(3)]
    return nearest[(v[0] * dims[1] + v[1]) * dims[2] + v[2]]


def _point_normal_eq(QT: np.ndarray, rT: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton normal equations (H, 6, 6), (H, 6) of weighted point-to-point residuals
    ``r + omega x q + v``, component-major: ``QT``, ``rT`` (H, 3, k), ``w`` (H, k)."""
    QwT = QT * w[:, None, :]
    QQ = np.matmul(QwT, QT.transpose(0, 2, 1))        # sum w q q^T
    QR = np.matmul(QwT, rT.transpose(0, 2, 1))        # sum w q r^T
    H = len(QT)
    A = np.zeros((H, 6, 6))
    A[:, :3, :3] = np.trace(QQ, axis1=1, axis2=2)[:, None, None] * np.eye(3) - QQ
    S = so3.skew(QwT.sum(axis=2))
    A[:, :3, 3:], A[:, 3:, :3], A[:, 3:, 3:] = S, -S, w.sum(axis=1)[:, None, None] * np.eye(3)
    b = np.empty((H, 6))
    b[:, 0], b[:, 1], b[:, 2] = QR[:, 1, 2] - QR[:, 2, 1], QR[:, 2, 0] - QR[:, 0, 2], QR[:, 0, 1] - QR[:, 1, 0]
    b[:, 3:] = (rT * w[:, None, :]).sum(axis=2)
    return A, b


def _sample_grid(model: MeshModel, margin: float, n: int, cell: float) -> tuple:
    """The :func:`nearest_grid` of the model's first ``n`` samples, voxel ``cell`` x s (cached per model)."""
    key = (cell, margin)
    if key not in model.grid:
        model.grid[key] = nearest_grid(model.points[:n], margin, cell * model.s)
    return model.grid[key]


def coarse_pass(model: MeshModel, X: np.ndarray, dense: np.ndarray, ogrid: tuple, overhang: float,
                R: np.ndarray, t: np.ndarray, unocc: np.ndarray, radius: float, iters: int, *,
                n_model: int, cell: float, score_radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batched ICP of the segment for all hypotheses ``R`` (H, 3, 3), ``t`` (H, 3) at once; returns the
    refined poses and the coarse score (H,).

    A sample counts as seen when it faces the camera (tested every iteration) and ``unocc`` (H, m)
    (:func:`rotenv.pose.icp_model.visibility` with ``split``, from the round's start) allows it.
    Residuals, each iteration a damped Gauss-Newton step: every point of ``X`` (n, 3) to its nearest seen
    sample (point-to-plane + 0.1 x point-to-point), and every seen sample of a fixed subset that lies farther
    than ``overhang`` (scaled by 1 / cos incidence) from all points of ``dense`` to its nearest one
    (point-to-point, as in :func:`bidirectional`). Nearest neighbours come from voxel grids
    (:func:`nearest_grid`; ``ogrid`` is the one of ``dense``), accurate to about a cell.

    The model side uses its first ``n_model`` samples, gridded at voxel ``cell`` x s; the coarse score is
    ``fitness + coverage - mean |point-to-plane residual| / tau`` at ``tau = score_radius`` x s."""
    mgrid = _sample_grid(model, radius, n_model, cell)
    P, N = model.points[:n_model], model.normals[:n_model]
    m = len(P)
    nb = min(m, _N_BACKWARD)                             # the first nb samples check for overhang
    Ps, Ns = P[:nb], N[:nb]
    PT, NT, DT = P.T.copy(), N.T.copy(), dense.T.copy()  # component-major: (3, m), (3, m), (3, M)
    Pn, PsNs, Ps2 = np.einsum("ij,ij->i", P, N), np.einsum("ij,ij->i", Ps, Ns), np.einsum("ij,ij->i", Ps, Ps)
    r2max = radius * radius
    H, n = len(R), len(X)
    rows = np.arange(H)[:, None] * m
    unocc_sub = unocc[:, :nb]
    unocc = unocc.ravel()
    for it in range(iters + 1):
        RT = R.transpose(0, 2, 1)
        cam = -np.matmul(RT, t[..., None])[..., 0]            # camera centres, canonical frame
        # forward: segment points in the canonical frame, R^T (x - t), to their nearest seen samples
        QT = (RT.reshape(-1, 3) @ X.T).reshape(H, 3, n) + cam[..., None]
        j = _lookup(mgrid, [QT[:, 0], QT[:, 1], QT[:, 2]])
        pT, nT = PT[:, j].transpose(1, 0, 2), NT[:, j].transpose(1, 0, 2)
        rT = QT - pT
        r0, r1, r2 = rT[:, 0], rT[:, 1], rT[:, 2]
        n0, n1, n2 = nT[:, 0], nT[:, 1], nT[:, 2]
        d2 = r0 * r0 + r1 * r1 + r2 * r2
        facing = Pn[j] < n0 * cam[:, 0:1] + n1 * cam[:, 1:2] + n2 * cam[:, 2:3]   # n . (p - cam) < 0
        w = ((d2 < r2max) & facing & unocc[rows + j]).astype(np.float64)
        rpl = r0 * n0 + r1 * n1 + r2 * n2
        # backward: subset samples seen at a fair angle, in the camera frame, to their nearest segment
        # points; the overhang test is scaled by the point map's expected spacing (~ 1 / cos incidence)
        cos = -(PsNs[None] - cam @ Ns.T) / np.sqrt(np.maximum(
            Ps2[None] - 2.0 * cam @ Ps.T + (cam * cam).sum(axis=1)[:, None], 1e-18))
        CT = (R.reshape(-1, 3) @ Ps.T).reshape(H, 3, nb) + t[..., None]
        i = _lookup(ogrid, [CT[:, 0], CT[:, 1], CT[:, 2]])
        xT = DT[:, i].transpose(1, 0, 2)
        eT = xT - CT
        g2 = eT[:, 0] ** 2 + eT[:, 1] ** 2 + eT[:, 2] ** 2
        if it == iters:
            break
        thr2 = (overhang / np.maximum(cos, _MIN_COS)) ** 2
        wb = (unocc_sub & (cos > _MIN_COS) & (g2 > thr2) & (g2 < r2max)).astype(np.float64)
        # point-to-plane rows (q x n, n) . (omega, v) + rpl for q' = q + omega x q + v
        q0, q1, q2 = QT[:, 0], QT[:, 1], QT[:, 2]
        JT = np.stack([q1 * n2 - q2 * n1, q2 * n0 - q0 * n2, q0 * n1 - q1 * n0, n0, n1, n2], axis=1)
        JwT = JT * w[:, None, :]
        A = np.matmul(JwT, JT.transpose(0, 2, 1))
        b = np.matmul(JwT, rpl[..., None])[..., 0]
        A2, b2 = _point_normal_eq(QT, rT, _W_POINT * w)
        qbT = np.matmul(RT, xT - t[..., None])               # segment points, canonical frame
        A3, b3 = _point_normal_eq(qbT, qbT - Ps.T[None], wb)
        A = A + A2 + A3 + (_DAMPING * np.maximum(w.sum(axis=1), 1.0))[:, None, None] * np.eye(6)
        x = -np.linalg.solve(A, (b + b2 + b3)[..., None])[..., 0]
        R = np.matmul(R, so3.exp(x[:, :3]).transpose(0, 2, 1))   # q' = A q + v  =>  R' = R A^T
        t = t - np.matmul(R, x[:, 3:, None])[..., 0]               #                 t' = t - R' v
    tau = score_radius * model.s
    inl = w * (d2 < tau * tau)
    mean_res = (inl * np.abs(rpl)).sum(axis=1) / np.maximum(inl.sum(axis=1), 1.0)
    wc = unocc_sub * np.maximum(cos, 0.0)  # as in IcpPoseStage.score: weighted by the pixels a sample should get
    cover = (wc * (g2 < tau * tau)).sum(axis=1) / np.maximum(wc.sum(axis=1), 1e-12)
    return R, t, inl.mean(axis=1) + cover - mean_res / tau


def bidirectional(o3d, obs: np.ndarray, dense: np.ndarray, dense_tree: cKDTree, overhang: float,
                  model: MeshModel, R: np.ndarray, t: np.ndarray, radius: float,
                  iters: int) -> tuple[np.ndarray, np.ndarray]:
    """ICP with correspondences both ways, a damped Gauss-Newton step per iteration. Forward: each point
    of ``obs`` to its exact closest point on the mesh (open3d ``compute_closest_points``; no sampling
    bias) at a camera-facing triangle, point-to-plane. Backward: each seen sample that overhangs the
    segment, i.e. lies farther than ``overhang / cos incidence`` from every point of ``dense``, to its
    nearest segment point (kd-tree), point-to-point by the excess over that distance; likewise each
    segment point farther than ``overhang`` from the mesh. The overhang pairs pull back a model that
    slid along a flat face or past the segment's edge, which costs point-to-plane nothing."""
    vis = visibility(o3d, model, R[None], t[None])[0]
    M, Nm = model.points[vis], model.normals[vis]
    dv = M + R.T @ t  # sample minus camera centre, canonical frame
    cos = -np.einsum("ij,ij->i", dv, Nm) / np.linalg.norm(dv, axis=1)
    thr = np.where(cos > _MIN_COS, overhang / np.maximum(cos, _MIN_COS), np.inf)  # as in coarse_pass
    for _ in range(iters):
        Q = (obs - t) @ R                                   # segment, canonical frame
        # forward: exact closest points on the mesh (no sampling bias), at camera-facing triangles
        ans = model.scene.compute_closest_points(o3d.core.Tensor(Q.astype(np.float32)))
        pf = ans["points"].numpy().astype(np.float64)
        nf = model.face_normals[ans["primitive_ids"].numpy().astype(np.int64)]
        cam = -R.T @ t
        f = (np.einsum("ij,ij->i", Q - pf, Q - pf) < radius * radius) & (np.einsum("ij,ij->i", nf, pf - cam) < 0)
        qf, pf, nf = Q[f], pf[f], nf[f]
        d, k = dense_tree.query(M @ R.T + t, distance_upper_bound=radius)
        g = np.isfinite(d) & (d > thr)
        qb, pb = (dense[k[g]] - t) @ R, M[g]
        pb = qb + (pb - qb) * (1.0 - thr[g] / d[g])[:, None]  # pull by the excess over the threshold
        if len(qf) < 6:
            break
        J = np.hstack([np.cross(qf, nf), nf])
        A = J.T @ J
        b = J.T @ np.einsum("ij,ij->i", qf - pf, nf)
        # segment points off the model by more than the overhang distance pull too (by the excess)
        df = np.linalg.norm(qf - pf, axis=1)
        o = df > overhang
        qo = qf[o]
        po = qo + (pf[o] - qo) * (1.0 - overhang / df[o])[:, None]
        for q, p in ((qb, pb), (qo, po)):  # point-to-point terms
            if len(q):
                Ap, bp = _point_normal_eq(q.T[None], (q - p).T[None], np.ones((1, len(q))))
                A, b = A + Ap[0], b + bp[0]
        A += _DAMPING * max(len(qf) + len(qb), 1) * np.eye(6)
        x = -np.linalg.solve(A, b)
        R = R @ so3.exp(x[None, :3])[0].T
        t = t - R @ x[3:]
        if np.abs(x[:3]).max() < _CONVERGED and np.abs(x[3:]).max() < _CONVERGED * model.s:
            break
    return so3.project(R), t


__all__ = ["bidirectional", "coarse_pass", "nearest_grid"]
