"""Physical check of the homography protocol: homography views against true re-renders (docs/protocol.md).

For each (seed, axis, angle) the check renders

(a) the homography view: the reference *source* render (wide FOV, :mod:`rotenv.protocols.crop`) warped by
    ``H = K_s R_a^T K_t^-1`` into the fixed target crop, and
(b) a true re-render of the wrist camera rotated by the same angle about its optical centre (the env's
    :class:`~rotenv.protocols.camera.CameraRotator`), with the *target* intrinsics: ``model.cam_fovy`` is set to the
    target's vertical FOV for the render and restored (:func:`rotenv.protocols.homography.render_at_fovy`; the default
    target is the paper's 56.9 deg, not the wrist camera's 54.8 x 42.5 deg),

and compares them on the pixels valid in both (homography valid mask and true depth > 0). Segmentation
agreement is reported twice: over all those pixels (``seg_agreement``, dominated by the background, id 0,
which is easy to agree on) and over the *object* pixels only (``seg_agreement_objects``: an object id in
either view), the stricter number.

What should agree and why some of it does not exactly. The headlight is off and the scene has only
world-fixed directional lights, and the camera rotates about its optical centre, so every surface point is
seen from the same eye position with the same lighting: the two views are a pure rotation of one another
and differ only by resampling. Geometry is then exact up to the source's pixel grid: ids and depth are taken
from the *nearest* source pixel (as the protocol prescribes, so ids and depths never blend across object
boundaries), and the paper's source focal length is 610.94/1300 = 0.47 of the target's, so a source pixel
covers about 2.1 target pixels. That quantisation is the whole error budget:

* segmentation disagrees only in a band of about one target pixel along object outlines (relative to the
  object pixels alone that band is a few per cent, hence the lower :data:`SEG_OBJECT_AGREEMENT_MIN`);
* the recomputed depth is the z of a true surface point up to half a source pixel beside the target ray, so
  its error is the surface's depth slope times that offset: sub-millimetre at 640x480 (largest at pitch +20,
  where the table is seen most obliquely), and twice that at 320x240, where the same angular quantisation
  spans twice the distance on the surface -- the 1 mm median bound is stated for the env's 640x480 default;
* RGB differs more: the homography view is a bilinear upsampling (blur) of a 0.47x-resolution source,
  MuJoCo rasterises edges without antialiasing in the ``fast`` profile (aliasing differs at the two
  resolutions), and cv2's bilinear weights are quantised to 1/32 px. 640x480 gives 31.6-35.4 dB on the
  tabletop scene (seeds 0-7, the paper's 56.9 deg target); :data:`RGB_PSNR_MIN_DB` is 1.5 dB below the worst.

A separate geometry check removes the quantisation: the source point map, interpolated *bilinearly* at the
exact sampling location, rotated by ``R_a``, must give the true depth to within micrometres (median over
pixels whose ids agree). It catches a convention error (half-pixel principal point, a transposed ``R_a``,
a wrong source focal) that the 1 mm nearest-neighbour bound is too loose to see.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence

import cv2
import gymnasium as gym
import numpy as np
import pandas as pd

from rotenv.camera import AXES, R_rot_ref_from_action, backproject, rot_from_action
from rotenv.errors import InvalidConfigError, RotenvInputError
from rotenv.protocols.crop import HomographyConfig, source_coords, warp_view
from rotenv.protocols.homography import HomographySource, render_at_fovy

#: fraction of jointly valid pixels whose instance ids agree
SEG_AGREEMENT_MIN = 0.99
#: the same over the jointly valid pixels that show an object (id > 0) in either view. Measured 0.975-0.986
#: (tabletop, 640x480, seeds 0-7, every default angle, the paper's and the wrist camera's target): the
#: one-pixel outline band is 1.5-2.5 % of the object pixels; 0.95 allows twice that.
SEG_OBJECT_AGREEMENT_MIN = 0.95
#: median |depth_homography - depth_true| (m), nearest-neighbour depth recomputed in the rotated frame
DEPTH_MEDIAN_MAX_M = 1e-3
#: RGB PSNR (dB, peak 255) of the homography view against the true render (see the module docstring)
RGB_PSNR_MIN_DB = 30.0
#: median depth error (m) of the bilinearly interpolated, rotated source point map (geometry check)
DEPTH_LINEAR_MEDIAN_MAX_M = 1e-4

DEFAULT_ANGLES_DEG: Mapping[str, tuple[float, ...]] = {
    "roll": (-30, -15, 15, 30), "pitch": (-20, -10, 10, 20), "yaw": (-20, -10, 10, 20)}
#: the env is only needed for its scene, camera, renderer and homography config: the cheapest pipeline will do
DEFAULT_ENV_KWARGS = {"rotation_mode": "homography", "reconstructor": "oracle", "gar": False}
#: (width, height) the thresholds are stated for (the env's default, the D435 colour mode)
THRESHOLD_IMAGE_SIZE = (640, 480)

COLUMNS = ("seed", "axis", "angle_deg", "n_pixels", "n_object_pixels", "valid_fraction", "seg_agreement",
           "seg_agreement_objects", "rgb_psnr_db", "depth_err_median_m", "depth_err_p95_m",
           "depth_err_median_linear_m", "pass_seg", "pass_seg_objects", "pass_psnr", "pass_depth", "pass_geometry",
           "passed")


def _psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)) if a.size else float("nan")
    return float("inf") if mse == 0 else 10.0 * math.log10(255.0 ** 2 / mse)


def compare_homography_view(src_frame, cfg: HomographyConfig, true_frame, R_a: np.ndarray,
                            src_points: np.ndarray | None = None) -> dict:
    """Metrics of one homography view against the true render ``true_frame`` of the same rotation ``R_a``.
    ``src_points`` (Hs, Ws, 3): the source point map, if already computed."""
    t = cfg.target
    hom, valid = warp_view(src_frame, cfg.source, t, R_a, (t.width, t.height))
    m = valid & (true_frame.depth_m > 0)
    n = int(m.sum())
    same = hom.instance == true_frame.instance
    seg = float(np.mean(same[m])) if n else float("nan")
    mo = m & ((hom.instance > 0) | (true_frame.instance > 0))
    n_obj = int(mo.sum())
    seg_obj = float(np.mean(same[mo])) if n_obj else float("nan")
    err = np.abs(hom.depth_m[m].astype(np.float64) - true_frame.depth_m[m])
    # geometry check: bilinear point map at the exact source location, rotated; ids must agree there
    if src_points is None:
        src_points = backproject(src_frame.depth_m, cfg.source.K)
    x, y, _ = source_coords(cfg.source, t, R_a, (t.width, t.height))
    P = cv2.remap(np.ascontiguousarray(src_points, dtype=np.float32), x, y, interpolation=cv2.INTER_LINEAR,
                  borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    z_lin = P.reshape(-1, 3) @ np.asarray(R_a, dtype=np.float64)[2]
    ml = (m & (hom.instance == true_frame.instance)).reshape(-1)
    err_lin = np.abs(z_lin[ml] - true_frame.depth_m.reshape(-1)[ml])
    row = {
        "n_pixels": n,
        "n_object_pixels": n_obj,
        "valid_fraction": float(valid.mean()),
        "seg_agreement": seg,
        "seg_agreement_objects": seg_obj,
        "rgb_psnr_db": _psnr_db(hom.rgb[m], true_frame.rgb[m]),
        "depth_err_median_m": float(np.median(err)) if n else float("nan"),
        "depth_err_p95_m": float(np.percentile(err, 95)) if n else float("nan"),
        "depth_err_median_linear_m": float(np.median(err_lin)) if err_lin.size else float("nan"),
    }
    row["pass_seg"] = bool(row["seg_agreement"] >= SEG_AGREEMENT_MIN)
    # no object in view: nothing to disagree on
    row["pass_seg_objects"] = bool(n_obj == 0 or row["seg_agreement_objects"] >= SEG_OBJECT_AGREEMENT_MIN)
    row["pass_psnr"] = bool(row["rgb_psnr_db"] >= RGB_PSNR_MIN_DB)
    row["pass_depth"] = bool(row["depth_err_median_m"] < DEPTH_MEDIAN_MAX_M)
    row["pass_geometry"] = bool(row["depth_err_median_linear_m"] < DEPTH_LINEAR_MEDIAN_MAX_M)
    row["passed"] = (row["pass_seg"] and row["pass_seg_objects"] and row["pass_psnr"] and row["pass_depth"]
                     and row["pass_geometry"])
    return row


def check_env_views(env, angles_deg: Mapping[str, Sequence[float]] = DEFAULT_ANGLES_DEG,
                    cfg: HomographyConfig | None = None, seed: int | None = None) -> list[dict]:
    """Rows of :data:`COLUMNS` for an env that has been reset (unwrapped
    ``rotenv/FrankaWristRotation-v0``). ``cfg`` defaults to the env's own homography config
    (``env.protocol.homography_config``, ``rotation_mode="homography"``), else the paper's default at the env's image
    size (:meth:`HomographyConfig.paper`). The true views are re-rendered with ``cfg.target``'s intrinsics,
    which must be MuJoCo-renderable and of the env's image size. The camera (pose and ``cam_fovy``) is back
    at its reference afterwards."""
    for axis in angles_deg:
        if axis not in AXES:
            raise RotenvInputError(f"unknown rotation axis {axis!r}; known axes: {', '.join(AXES)}")
    w, h = env.source.render.width, env.source.render.height
    cfg = cfg or getattr(env.protocol, "homography_config", None) or HomographyConfig.paper(w, h)
    if (cfg.target.width, cfg.target.height) != (w, h):
        raise InvalidConfigError(f"the homography target is {cfg.target.width}x{cfg.target.height} px but the "
                                 f"env renders {w}x{h}; the true re-render needs the target's size")
    sc = env.source.scene
    model, data, cam = env.model, env.data, sc.camera_id
    # an env in homography mode rendered this source at reset already: reuse it rather than render it again
    proto = env.protocol
    own = getattr(proto, "source", None)
    reuse = own is not None and own.cfg == cfg and getattr(own, "frame", None) is not None
    hs = own if reuse else HomographySource(model, sc.geom_instance, cfg, profile=env.source.render.profile)
    # the true re-render: the wrist renderer, or in homography mode one at the target's size
    renderer = proto.target_renderer() if hasattr(proto, "target_renderer") else proto.renderer
    rotator = proto.rotator
    rows = []
    try:
        rotator.reset(data)
        src = hs.frame if reuse else hs.render_reference(data, cam)
        pts = backproject(src.depth_m, cfg.source.K)
        for axis, angles in angles_deg.items():
            for ang in angles:
                a = np.zeros(3)
                a[AXES.index(axis)] = math.radians(float(ang))
                rotator.set_rotation(data, rot_from_action(a))
                true = render_at_fovy(model, data, cam, renderer, cfg.target, "target")
                row = {"seed": seed, "axis": axis, "angle_deg": float(ang)}
                row.update(compare_homography_view(src, cfg, true, R_rot_ref_from_action(a), pts))
                rows.append(row)
    finally:
        rotator.reset(data)
        if not reuse:
            hs.close()
    return rows


def check_protocol(env_kwargs: Mapping | None = None, seeds: Sequence[int] = (0, 1),
                   angles_deg: Mapping[str, Sequence[float]] = DEFAULT_ANGLES_DEG) -> pd.DataFrame:
    """Homography views vs true re-renders, one row per (seed, axis, angle): columns :data:`COLUMNS`
    (depth errors in metres over the pixels valid in both views; pass flags against the module
    thresholds). ``env_kwargs`` go to ``gymnasium.make("rotenv/FrankaWristRotation-v0", ...)`` on top of
    :data:`DEFAULT_ENV_KWARGS` (so ``rotation_kwargs`` there choose the checked source/target).
    ``df.attrs`` holds the thresholds, the source/target intrinsics and ``notes``.

    The thresholds are stated for :data:`THRESHOLD_IMAGE_SIZE` (640x480); at another size the check still
    runs but warns (``UserWarning``, and a note in ``df.attrs["notes"]`` that the report prints): at 320x240
    the nearest-neighbour quantisation alone exceeds the 1 mm depth bound at pitch +10/+20 deg."""
    import rotenv  # noqa: F401  (registers the id)

    kw = {**DEFAULT_ENV_KWARGS, **dict(env_kwargs or {})}
    size = (int(kw.get("width", 640)), int(kw.get("height", 480)))
    notes = []
    if size != THRESHOLD_IMAGE_SIZE:
        notes.append(f"the thresholds are stated for {THRESHOLD_IMAGE_SIZE[0]}x{THRESHOLD_IMAGE_SIZE[1]}, not "
                     f"{size[0]}x{size[1]}: the nearest-neighbour quantisation of the source grows as the image "
                     "shrinks (at 320x240 it alone gives 1.0-1.6 mm median depth error at pitch +10/+20 deg), "
                     "so a FAIL at this size is not by itself a protocol error")
        warnings.warn("rotenv check protocol: " + notes[-1], UserWarning, stacklevel=2)
    env = gym.make(rotenv.ENV_ID, **kw).unwrapped
    rows: list[dict] = []
    cfg = None
    try:
        for seed in seeds:
            env.reset(seed=int(seed))
            cfg = getattr(env.protocol, "homography_config", None) or HomographyConfig.paper(*size)
            rows += check_env_views(env, angles_deg, cfg, seed=int(seed))
    finally:
        env.close()
    df = pd.DataFrame(rows, columns=list(COLUMNS))
    df.attrs.update(thresholds={"seg_agreement_min": SEG_AGREEMENT_MIN,
                                "seg_agreement_objects_min": SEG_OBJECT_AGREEMENT_MIN,
                                "depth_err_median_max_m": DEPTH_MEDIAN_MAX_M, "rgb_psnr_min_db": RGB_PSNR_MIN_DB,
                                "depth_err_median_linear_max_m": DEPTH_LINEAR_MEDIAN_MAX_M},
                    env_kwargs=kw, source=_describe(cfg.source) if cfg else None,
                    target=_describe(cfg.target) if cfg else None, notes=notes)
    return df


def _describe(K) -> str:
    return (f"{K.width}x{K.height} px, f = {float(K.fx):.2f} px, c = ({float(K.cx):.1f}, {float(K.cy):.1f}), "
            f"FOV {math.degrees(2 * math.atan(K.width / (2 * K.fx))):.1f} x "
            f"{math.degrees(2 * math.atan(K.height / (2 * K.fy))):.1f} deg")


def format_protocol_report(df: pd.DataFrame) -> str:
    """Markdown: one table per axis (a row per seed and angle) and an overall verdict."""
    lines = ["# Homography protocol vs true re-render", "",
             f"Thresholds: segmentation agreement >= {SEG_AGREEMENT_MIN} of the valid pixels and >= "
             f"{SEG_OBJECT_AGREEMENT_MIN} of the valid object pixels, median depth error < "
             f"{DEPTH_MEDIAN_MAX_M * 1e3:g} mm, RGB PSNR >= {RGB_PSNR_MIN_DB:g} dB, geometry check (bilinear "
             f"point map) median < {DEPTH_LINEAR_MEDIAN_MAX_M * 1e3:g} mm.", ""]
    if "source" in df.attrs and df.attrs.get("source"):
        lines += [f"Source: {df.attrs['source']}; target: {df.attrs['target']}.", ""]
    for note in df.attrs.get("notes") or ():
        lines += [f"**Note:** {note}.", ""]
    for axis in [a for a in AXES if a in set(df["axis"])] + sorted(set(df["axis"]) - set(AXES)):
        d = df[df["axis"] == axis].sort_values(["angle_deg", "seed"])
        lines += [f"## {axis}", "",
                  "| angle (deg) | seed | seg agreement | seg agreement (objects) | RGB PSNR (dB) | depth median (mm) "
                  "| depth p95 (mm) | geometry median (mm) | valid px | pass |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---:|"]
        for _, r in d.iterrows():
            lines.append(f"| {r.angle_deg:+g} | {r.seed} | {r.seg_agreement:.4f} | {r.seg_agreement_objects:.4f} | "
                         f"{r.rgb_psnr_db:.2f} | "
                         f"{r.depth_err_median_m * 1e3:.3f} | {r.depth_err_p95_m * 1e3:.3f} | "
                         f"{r.depth_err_median_linear_m * 1e3:.4f} | {r.valid_fraction:.3f} | "
                         f"{'yes' if r.passed else 'NO'} |")
        lines += ["", f"Worst on {axis}: seg agreement {d.seg_agreement.min():.4f} (objects "
                  f"{d.seg_agreement_objects.min():.4f}), PSNR {d.rgb_psnr_db.min():.2f} dB, "
                  f"median depth error {d.depth_err_median_m.max() * 1e3:.3f} mm.", ""]
    n, k = len(df), int(df["passed"].sum()) if len(df) else 0
    if n and k == n:
        lines.append(f"**Verdict: PASS** -- all {n} views agree with their true re-renders.")
    else:
        bad = df[~df["passed"]] if n else df
        which = ", ".join(f"{r.axis} {r.angle_deg:+g} (seed {r.seed})" for _, r in bad.iterrows())
        lines.append(f"**Verdict: FAIL** -- {n - k} of {n} views outside the thresholds: {which or 'no views'}.")
    return "\n".join(lines) + "\n"
