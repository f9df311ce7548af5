"""A mesh's depth rasterised at pixel centres (a numpy z-buffer, no OpenGL).

Used where the MuJoCo render does not serve: one object alone (its silhouette, occlusion ignored, for BOP's
``mask/``), on a canvas larger than the image (BOP's ``calc_gt_info.py`` counts the silhouette outside the
image too), or the model at an estimated pose (BOP's VSD). The pixel convention is the renderer's and
``rotenv.camera``'s: pixel ``(u, v)`` is covered when its centre, at integer coordinates ``(u, v)``, lies in a
projected triangle (``[u, v, 1]^T ~ K x_cam``); depth is interpolated perspective-correctly (``1/z`` linear
in the image).
"""
from __future__ import annotations

import numpy as np

#: pixel candidates tested per batch (bounded memory: ~10 float64 arrays of this length)
_BATCH = 2_000_000
#: barycentric slack on the edges (a fraction of the triangle)
_EDGE_EPS = 1e-9


def rasterize_depth(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, shape: tuple[int, int],
                    origin: tuple[int, int] = (0, 0), near: float = 1e-6) -> np.ndarray:
    """(H, W) float64 depth (z, unit of ``vertices_cam``) of the nearest triangle at each pixel centre, 0 where
    no triangle covers it.

    ``vertices_cam`` (V, 3): the mesh in the OpenCV camera frame; ``faces`` (F, 3) vertex indices; ``K`` (3, 3).
    ``shape = (H, W)`` and ``origin = (u0, v0)``: output pixel ``[r, c]`` is image pixel ``(u0 + c, v0 + r)``
    (``origin=(-W_im, -H_im)``, ``shape=(3 H_im, 3 W_im)`` is BOP's enlarged canvas). Triangles with a vertex
    at ``z <= near`` are left out (no near-plane clipping); a pixel centre on an edge is covered."""
    v = np.asarray(vertices_cam, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    h, w = shape
    u0, v0 = origin
    out = np.zeros((h, w))
    if not len(f) or not len(v):
        return out
    z = v[:, 2]
    ok = z > near
    uv = np.full((len(v), 2), np.nan)
    uv[ok] = (v[ok, :2] / z[ok, None]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    uv[ok, 0] += K[0, 1] * v[ok, 1] / z[ok]  # a skewed K
    f = f[ok[f].all(axis=1)]
    tri, tz = uv[f], z[f]  # (T, 3, 2), (T, 3)
    lo = np.ceil(tri.min(axis=1) - 1e-9)
    hi = np.floor(tri.max(axis=1) + 1e-9)
    lo = np.maximum(lo, [u0, v0]).astype(np.int64)
    hi = np.minimum(hi, [u0 + w - 1, v0 + h - 1]).astype(np.int64)
    size = np.maximum(hi - lo + 1, 0)
    count = size[:, 0] * size[:, 1]
    keep = count > 0
    tri, tz, lo, size, count = tri[keep], tz[keep], lo[keep], size[keep], count[keep]
    zbuf = np.full(h * w, np.inf)
    ends = np.cumsum(count)
    start = 0
    while start < len(count):
        # a batch of whole triangles whose candidate pixels fit the budget (at least one triangle)
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + _BATCH, side="right")))
        sl = slice(start, stop)
        n = count[sl]
        idx = np.repeat(np.arange(stop - start), n)
        k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        wi = size[sl, 0][idx]
        pu = lo[sl, 0][idx] + k % wi
        pv = lo[sl, 1][idx] + k // wi
        a, b, c = (tri[sl, j][idx] for j in range(3))
        area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        with np.errstate(divide="ignore", invalid="ignore"):
            l0 = ((b[:, 0] - pu) * (c[:, 1] - pv) - (b[:, 1] - pv) * (c[:, 0] - pu)) / area
            l1 = ((c[:, 0] - pu) * (a[:, 1] - pv) - (c[:, 1] - pv) * (a[:, 0] - pu)) / area
        l2 = 1.0 - l0 - l1
        # a centre on an edge is covered; the slack keeps one on a shared edge from falling between the two
        # triangles by rounding
        inside = (area != 0) & (l0 >= -_EDGE_EPS) & (l1 >= -_EDGE_EPS) & (l2 >= -_EDGE_EPS)
        zz = tz[sl][idx[inside]]
        inv = l0[inside] / zz[:, 0] + l1[inside] / zz[:, 1] + l2[inside] / zz[:, 2]
        flat = (pv[inside] - v0) * w + (pu[inside] - u0)
        np.minimum.at(zbuf, flat, 1.0 / inv)
        start = stop
    zbuf[~np.isfinite(zbuf)] = 0.0
    return zbuf.reshape(h, w)


def silhouette(vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, shape: tuple[int, int],
               origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """(H, W) bool: the pixels whose centres the projected mesh covers (occlusion ignored); arguments as
    :func:`rasterize_depth`."""
    return rasterize_depth(vertices_cam, faces, K, shape, origin) > 0


__all__ = ["rasterize_depth", "silhouette"]
