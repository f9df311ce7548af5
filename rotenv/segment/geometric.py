"""Class-agnostic instance masks from a depth image: what stands on the supporting plane (``rotenv frames masks``).

For a frame without masks (a raw sensor recording), :func:`geometric_masks`

1. finds candidate planes of the point map (:func:`rotenv.segment.planes.candidate_planes` on a regular
   subsample; inlier distance three sigmas of the depth noise at the median depth); a plane's *surface* is
   its inlier regions (cut at depth edges) larger than an object both ways (a table, the floor, a wall, a
   partition, a robot's base plate);
2. per candidate with a surface, finds what stands on it: the pixels in a height band above it (from a few
   noise sigmas, ``band_min``, to ``band_max_m``), minus the surfaces of the other planes that reach into the
   band larger than an object or cut by the image border (a partition behind the table, a base plate), cut at
   depth edges and concave creases, grouped into 4-connected components. A component is an object when its
   area is at least ``min_area_m2``, it does not touch the image border (a robot base, furniture cut by the
   frame: an object cut by the border cannot be reconstructed whole anyway), its extent is at most
   ``max_extent_m``, at least ``stand_fraction`` of a ``ring_px`` ring around it is the plane's surface (it
   stands on it, rather than in front of something else), it does not continue more than ``crossing_m`` below
   the plane (a chair's back in front of a table) and its lowest points are within ``contact_m`` of the band;
3. keeps the plane with the most object area (then the most objects): the table, not the floor (what stands
   on it is larger than an object or a chair's base), a wall or a partition (what stands in front of them is
   joined to the table strip under them); refits it on every pixel near it and finds its objects again.

Depth edges: neighbouring pixels whose depths differ by more than a surface tilted ``edge_slope_deg`` from the
line of sight allows (``z / f tan(slope)``), plus the noise of both (``3 sqrt(2) sigma(z)``), are not
connected: the farther pixel of such a pair leaves the band (so no component crosses the edge) and joins a
neighbour's component afterwards only if it has no edge to that component. Concave creases (where an object's
side meets what it stands or leans on: normals ``g`` pixels apart differ by more than ``crease_deg`` and fold
away from the camera) are cut the same way where the noise allows normals over ``g <= crease_max_px`` pixels
(``g`` = 4 sigma of the noise in pixels; a Kinect v1 at 2.4 m does not). Every threshold scales with depth and
the intrinsics: ``sigma(z) = noise_sigma0_m + noise_quad_per_m2 z^2`` (metres; the defaults, 1.3 mm at 0.45 m
and 9.6 mm at 2.4 m, are those of structured-light and time-of-flight sensors at table-top range), pixel
footprints ``z / f``.

Frames and units: the camera frame (OpenCV axes), metres, pixels. No learned model; the masks are numbered in
reading order of their centroids and are the same for any RANSAC ``seed`` up to a few pixels (tested).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from rotenv.camera import backproject
from rotenv.errors import InvalidConfigError
from rotenv.segment.numbering import renumber_reading_order
from rotenv.segment.planes import Plane, candidate_planes, refit_plane


@dataclass(frozen=True)
class GeometricMaskConfig:
    """Settings of :func:`geometric_masks` (metres, degrees, pixels); see the module docstring."""

    noise_sigma0_m: float = 0.001
    noise_quad_per_m2: float = 0.0015
    max_planes: int = 4
    plane_iterations: int = 500
    max_points: int = 40000
    band_min_sigma: float = 3.0
    band_min_m: float = 0.006
    band_max_m: float = 0.35
    edge_slope_deg: float = 75.0
    crease_deg: float = 35.0
    crease_max_px: int = 4
    ring_px: int = 3
    stand_fraction: float = 0.1
    crossing_m: float = 0.05
    min_area_m2: float = 4e-4
    max_extent_m: float = 0.45
    contact_m: float = 0.10
    keep_border: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        bad = [k for k in ("noise_sigma0_m", "band_max_m", "min_area_m2", "max_extent_m", "contact_m",
                           "band_min_sigma", "max_points", "max_planes", "plane_iterations", "ring_px", "crossing_m")
               if not getattr(self, k) > 0]
        if (bad or not 0 < self.edge_slope_deg < 90 or not 0 < self.crease_deg < 180 or not 0 < self.stand_fraction <= 1
                or self.noise_quad_per_m2 < 0 or self.band_min_m < 0 or self.crease_max_px < 0):
            raise InvalidConfigError(f"GeometricMaskConfig: {', '.join(bad) or 'a setting'} out of range (sizes > 0, "
                                     f"0 < edge_slope_deg < 90, 0 < crease_deg < 180, 0 < stand_fraction <= 1, "
                                     f"noise_quad_per_m2, band_min_m, crease_max_px >= 0); got {self}")

    def sigma_m(self, z_m: np.ndarray | float) -> np.ndarray:
        """The depth noise (m, one sigma) at depth ``z_m``."""
        return self.noise_sigma0_m + self.noise_quad_per_m2 * np.square(z_m)


@dataclass(frozen=True)
class MaskResult:
    """``instance`` (H, W) int32 (0 background, k for object k, numbered in reading order of their centroids);
    ``plane``: the supporting plane (None when no plane was found); ``n_planes``: candidates tried;
    ``scores``: per candidate (object area in cm^2, objects), in candidate order ((0, 0) for a plane without a
    surface); ``dropped``: per rejected component of the chosen plane, (its label, the reason)."""

    instance: np.ndarray
    plane: Plane | None
    n_planes: int = 0
    scores: tuple = ()
    dropped: tuple = field(default=(), repr=False)

    @property
    def n_objects(self) -> int:
        return int(self.instance.max(initial=0))


def depth_edges(z: np.ndarray, f_px: float, config: GeometricMaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(edge_x, edge_y)``: (H, W-1) and (H-1, W) bool, True where the horizontal / vertical neighbours of
    depth ``z`` (H, W; 0 = none) are not on one surface (see the module docstring), or either has no depth."""
    tan = np.tan(np.radians(config.edge_slope_deg))

    def edge(a, b):
        near, far = np.minimum(a, b), np.maximum(a, b)
        tau = near / f_px * tan + 3.0 * np.sqrt(2.0) * config.sigma_m(far)
        return (near <= 0) | (np.abs(a - b) > tau)

    return edge(z[:, 1:], z[:, :-1]), edge(z[1:, :], z[:-1, :])


def _normals(P: np.ndarray, valid: np.ndarray, g: int) -> np.ndarray:
    """(H, W, 3) unit normals (towards the camera) from central differences ``g`` pixels apart; 0 where a
    needed point is missing."""
    n = np.zeros_like(P)
    du = P[g:-g, 2 * g:] - P[g:-g, :-2 * g]
    dv = P[2 * g:, g:-g] - P[:-2 * g, g:-g]
    c = np.cross(dv, du)
    ok = valid[g:-g, 2 * g:] & valid[g:-g, :-2 * g] & valid[2 * g:, g:-g] & valid[:-2 * g, g:-g] & valid[g:-g, g:-g]
    norm = np.linalg.norm(c, axis=-1)
    ok &= norm > 0
    c = np.where(ok[..., None], c / np.where(norm > 0, norm, 1.0)[..., None], 0.0)
    c = np.where((np.sum(c * P[g:-g, g:-g], axis=-1) > 0)[..., None], -c, c)  # towards the camera
    n[g:-g, g:-g] = c
    return n


def concave_creases(P: np.ndarray, valid: np.ndarray, g: int, angle_deg: float) -> np.ndarray:
    """(H, W) bool: pixels on a concave crease (where two surfaces meet, as an object's side meets what it
    stands on or leans on): the normals ``g`` pixels to either side (horizontally or vertically) differ by
    more than ``angle_deg`` and the surface folds away from the camera between them (the local-convexity test
    ``(n_a - n_b) . (x_a - x_b) < 0``)."""
    n = _normals(P, valid, g)
    out = np.zeros(valid.shape, dtype=bool)
    cos = np.cos(np.radians(angle_deg))
    for a_sl, b_sl, c_sl in (((slice(None), slice(0, -2 * g)), (slice(None), slice(2 * g, None)), (slice(None), slice(g, -g))),
                             ((slice(0, -2 * g), slice(None)), (slice(2 * g, None), slice(None)), (slice(g, -g), slice(None)))):
        na, nb, xa, xb = n[a_sl], n[b_sl], P[a_sl], P[b_sl]
        have = (np.abs(na).sum(-1) > 0) & (np.abs(nb).sum(-1) > 0)
        bend = np.sum(na * nb, axis=-1) < cos
        concave = np.sum((na - nb) * (xa - xb), axis=-1) < 0
        out[c_sl] |= have & bend & concave
    return out


def _far_side(z: np.ndarray, ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
    """(H, W) bool: the farther pixel of every pair with a depth edge between them (both with depth)."""
    out = np.zeros(z.shape, dtype=bool)
    both = ex & (z[:, 1:] > 0) & (z[:, :-1] > 0)
    right_far = z[:, 1:] > z[:, :-1]
    out[:, 1:] |= both & right_far
    out[:, :-1] |= both & ~right_far
    both = ey & (z[1:, :] > 0) & (z[:-1, :] > 0)
    down_far = z[1:, :] > z[:-1, :]
    out[1:, :] |= both & down_far
    out[:-1, :] |= both & ~down_far
    return out


def _regrow(labels: np.ndarray, left_out: np.ndarray, ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
    """Give each ``left_out`` pixel the label of a 4-neighbour it has no depth edge to (one pass), unless it
    has a depth edge to another pixel of that label."""
    out = labels.copy()
    for dv, du in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        take = left_out & (out == 0)
        nb = np.zeros_like(labels)
        ok = np.zeros(labels.shape, dtype=bool)
        if du == 1:
            nb[:, :-1], ok[:, :-1] = labels[:, 1:], ~ex
        elif du == -1:
            nb[:, 1:], ok[:, 1:] = labels[:, :-1], ~ex
        elif dv == 1:
            nb[:-1, :], ok[:-1, :] = labels[1:, :], ~ey
        else:
            nb[1:, :], ok[1:, :] = labels[:-1, :], ~ey
        sel = take & ok & (nb > 0)
        out[sel] = nb[sel]
    # a regrown pixel with a depth edge to a pixel of its own component leaves it again: no mask crosses an edge
    back = left_out & (out > 0)
    bad = np.zeros(labels.shape, dtype=bool)
    same_x = ex & (out[:, 1:] == out[:, :-1]) & (out[:, 1:] > 0)
    bad[:, 1:] |= same_x & back[:, 1:]
    bad[:, :-1] |= same_x & back[:, :-1]
    same_y = ey & (out[1:, :] == out[:-1, :]) & (out[1:, :] > 0)
    bad[1:, :] |= same_y & back[1:, :]
    bad[:-1, :] |= same_y & back[:-1, :]
    out[bad] = 0
    return out


def _band(plane: Plane, P: np.ndarray, z: np.ndarray, band_min: np.ndarray, config: GeometricMaskConfig):
    """``(h, band_min, band)`` (H, W): the height above ``plane`` (-inf without depth), the band's floor
    ``band_min`` (a few noise sigmas, from the depth alone: the same for every plane) and the pixels in the
    band."""
    h = np.where(z > 0, plane.height_m(P.reshape(-1, 3)).reshape(z.shape), -np.inf)
    return h, band_min, (z > 0) & (h > band_min) & (h < config.band_max_m)


def _objects_on(plane: Plane, P: np.ndarray, z: np.ndarray, f_px: float, far: np.ndarray, ex, ey,
                other_surfaces: np.ndarray, surface: np.ndarray, config: GeometricMaskConfig, banded: tuple):
    """(labels (H, W) int32 of the accepted components, their point sets, the rejected ones' reasons).
    ``other_surfaces`` (H, W) bool: pixels on other planes larger than an object (walls, a partition, a base
    plate), which are never part of an object. ``banded``: :func:`_band` of this plane."""
    valid = z > 0
    h, band_min, band = banded
    free = valid & ~far & ~other_surfaces
    band = band & ~other_surfaces
    lab, n = ndimage.label(band & ~far)  # 4-connected
    lab = _regrow(lab, band & far, ex, ey)
    if n == 0:
        return lab.astype(np.int32), [], []
    # what passes through the plane's level (a chair's back in front of a table): its component among all
    # pixels off the plane reaches well below the plane
    lab2, n2 = ndimage.label(free & ~surface & (h < config.band_max_m))
    low2 = np.zeros(n2 + 1)
    if n2:
        low2[1:] = ndimage.minimum(h, lab2, index=np.arange(1, n2 + 1))
    lowest = np.zeros(n + 1)
    hit = (lab > 0) & (lab2 > 0)
    np.minimum.at(lowest, lab[hit], low2[lab2[hit]])
    crossing = lowest < -config.crossing_m
    idx = np.flatnonzero(lab.ravel())
    ids = lab.ravel()[idx]
    order = np.argsort(ids, kind="stable")
    idx, ids = idx[order], ids[order]
    starts = np.searchsorted(ids, np.arange(1, n + 1))
    ends = np.searchsorted(ids, np.arange(1, n + 1), side="right")
    H, W = z.shape
    # in-plane axes for the extent
    a = np.cross(plane.normal_cam, [1.0, 0.0, 0.0] if abs(plane.normal_cam[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(plane.normal_cam, a)
    keep = np.zeros(n + 1, dtype=bool)
    standing = _standing(lab, n, surface, valid, config.ring_px, config.stand_fraction)
    points, dropped = [], []
    flat_P, flat_z, flat_h, flat_bmin = P.reshape(-1, 3), z.ravel(), h.ravel(), band_min.ravel()
    for k in range(n):
        pix = idx[starts[k]:ends[k]]
        zz = flat_z[pix]
        area = float(np.sum(np.square(zz / f_px)))
        if area < config.min_area_m2:
            dropped.append((k + 1, f"area {area * 1e4:.1f} cm^2 < {config.min_area_m2 * 1e4:.1f}"))
            continue
        r, c = np.divmod(pix, W)
        if not config.keep_border and (r.min() == 0 or c.min() == 0 or r.max() == H - 1 or c.max() == W - 1):
            dropped.append((k + 1, "touches the image border"))
            continue
        pts = flat_P[pix].astype(np.float64)
        lo, hi = np.percentile(np.stack([pts @ a, pts @ b, flat_h[pix]], axis=1), [1, 99], axis=0)
        ext = float(np.linalg.norm(hi - lo))
        if ext > config.max_extent_m:
            dropped.append((k + 1, f"extent {ext:.2f} m > {config.max_extent_m:g}"))
            continue
        if not standing[k + 1]:
            dropped.append((k + 1, f"does not stand on the plane (under {config.stand_fraction:g} of its ring is its surface)"))
            continue
        if crossing[k + 1]:
            dropped.append((k + 1, "passes through the plane (continues below it)"))
            continue
        bottom = float(np.percentile(flat_h[pix] - flat_bmin[pix], 2))
        if bottom > config.contact_m:
            dropped.append((k + 1, f"floats {bottom:.3f} m above the band"))
            continue
        keep[k + 1] = True
        points.append(pts)
    return np.where(keep[lab], lab, 0).astype(np.int32), points, dropped


def _standing(lab: np.ndarray, n: int, surface: np.ndarray, valid: np.ndarray, ring_px: int, stand_frac: float) -> np.ndarray:
    """(n + 1,) bool per label: at least ``stand_frac`` of the pixels in a ``ring_px`` ring around the
    component (those with depth) are on the plane's ``surface``: it stands on it rather than in front of
    another one."""
    grown = ndimage.grey_dilation(lab, size=(2 * ring_px + 1, 2 * ring_px + 1))
    ring = (lab == 0) & (grown > 0) & valid
    g = grown[ring]
    on = np.bincount(g, weights=surface[ring].astype(float), minlength=n + 1)
    return on >= stand_frac * np.maximum(np.bincount(g, minlength=n + 1), 1)


def geometric_masks(depth_m: np.ndarray, K: np.ndarray, config: GeometricMaskConfig = GeometricMaskConfig()) -> MaskResult:
    """Instance masks of the objects standing on the supporting plane of a depth image ``depth_m`` (H, W)
    metres (0 = no reading) with pinhole ``K`` (3, 3); see the module docstring."""
    z = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, 0).astype(np.float64)
    valid = z > 0
    if valid.sum() < 3:
        return MaskResult(np.zeros(z.shape, np.int32), None)
    K = np.asarray(K, dtype=np.float64)
    f_px = 0.5 * (K[0, 0] + K[1, 1])
    P = backproject(z.astype(np.float32), K).astype(np.float64)
    pts = P[valid]
    if len(pts) > config.max_points:  # a regular subsample (not a seeded one): the same points whatever the seed
        pts = pts[:: int(np.ceil(len(pts) / config.max_points))]
    z_med = float(np.median(z[valid]))
    dist = 3.0 * float(config.sigma_m(z_med))
    min_inl = max(50, len(pts) // 50)
    planes = candidate_planes(pts, dist, max_planes=config.max_planes, min_inliers=min_inl,
                              iterations=config.plane_iterations, seed=config.seed)
    if not planes:
        return MaskResult(np.zeros(z.shape, np.int32), None)
    ex, ey = depth_edges(z, f_px, config)
    far = _far_side(z, ex, ey)
    g = int(np.ceil(4.0 * config.sigma_m(z_med) * f_px / z_med))  # normals' baseline: 4 sigma of the noise
    far_edges = far
    surfaces = [_surface(pl, P, z, f_px, far_edges, dist, config.max_extent_m) for pl in planes]

    def other_surfaces(band: np.ndarray, own: np.ndarray) -> np.ndarray:
        # the other planes' surfaces whose part in this plane's band (H, W) is larger than an object or touches
        # the image border (a partition, a base plate), not those that are an object's face (a box's top)
        out = np.zeros(z.shape, dtype=bool)
        for sj in surfaces:
            part = sj & band & ~own
            if not part.any():
                continue
            pts = P[part]
            border = part[0].any() or part[-1].any() or part[:, 0].any() or part[:, -1].any()
            if border or float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) > config.max_extent_m:
                out |= sj & ~own
        return out

    if g <= config.crease_max_px:  # objects are also cut at concave creases; surfaces only at depth edges
        far = far | concave_creases(P, valid, g, config.crease_deg)
    band_min = np.maximum(config.band_min_m, config.band_min_sigma * config.sigma_m(z))

    def objects_on(pl: Plane, own: np.ndarray):
        """What stands on ``pl`` whose own surface is ``own``: (labels, objects' points, dropped)."""
        banded = _band(pl, P, z, band_min, config)
        return _objects_on(pl, P, z, f_px, far, ex, ey, other_surfaces(banded[2], own), own, config, banded)

    best = None
    scores = []
    for i, pl in enumerate(planes):
        if not surfaces[i].any():  # it only slices through things: nothing can stand on it
            scores.append((0.0, 0))
            continue
        lab, objs, dropped = objects_on(pl, surfaces[i])
        # the plane the objects stand on: the most object area standing on it (ring test), then the most objects
        score = (round(sum(float(np.sum(np.square(o[:, 2] / f_px))) for o in objs) * 1e4, 1), len(objs))
        scores.append(score)
        if best is None or score > best[0]:
            best = (score, i, lab, dropped)
    if best is None:
        return MaskResult(np.zeros(z.shape, np.int32), None, len(planes), tuple(scores))
    _, i, lab, dropped = best
    # the chosen plane refit on every pixel near it (not the seeded subsample), and the objects found again on
    # it: the masks then do not depend on the subsample or on which near-equal RANSAC plane was returned
    allp = P[valid]
    plane = refit_plane(allp, np.flatnonzero(np.abs(planes[i].height_m(allp)) < dist), dist, 3)
    own = _surface(plane, P, z, f_px, far_edges, dist, config.max_extent_m)
    lab, _, dropped = objects_on(plane, own)
    return MaskResult(renumber_reading_order(lab), plane, len(planes), tuple(scores), tuple(dropped))


def _surface(plane: Plane, P: np.ndarray, z: np.ndarray, f_px: float, far: np.ndarray, dist_m: float,
             max_extent_m: float) -> np.ndarray:
    """(H, W) bool: the plane's surface, the connected regions of pixels within ``dist_m`` of it that span more
    than ``max_extent_m`` and cover at least ``(max_extent_m / 3)^2`` (a table, a wall, a partition, a base
    plate: larger than any object), cut at depth
    edges (``far``: their farther pixels). A plane that only slices through objects, or a box's top face, has
    none."""
    on = (z > 0) & (np.abs(plane.height_m(P.reshape(-1, 3)).reshape(z.shape)) < dist_m)
    lab, n = ndimage.label(on & ~far)
    if n == 0:
        return on
    idx = np.arange(1, n + 1)
    lo = np.stack([ndimage.minimum(P[..., k], lab, idx) for k in range(3)], axis=1)
    hi = np.stack([ndimage.maximum(P[..., k], lab, idx) for k in range(3)], axis=1)
    # large both ways: longer than an object and with the area of a square a third of that on a side (the strip
    # where a plane that slices through objects meets the table is long but thin)
    area = ndimage.sum(np.square(z / f_px), lab, idx)
    big = np.zeros(n + 1, dtype=bool)
    big[1:] = (np.linalg.norm(hi - lo, axis=1) > max_extent_m) & (area > (max_extent_m / 3) ** 2)
    return big[lab]


class GeometricSegmenter:
    """What stands on the supporting plane, from the depth alone (no learned model; :func:`geometric_masks`).

    Segmenter ``geometric`` (:data:`rotenv.registry.SEGMENTERS`): options are :class:`GeometricMaskConfig`'s;
    ``segmenter(rgb, depth_m, K)`` -> (H, W) int32 instance ids (0 background, 1..k in reading order)."""

    options = GeometricMaskConfig

    def __init__(self, **settings) -> None:
        self.config = GeometricMaskConfig(**settings)

    def __call__(self, rgb: np.ndarray, depth_m: np.ndarray, K: np.ndarray) -> np.ndarray:
        return geometric_masks(depth_m, K, self.config).instance


__all__ = ["GeometricMaskConfig", "GeometricSegmenter", "MaskResult", "depth_edges", "geometric_masks"]
