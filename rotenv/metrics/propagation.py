"""MDE-to-layout error propagation (docs/metrics.md; arXiv 2606.22987, Sec. "Layout", Eq. 8-9, Table III).

For each object-rotation pair, both sides are summarised by a *relative similarity* ``T = (R, t, s)``,
``x -> s R x + t``, in the reference camera frame (OpenCV: x right, y down, z forward), that maps the
reference view's result onto the rotated view's result after the known camera motion is undone:

* layout side: :func:`layout_relative`, ``X_rot_in_ref = T(X_ref)`` on corresponding canonical points;
* MDE side: the inverse of the SC-nIoD alignment ``A`` of :func:`rotenv.metrics.mde.sc_niod` (``A`` maps the
  rotated cloud onto the reference one, so ``A.inverse()`` maps the reference onto the rotated one), see
  :func:`mde_relative`.

Both then go through :func:`relative_channels`, and :func:`correlate` / :func:`propagation_table` give the
per-sweep-axis Pearson and Spearman correlations of matched channels (Eq. 9).
"""
from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Sequence

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv import so3

if TYPE_CHECKING:  # pandas and scipy.stats load on first use (a sweep worker never needs them)
    import pandas as pd

#: Error channels of Eq. 8, in the paper's order.
CHANNELS = ("t_y", "t_z", "r_yaw", "dr_norm", "dt_norm", "s_minus_1")


def relative_channels(
    R: np.ndarray,
    t: np.ndarray,
    s: float,
    L_diag: float,
    center: np.ndarray | None = None,
) -> dict[str, float]:
    """The channels of Eq. 8 of a relative similarity ``x -> s R x + t`` (reference camera frame).

    * ``r_yaw`` (degrees, signed): the component about the camera's y axis (rotenv's yaw axis, pointing down
      in the OpenCV frame, right-handed) of the axis-angle vector ``log R``;
    * ``dr_norm`` (degrees, >= 0): ``|log R|``, the geodesic angle of R;
    * translation channels use the displacement ``d = s R c + t - c`` of a point ``c`` (metres) under the
      similarity: ``t_y = d_y / L_diag`` (signed, + is down), ``t_z = d_z / L_diag`` (signed, + is away from
      the camera), ``dt_norm = |d| / L_diag``. ``center=None`` takes ``c = 0`` (the camera centre), so
      ``d = t``; pass the reference object's centre (``t_ref`` for a layout, the centroid of ``P_ref`` for a
      point cloud) to measure how far the object moved rather than a lever-arm effect of R and s about the
      camera centre (the paper does not say which point; we use the object centre in rotenv's pipeline);
    * ``s_minus_1`` (signed): ``s - 1``.

    ``L_diag`` (metres, > 0) is the bounding-box diagonal of the reference object cloud.
    """
    if not (np.isfinite(L_diag) and L_diag > 0):
        raise RotenvInputError(f"L_diag must be a positive length in metres, got {L_diag}")
    if not (np.isfinite(s) and s > 0):
        raise RotenvInputError(f"s must be a positive finite scale, got {s}")
    Rm = so3.project(np.asarray(R, dtype=np.float64))
    tv = np.asarray(t, dtype=np.float64).reshape(3)
    if center is None:
        d = tv
    else:
        c = np.asarray(center, dtype=np.float64).reshape(3)
        d = float(s) * Rm @ c + tv - c
    w = np.degrees(so3.log(Rm))
    return {
        "t_y": float(d[1] / L_diag),
        "t_z": float(d[2] / L_diag),
        "r_yaw": float(w[1]),
        "dr_norm": float(np.linalg.norm(w)),
        "dt_norm": float(np.linalg.norm(d) / L_diag),
        "s_minus_1": float(s) - 1.0,
    }


def layout_relative(
    R_ref: np.ndarray,
    t_ref: np.ndarray,
    s_ref: float,
    R_rot_in_ref: np.ndarray,
    t_rot_in_ref: np.ndarray,
    s_rot: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Relative similarity ``T = (R, t, s)``: ``X_rot_in_ref = T(X_ref)`` on corresponding canonical points.

    Layouts place canonical points as ``X = s R C + t``: ``(R_ref, t_ref, s_ref)`` is the reference view's,
    ``(R_rot_in_ref, t_rot_in_ref, s_rot)`` the rotated view's after undoing the known camera motion
    (``R_rot_ref^T R_rot_pred``, ``R_rot_ref^T (t_rot_pred - t_rot_ref)``, ``s_rot_pred``). Eliminating C,

        ``R = R_rot_in_ref R_ref^T``,  ``s = s_rot / s_ref``,  ``t = t_rot_in_ref - s R t_ref``,

    so ``T(t_ref) = t_rot_in_ref``: with ``center=t_ref`` in :func:`relative_channels` the translation
    channels are ``(t_rot_in_ref - t_ref) / L_diag`` (``dt_norm`` is then
    :func:`rotenv.metrics.layout.trans_drift`), ``dr_norm`` is :func:`rotenv.metrics.layout.rot_err_deg`
    and ``s - 1`` is the signed scale bias.
    """
    R0 = np.asarray(R_ref, dtype=np.float64)
    R1 = np.asarray(R_rot_in_ref, dtype=np.float64)
    t0 = np.asarray(t_ref, dtype=np.float64).reshape(3)
    t1 = np.asarray(t_rot_in_ref, dtype=np.float64).reshape(3)
    if not (np.isfinite(s_ref) and np.isfinite(s_rot) and s_ref > 0 and s_rot > 0):
        raise RotenvInputError(f"layout scales must be positive and finite, got s_ref={s_ref}, s_rot={s_rot}")
    R = R1 @ R0.T
    s = float(s_rot) / float(s_ref)
    return R, t1 - s * R @ t0, s


def mde_relative(A) -> tuple[np.ndarray, np.ndarray, float]:
    """MDE-side relative similarity ``(R, t, s)`` from the SC-nIoD alignment ``A`` (a ``mde.Sim3``).

    ``A`` maps the rotated view's cloud onto the reference one; the returned inverse maps the reference cloud
    onto the rotated one, the same direction as :func:`layout_relative`, so signed channels match in sign.
    """
    R = np.asarray(A.R, dtype=np.float64)
    s = float(A.s)
    return R.T, -(R.T @ np.asarray(A.t, dtype=np.float64)) / s, 1.0 / s


def correlate(mde: np.ndarray, layout: np.ndarray) -> dict[str, float]:
    """Pearson and Spearman correlation of matched channel values (scipy.stats), NaN-safe.

    ``mde``, ``layout``: 1-D arrays of equal length (one entry per object-rotation pair). Pairs where either
    value is not finite are dropped. Returns ``pearson_r``, ``pearson_p``, ``spearman_rho``, ``spearman_p``
    (two-sided p-values) and ``n`` (pairs kept); all four statistics are NaN when ``n < 3`` or either side
    is constant over the kept pairs. scipy's warnings are silenced.
    """
    x = np.asarray(mde, dtype=np.float64).ravel()
    y = np.asarray(layout, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise RotenvInputError(f"mde and layout must have the same length, got {x.size} and {y.size}")
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    n = int(x.size)
    out = {"pearson_r": np.nan, "pearson_p": np.nan, "spearman_rho": np.nan, "spearman_p": np.nan, "n": n}
    if n < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return out
    from scipy import stats

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        pr = stats.pearsonr(x, y)
        sr = stats.spearmanr(x, y)
    out["pearson_r"], out["pearson_p"] = float(pr.statistic), float(pr.pvalue)
    out["spearman_rho"], out["spearman_p"] = float(sr.statistic), float(sr.pvalue)
    return out


def significance_stars(p: float) -> str:
    """``"***"`` for p < 0.001, ``"**"`` for p < 0.01, ``"*"`` for p < 0.05, else (or NaN) ``""``."""
    if not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else ""


def propagation_table(
    df: pd.DataFrame,
    axis_col: str = "axis",
    mde_prefix: str = "mde_",
    layout_prefix: str = "lay_",
    channels: Sequence[str] = CHANNELS,
) -> pd.DataFrame:
    """Direction-resolved correlation table (paper Table III) from one row per object-rotation pair.

    ``df`` has a sweep-axis column ``axis_col`` (e.g. "roll", "pitch", "yaw") and, per channel ``ch``,
    columns ``mde_prefix + ch`` and ``layout_prefix + ch``. For each axis (in order of first appearance) and
    channel, :func:`correlate` of the two columns over that axis's rows. Columns: ``axis``, ``channel``,
    ``pearson_r``, ``pearson_p``, ``spearman_rho``, ``spearman_p``, ``n``, ``stars`` (from the Pearson p) and
    ``spearman_stars`` (from the Spearman p), see :func:`significance_stars`. Raises KeyError for a missing
    column. No multiple-comparison correction is applied (the paper reports none).
    """
    import pandas as pd

    missing = [c for c in [axis_col] + [p + ch for ch in channels for p in (mde_prefix, layout_prefix)]
               if c not in df.columns]
    if missing:
        raise RotenvInputError(f"propagation_table: missing columns {missing}")
    rows = []
    for axis in pd.unique(df[axis_col]):
        sub = df[df[axis_col] == axis]
        for ch in channels:
            c = correlate(sub[mde_prefix + ch].to_numpy(dtype=float),
                          sub[layout_prefix + ch].to_numpy(dtype=float))
            rows.append({"axis": axis, "channel": ch, **c,
                         "stars": significance_stars(c["pearson_p"]),
                         "spearman_stars": significance_stars(c["spearman_p"])})
    cols = ["axis", "channel", "pearson_r", "pearson_p", "spearman_rho", "spearman_p", "n", "stars",
            "spearman_stars"]
    return pd.DataFrame(rows, columns=cols)
