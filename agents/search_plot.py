"""The worst-angle search's ``landscape.png``: three slices (roll-pitch, roll-yaw, pitch-yaw) through the
worst rotation, with the evaluated rotations and the worst marked.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from rotenv.camera import AXES


def plot_landscape(slices: list[dict], trace: pd.DataFrame, worst_deg: np.ndarray, lo_deg, hi_deg, metric: str,
                   path: Path, title: str = "") -> Path:
    """Three panels (roll-pitch, roll-yaw, pitch-yaw) through the worst rotation: the metric on the slice
    grid (when computed), the evaluated rotations projected on the plane, the worst marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15.0, 4.9), layout="constrained")
    axs = fig.subplots(1, 3)
    pts = trace[trace["method"] != "landscape"]
    zs = [s["Z"] for s in slices]
    vals = [float(z.min()) for z in zs] + [float(z.max()) for z in zs] + trace["value"].astype(float).tolist()
    vmin, vmax = (min(vals), max(vals)) if vals else (0.0, 1.0)
    if vmax <= vmin:
        vmax = vmin + 1e-9
    cols = ("roll_deg", "pitch_deg", "yaw_deg")
    styles = {"warm_start": ("s", "tab:cyan", "warm start"), "cma": ("o", "lime", "CMA-ES"),
              "random": ("^", "white", "random"), "grid": ("D", "tab:blue", "grid")}
    mappable = None
    for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        ax = axs[k]
        ax.set_facecolor("0.85")
        if slices:
            s = slices[k]
            mappable = ax.pcolormesh(s["x_deg"], s["y_deg"], s["Z"], shading="nearest", cmap="magma", vmin=vmin,
                                     vmax=vmax)
        for m, (mk, colour, label) in styles.items():
            d = pts[pts["method"] == m]
            if len(d):
                fill = ({"c": d["value"], "cmap": "magma", "vmin": vmin, "vmax": vmax} if not slices
                        else {"facecolors": "none"})  # without slices the points carry the values
                sc = ax.scatter(d[cols[i]], d[cols[j]], marker=mk, s=20 if slices else 28, edgecolors=colour,
                                linewidths=0.9, label=f"{label} ({len(d)})", **fill)
                if not slices:
                    mappable = sc
        ax.scatter([worst_deg[i]], [worst_deg[j]], marker="*", s=300, c="gold", edgecolors="black", linewidths=0.9,
                   label="worst", zorder=5)
        fixed = [a for a in range(3) if a not in (i, j)][0]
        ax.set_xlim(lo_deg[i] - 1.5, hi_deg[i] + 1.5)
        ax.set_ylim(lo_deg[j] - 1.5, hi_deg[j] + 1.5)
        ax.set_xlabel(f"{AXES[i]} (deg)")
        ax.set_ylabel(f"{AXES[j]} (deg)")
        ax.set_title(f"{AXES[i]}-{AXES[j]} slice at {AXES[fixed]} = {worst_deg[fixed]:+.1f} deg"
                     + ("" if slices else " (evaluations only)"), fontsize=9)
    fig.legend(*axs[0].get_legend_handles_labels(), loc="outside lower center", ncol=5, fontsize=8, facecolor="0.6")
    if mappable is None:  # nothing but the worst point to show
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        mappable = ScalarMappable(Normalize(vmin, vmax), cmap="magma")
    fig.colorbar(mappable, ax=list(axs), label=f"{metric} (slice grid; points: evaluations)", shrink=0.95)
    fig.suptitle(title or f"worst-angle search: {metric}", fontsize=9)
    fig.savefig(path, dpi=110)
    return path
