"""The homography (constant-FOV crop) protocol of the paper (docs/protocol.md; arXiv 2606.22987, Eqs. 2-4).

One wide-FOV *source* view is rendered at the reference camera pose; each rotated view is synthesised from
it by inverse warping into a fixed *target* crop. For a target pixel ``u`` (homogeneous ``(u, v, 1)``)::

    r   = normalise(K_t^-1 u)          # the target ray, in the rotated camera frame
    u_s = Pi_s(R_a^T r)                # the same ray in the reference (source) frame, projected
        ~ K_s R_a^T K_t^-1 u           # pinhole case: H_{s<-a} = K_s R_a^T K_t^-1

``R_a`` is the paper's rotation from the reference to the rotated camera frame,
``rotenv.camera.R_rot_ref_from_action(a)`` (points map ``x_a = R_a x_0``). ``K_t``, the crop and the output
size never change with ``a``.

Sampling (docs/protocol.md): RGB bilinearly (``cv2.remap``, ``BORDER_CONSTANT`` 0); instance ids and source
depth by nearest neighbour; the target depth is *recomputed* as the z of the rotated 3D point,
``X_src = depth_s(u_s') K_s^-1 (u_s', 1)`` at the nearest source pixel ``u_s'``, ``depth_t = (R_a X_src)_z``,
not the warped source z (which would be the depth along the wrong axis).

Defaults scale the paper's ADT set-up (1408 px images: source f = 610.94 px, 98.1 deg; target f = 1300 px,
56.9 deg) to the env's image width ``W`` (:meth:`HomographyConfig.paper`): the target has focal
``1300 * W / 1408`` px (56.9 deg horizontally; at 640x480 f = 590.91 px, 56.9 x 44.2 deg), square pixels and
the principal point at the image centre; the source has focal ``f_t * 610.94 / 1300`` and a square image
covering 98.1 deg, principal point at its centre (at 640x480: f = 277.70 px, 641 x 641 px). Both are of the
form MuJoCo renders (a ``fovy`` camera has square pixels and the principal point at the image centre), so
the source, and the true re-render of the target that :mod:`rotenv.protocols.check` compares against, are
rendered with the wrist camera and a temporarily changed ``cam_fovy`` (:func:`render_at_fovy`). The target
is *not* the wrist camera's own 54.8 x 42.5 deg: in ``homography`` mode the env's observation intrinsics are
the target's. :func:`homography_config` reads the protocol's ``rotation_kwargs`` (:class:`HomographyOptions`: other
target FOVs or explicit target / source intrinsics).
"""
from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np

from rotenv.camera import Intrinsics
from rotenv.config import is_finite_number, is_int
from rotenv.errors import InvalidConfigError
from rotenv.sim.render import Frame

#: The paper's ADT cameras (pixels at a 1408 px image side, degrees).
PAPER_IMAGE_PX = 1408
PAPER_SOURCE_FOCAL_PX = 610.94
PAPER_TARGET_FOCAL_PX = 1300.0
PAPER_SOURCE_FOV_DEG = 98.1
PAPER_TARGET_FOV_DEG = 56.9

_INTRINSICS_KEYS = ("fx", "fy", "cx", "cy", "width", "height")

#: Default safety margin (source pixels): a target pixel is valid only if its source sample lies at least
#: this far inside the outermost source pixel centres (so bilinear sampling never blends in the black border).
VALID_MARGIN_PX = 1.0
_EPS_PX = 1e-3  # float slack of the in-image test (K_s K_t^-1 round trips are not bit-exact)


def fov_deg(size_px: int, f_px: float) -> float:
    return math.degrees(2.0 * math.atan(size_px / (2.0 * f_px)))


def _as_intrinsics(x, name: str) -> Intrinsics:
    if not isinstance(x, Intrinsics):
        raise InvalidConfigError(f"{name} must be a rotenv.camera.Intrinsics, got {type(x).__name__}: {x!r}")
    return x


@dataclass(frozen=True)
class HomographyConfig:
    """Source (wide, rendered once) and target (the fixed crop the env returns) intrinsics.

    Validated: the source field of view must exceed the target's both horizontally and vertically (else a
    rotated crop could not even contain the unrotated one)."""

    source: Intrinsics
    target: Intrinsics

    def __post_init__(self) -> None:
        s = _as_intrinsics(self.source, "source")
        t = _as_intrinsics(self.target, "target")
        fs = (fov_deg(s.width, s.fx), fov_deg(s.height, s.fy))
        ft = (fov_deg(t.width, t.fx), fov_deg(t.height, t.fy))
        if not (fs[0] > ft[0] and fs[1] > ft[1]):
            raise InvalidConfigError(
                f"homography source field of view {fs[0]:.2f} x {fs[1]:.2f} deg (f = {s.fx:.2f}, {s.fy:.2f} px, "
                f"{s.width}x{s.height}) must exceed the target's {ft[0]:.2f} x {ft[1]:.2f} deg "
                f"(f = {t.fx:.2f}, {t.fy:.2f} px, {t.width}x{t.height})")

    @property
    def source_fov_deg(self) -> tuple[float, float]:
        """(horizontal, vertical) field of view of the source, degrees."""
        return fov_deg(self.source.width, self.source.fx), fov_deg(self.source.height, self.source.fy)

    @property
    def target_fov_deg(self) -> tuple[float, float]:
        return fov_deg(self.target.width, self.target.fx), fov_deg(self.target.height, self.target.fy)

    @classmethod
    def default_for(cls, target: Intrinsics, source_fov_deg: float = PAPER_SOURCE_FOV_DEG,
                    focal_ratio: float = PAPER_SOURCE_FOCAL_PX / PAPER_TARGET_FOCAL_PX) -> "HomographyConfig":
        """The paper's protocol scaled to ``target``: source focal ``f_s = f_t * 610.94 / 1300`` (``f_t`` =
        the target's ``fy``, MuJoCo's ``fovy`` axis), square source of side ``ceil(2 f_s tan(98.1/2 deg))``
        with the principal point at its centre. For the env's 640x480 wrist camera (fovy 42.5 deg,
        f_t = 617.16 px): f_s = 290.03 px, 669 x 669 px."""
        target = _as_intrinsics(target, "target")
        if not (0.0 < source_fov_deg < 180.0 and focal_ratio > 0.0):
            raise InvalidConfigError(f"source_fov_deg must be in (0, 180) and focal_ratio > 0, got "
                                     f"{source_fov_deg}, {focal_ratio}")
        f_s = float(target.fy) * focal_ratio
        size = int(math.ceil(2.0 * f_s * math.tan(math.radians(source_fov_deg) / 2.0)))
        c = (size - 1) / 2.0
        return cls(source=Intrinsics(f_s, f_s, c, c, size, size), target=target)

    @classmethod
    def paper(cls, width: int, height: int) -> "HomographyConfig":
        """The default of the env's ``homography`` mode: :func:`paper_target` and its
        :meth:`default_for` source. At 640x480: target f = 590.91 px (56.9 x 44.2 deg), source f = 277.70 px,
        641 x 641 px (98.1 deg)."""
        return cls.default_for(paper_target(width, height))


def paper_target(width: int, height: int) -> Intrinsics:
    """The paper's target camera (f = 1300 px at 1408 px, 56.9 deg) scaled to a ``width`` x ``height`` image:
    ``f = 1300 * width / 1408`` px, square pixels, principal point at the image centre."""
    width, height = _image_size(width, height)
    f = PAPER_TARGET_FOCAL_PX * width / PAPER_IMAGE_PX
    return Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)


def target_from_hfov(hfov_deg: float, width: int, height: int) -> Intrinsics:
    """A target of horizontal field of view ``hfov_deg`` over ``width`` px: square pixels, principal point at
    the image centre (so MuJoCo can render it)."""
    width, height = _image_size(width, height)
    if not (is_finite_number(hfov_deg) and 0.0 < float(hfov_deg) < 180.0):
        raise InvalidConfigError(f"rotation_kwargs['target_hfov_deg'] must be a number of degrees in (0, 180), "
                                 f"got {hfov_deg!r}")
    f = 0.5 * width / math.tan(math.radians(float(hfov_deg)) / 2.0)
    return Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)


def _image_size(width, height) -> tuple[int, int]:
    if not all(is_int(v) and v > 0 for v in (width, height)):
        raise InvalidConfigError(f"image size must be two positive ints, got width={width!r}, height={height!r}")
    return int(width), int(height)


def _intrinsics_from_mapping(d, name: str, width: int | None = None, height: int | None = None) -> Intrinsics:
    """``Intrinsics`` from the dict ``d`` of ``rotation_kwargs[name]``; with ``width``/``height`` given
    they are the env's image size (``d`` may repeat them, but only with those values)."""
    required = ("fx", "fy", "cx", "cy") if width is not None else _INTRINSICS_KEYS
    allowed = _INTRINSICS_KEYS
    what = f"rotation_kwargs[{name!r}]"
    if not isinstance(d, Mapping):
        raise InvalidConfigError(f"{what} must be a dict with keys {list(required)} (pixels), got "
                                 f"{type(d).__name__}: {d!r}")
    unknown = sorted(set(d) - set(allowed))
    missing = [k for k in required if k not in d]
    if unknown or missing:
        raise InvalidConfigError(f"{what}: unknown keys {unknown}, missing keys {missing}; allowed keys: "
                                 f"{list(required)}" + (f" (width, height must be the env's {width}x{height})"
                                                        if width is not None else ""))
    vals = dict(d)
    if width is not None:
        for k, v in (("width", width), ("height", height)):
            if k in vals and vals[k] != v:
                raise InvalidConfigError(f"{what}[{k!r}] = {vals[k]!r}, but the target crop is the env's image "
                                         f"size {width}x{height}; change the env's width/height instead")
        vals.update(width=width, height=height)
    bad = [k for k in ("fx", "fy", "cx", "cy") if not is_finite_number(vals[k])]
    bad += [k for k in ("width", "height") if not (is_int(vals[k]) and vals[k] > 0)]
    if bad:
        raise InvalidConfigError(f"{what}: {', '.join(f'{k}={vals[k]!r}' for k in bad)} invalid; fx, fy, cx, cy "
                                 "must be finite numbers (pixels), width, height positive ints")
    try:
        return Intrinsics(**{k: (int(vals[k]) if k in ("width", "height") else float(vals[k]))
                             for k in _INTRINSICS_KEYS})
    except (TypeError, ValueError) as e:
        raise InvalidConfigError(f"{what} = {dict(d)!r} is not valid intrinsics ({e}); allowed keys: "
                                 f"{list(required)}") from e


@dataclass(frozen=True)
class CropOptions:
    """The target crop of the rotated views (``rotation_kwargs`` of ``frames``; ``homography`` adds ``source``).

    Attributes:
        target_hfov_deg: horizontal FOV of the target crop in degrees, in (0, 180); square pixels, principal
            point at the image centre (default: the paper's f = 1300 px at 1408 px, 56.9 deg).
        target: explicit target intrinsics ``{fx, fy, cx, cy}`` in pixels (width, height are the env's image
            size). Give ``target`` or ``target_hfov_deg``, not both.
    """

    target_hfov_deg: float | None = field(default=None, metadata={
        "default_text": "56.87 (the paper's f = 1300 px at 1408 px)"})
    target: dict | None = field(default=None, metadata={"default_text": "(from target_hfov_deg)"})

    def __post_init__(self) -> None:
        if self.target is not None and self.target_hfov_deg is not None:
            raise InvalidConfigError(f"give either 'target' or 'target_hfov_deg', not both (got target={self.target!r}, "
                                     f"target_hfov_deg={self.target_hfov_deg!r})")


@dataclass(frozen=True)
class HomographyOptions(CropOptions):
    """``rotation_kwargs`` of ``homography``: the target crop (:class:`CropOptions`) and the wide source view.

    Attributes:
        source: explicit source intrinsics ``{fx, fy, cx, cy, width, height}`` in pixels, MuJoCo-renderable
            (fx == fy, cx == (width-1)/2, cy == (height-1)/2; default: the paper's 98.1 deg square source,
            focal 610.94/1300 of the target's).
    """

    source: dict | None = field(default=None, metadata={
        "default_text": "(the paper's 98.1 deg square view, focal 610.94/1300 of the target's)"})


def crop_target(options: CropOptions, width: int, height: int) -> Intrinsics:
    """The target crop's intrinsics at ``width`` x ``height`` (the paper's camera unless ``options`` say)."""
    width, height = _image_size(width, height)
    if options.target is not None:
        return _intrinsics_from_mapping(options.target, "target", width, height)
    if options.target_hfov_deg is not None:
        return target_from_hfov(options.target_hfov_deg, width, height)
    return paper_target(width, height)


def homography_config(options: HomographyOptions, width: int, height: int) -> HomographyConfig:
    """The validated :class:`HomographyConfig` of ``options`` whose target crop is ``width`` x ``height``;
    default options give :meth:`HomographyConfig.paper`. Raises :class:`~rotenv.errors.InvalidConfigError`
    naming the key."""
    target = crop_target(options, width, height)
    if options.source is not None:
        return HomographyConfig(source=_intrinsics_from_mapping(options.source, "source"), target=target)
    return HomographyConfig.default_for(target)


def _K(K) -> np.ndarray:
    K = K.K if isinstance(K, Intrinsics) else np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise InvalidConfigError(f"intrinsics must be a finite (3, 3) matrix or Intrinsics, got shape {K.shape}")
    return K


@functools.lru_cache(maxsize=8)
def _target_rays_cached(K_key: tuple, width: int, height: int) -> np.ndarray:
    K = np.array(K_key, dtype=np.float64).reshape(3, 3)
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    rays = pix @ np.linalg.inv(K).T
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    rays.setflags(write=False)
    return rays


def target_rays(K_t, out_size: tuple[int, int]) -> np.ndarray:
    """Unit rays ``r = normalise(K_t^-1 u)`` (H*W, 3) float64 of the target pixels (row-major), in the
    target (rotated) camera frame: the paper's Eq. 2 literally. Cached per (K_t, size)."""
    K = _K(K_t)
    return _target_rays_cached(tuple(K.ravel().tolist()), int(out_size[0]), int(out_size[1]))


@functools.lru_cache(maxsize=8)
def _pixel_grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    u = np.arange(width, dtype=np.float32)[None, :]
    v = np.arange(height, dtype=np.float32)[:, None]
    u.setflags(write=False)
    v.setflags(write=False)
    return u, v


def homography_matrix(K_s, K_t, R_a: np.ndarray) -> np.ndarray:
    """``H_{s<-a} = K_s R_a^T K_t^-1`` (3, 3): target pixel -> source pixel, homogeneous (paper Eq. 4)."""
    return _K(K_s) @ np.asarray(R_a, dtype=np.float64).T @ np.linalg.inv(_K(K_t))


def source_coords(K_s, K_t, R_a: np.ndarray, out_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source sampling location of every target pixel: ``x, y`` (H, W) float32 source pixel coordinates and
    ``w`` (H, W) float32, the homogeneous scale (``> 0`` iff the ray is in front of the source camera).

    Eq. 2 with ``r = normalise(K_t^-1 u)`` and Eq. 4 give the same ``x, y``: a pinhole projection ignores
    the positive scale of the ray, so the rays need no normalisation and the map is affine in (u, v) up to
    the division: three broadcast planes over a cached pixel grid."""
    w_px, h_px = int(out_size[0]), int(out_size[1])
    H = homography_matrix(K_s, K_t, R_a).astype(np.float32)
    u, v = _pixel_grid(w_px, h_px)
    px = H[0, 0] * u + (H[0, 1] * v + H[0, 2])
    py = H[1, 0] * u + (H[1, 1] * v + H[1, 2])
    pw = H[2, 0] * u + (H[2, 1] * v + H[2, 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_w = np.float32(1.0) / pw
    px *= inv_w
    py *= inv_w
    return px, py, pw


def warp_view(src: Frame, K_s, K_t, R_a: np.ndarray, out_size: tuple[int, int],
              margin_px: float = VALID_MARGIN_PX) -> tuple[Frame, np.ndarray]:
    """The rotated view synthesised from the source frame (paper Eqs. 2-4).

    ``src``: source :class:`Frame` (Hs, Ws); ``K_s``, ``K_t``: (3, 3) or :class:`Intrinsics` of source and
    target; ``R_a`` (3, 3): reference -> rotated frame (``R_rot_ref_from_action(a)``); ``out_size`` =
    ``(width, height)`` of the target (cv2's dsize order); ``margin_px``: see :data:`VALID_MARGIN_PX`.

    Returns the target :class:`Frame` (rgb (H, W, 3) uint8 bilinear; instance (H, W) int32 nearest;
    depth_m (H, W) float32, the planar z in the *rotated* frame of the nearest source pixel's 3D point) and
    ``valid`` (H, W) bool: the source sample lies in front of the source camera and inside the source image
    at least ``margin_px`` from its outermost pixel centres. Outside ``valid`` rgb, depth and instance are 0.
    """
    Ks = _K(K_s)
    R = np.asarray(R_a, dtype=np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise InvalidConfigError(f"R_a must be a finite (3, 3) rotation, got shape {R.shape}")
    hs, ws = src.depth_m.shape
    if src.rgb.shape != (hs, ws, 3) or src.instance.shape != (hs, ws):
        raise InvalidConfigError(f"source frame images disagree in shape: rgb {src.rgb.shape}, depth "
                                 f"{src.depth_m.shape}, instance {src.instance.shape}")
    x, y, pw = source_coords(Ks, K_t, R, out_size)
    lo = np.float32(margin_px - _EPS_PX)
    valid = (pw > 0) & (x >= lo) & (x <= np.float32(ws - 1) - lo) & (y >= lo) & (y <= np.float32(hs - 1) - lo)
    invalid = ~valid
    x[invalid] = -2.0  # outside: remap reads the constant border, nearest reads pixel 0 (zeroed below)
    y[invalid] = -2.0

    rgb = cv2.remap(src.rgb, x, y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=0)
    xr = np.rint(x)  # nearest source pixel, float32 (exact small integers)
    yr = np.rint(y)
    flat = yr.astype(np.int32) * np.int32(ws) + xr.astype(np.int32)
    flat[invalid] = 0
    inst = np.take(src.instance.reshape(-1), flat)
    d_s = np.take(src.depth_m.reshape(-1), flat)
    # z of R_a X_src, X_src = d_s K_s^-1 (xr, yr, 1): a dot product with one row vector
    wz = (R[2] @ np.linalg.inv(Ks)).astype(np.float32)
    depth = d_s * (wz[0] * xr + (wz[1] * yr + wz[2]))
    inst[invalid] = 0
    depth[invalid] = 0.0
    rgb[invalid] = 0
    return Frame(rgb=rgb, depth_m=depth.astype(np.float32, copy=False),
                 instance=inst.astype(np.int32, copy=False)), valid


