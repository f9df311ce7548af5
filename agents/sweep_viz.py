"""What a sweep shows besides its records: per view a GLB scene and the wrist picture with the overlay
(``--save-scenes``, into ``scenes/``), third-person pictures of its worst views in ``summary.md``
(``worst_views/``), and a rerun recording of the whole sweep (``--rerun FILE.rrd``).

``scenes/<scene>/episode<k>/<axis>_<view>.glb`` (``view`` the label without ``=`` and with ``,`` as ``_``, e.g. ``roll_roll+10_pitch+0_yaw+0``) and ``..._wrist.png``;
the reference view of each episode is ``reference.glb`` / ``reference_wrist.png``.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from rotenv.io.bop import write_rgb_png


SCENES_DIR = "scenes"
WORST_DIR = "worst_views"
#: the height of the worst-view pictures (pixels; the wrist view is scaled to it, the third-person one drawn at it)
PICTURE_HEIGHT = 480
#: the per-object metrics a recording plots (mean over valid objects, and each object's)
RECORDED_METRICS = ("icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "gar_rot_err_deg", "trans_drift", "scale_drift",
                    "tilt_err_deg", "gar_tilt_err_deg")
#: the per-view metrics a recording plots
RECORDED_VIEW_METRICS = ("pen_rate", "pen_rate_delta", "gar_pen_rate", "gravity_err_deg")


def view_stem(scene: str, episode: int, axis: str, label: str) -> Path:
    """The path of a view's files under ``scenes/``, without suffix."""
    return Path(str(scene)) / f"episode{int(episode):04d}" / f"{axis}_{label.replace('=', '').replace(',', '_')}"


def reference_stem(scene: str, episode: int) -> Path:
    return Path(str(scene)) / f"episode{int(episode):04d}" / "reference"


def save_view(env, info: dict, folder: Path, stem: Path) -> None:
    """The env's last view as ``<stem>.glb`` and ``<stem>_wrist.png`` under ``folder``."""
    from rotenv.viz.glb import write_glb
    from rotenv.viz.view_scene import view_scene_from_env

    write_glb(view_scene_from_env(env, info), folder / stem.with_suffix(".glb"))
    img = env.overlay_picture()
    if img is not None:
        write_rgb_png(folder / f"{stem}_wrist.png", img)


def _view_keys(df):
    return df.groupby(["scene", "episode", "axis", "view"], sort=False)


def worst_views(df, metric: str = "icp_c_deg", k: int = 3) -> list[dict]:
    """The ``k`` views with the largest mean ``metric`` over their valid objects (rotated views only), each
    ``{scene, episode, seed, axis, view, roll_deg, pitch_deg, yaw_deg, value, valid}``."""
    v = df[df["valid"] & (df["angle_deg"] != 0)]
    if not len(v) or metric not in v:
        return []
    g = v.groupby(["scene", "episode", "axis", "view"], sort=False)
    tab = g[metric].mean().to_frame("value")
    tab["valid"] = g.size()
    for c in ("seed", "roll_deg", "pitch_deg", "yaw_deg"):
        tab[c] = g[c].first()
    tab = tab[np.isfinite(tab["value"])].sort_values("value", ascending=False, kind="stable").head(k)
    return [{"scene": s, "episode": int(e), "axis": a, "view": lab, **row} for (s, e, a, lab), row
            in zip(tab.index, tab.to_dict("records"))]


def write_worst_views(df, out: Path, cfg, make_env: Callable, k: int = 3, metric: str = "icp_c_deg") -> list[Path]:
    """Third-person pictures of the ``k`` worst views (:func:`worst_views`), each re-run from its seed (the
    env is deterministic; ``make_env(cfg, scene)`` builds the sweep's env) next to its wrist overlay, into
    ``worst_views/``, and a section of ``summary.md`` that shows them. Frame sweeps (no MuJoCo scene) get a
    line saying so instead."""
    summary = out / "summary.md"
    worst = worst_views(df, metric, k)
    if cfg.frames is not None or not worst:
        why = "a frames sweep has no MuJoCo scene to draw" if cfg.frames is not None else "no valid rotated view"
        with summary.open("a") as f:
            f.write(f"\n## Worst views\n\nNo third-person pictures: {why}.\n")
        return []
    folder = out / WORST_DIR
    folder.mkdir(parents=True, exist_ok=True)
    paths, lines = [], []
    envs: dict = {}
    try:
        for n, w in enumerate(worst, start=1):
            env = envs.get(w["scene"]) or envs.setdefault(w["scene"], make_env(cfg, w["scene"]))
            seed = int(w["seed"])
            env.reset(seed=seed, options=cfg.reset_options(seed))
            env.step(np.radians([w["roll_deg"], w["pitch_deg"], w["yaw_deg"]]))
            wrist = env.overlay_picture()
            height = PICTURE_HEIGHT
            width = round(wrist.shape[1] * height / wrist.shape[0])
            third = env.third_person_picture(width, height)
            wrist = cv2.resize(wrist, (width, height), interpolation=cv2.INTER_LINEAR)
            p = folder / f"{n}_{view_stem(w['scene'], w['episode'], w['axis'], w['view']).as_posix().replace('/', '_')}.png"
            write_rgb_png(p, np.hstack([wrist, third]))
            paths.append(p)
            lines.append(f"{n}. {w['scene']}, episode {w['episode']} (seed {seed}), {w['view']}: mean {metric} "
                         f"{w['value']:.2f} over {int(w['valid'])} valid object(s)\n\n"
                         f"   ![worst view {n}]({WORST_DIR}/{p.name})\n")
    finally:
        for env in envs.values():
            env.close()
    with summary.open("a") as f:
        f.write(f"\n## Worst views (largest mean {metric})\n\nEach: the wrist view with the layouts drawn over it "
                "(left) and a third-person picture drawn by MuJoCo (right): the reconstructed meshes as ghosts, red "
                "this view's layout, green the reference layout carried into the view, next to the true objects "
                "(grey).\n\n" + "\n".join(lines))
    return paths


def recorded_views(df, position: Callable, scenes: Path) -> list:
    """The :class:`~rotenv.viz.rerun_log.RecordedView` s of a sweep's records in plan order (``position((scene,
    episode, axis, view))``: the view's place in the plan), with the files ``--save-scenes`` wrote under
    ``scenes``."""
    from rotenv.viz.rerun_log import RecordedView

    out = []
    for (sc, ep, axis, label), rows in _view_keys(df):
        valid = rows[rows["valid"]]
        metrics = {m: float(valid[m].mean()) for m in RECORDED_METRICS if m in rows and len(valid)}
        metrics.update({m: float(rows[m].iloc[0]) for m in RECORDED_VIEW_METRICS if m in rows})
        per_obj = {str(r["object"]): {m: float(r[m]) for m in RECORDED_METRICS if m in rows}
                   for _, r in valid.iterrows()}
        stem = scenes / view_stem(sc, ep, axis, label)
        out.append((position((sc, ep, axis, label)),
                    RecordedView(0, f"{sc} episode {int(ep)} {label}", stem.with_suffix(".glb"),
                                 stem.parent / f"{stem.name}_wrist.png", metrics, per_obj)))
    out.sort(key=lambda x: x[0])
    return [RecordedView(i, v.label, v.glb_path, v.wrist_path, v.metrics, v.object_metrics)
            for i, (_, v) in enumerate(out)]


__all__ = ["RECORDED_METRICS", "RECORDED_VIEW_METRICS", "SCENES_DIR", "WORST_DIR", "recorded_views",
           "reference_stem", "save_view", "view_stem", "worst_views", "write_worst_views"]
