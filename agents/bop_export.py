"""``rotenv export DIR --format bop``: the views of a sweep as BOP scenes (``docs/bop.md``).

One BOP scene per episode ``(scene, seed)`` under ``DIR/test/{scene_id:06d}/``: image 0 is the episode's
reference view, images ``1..N`` the sweep's views in plan order. Every object of the episode is a model
of its own (``DIR/models/obj_{obj_id:06d}.ply``, the simulator's canonical mesh at the object's size, in mm),
annotated in every image (``gt_idx`` = its object index). Beside the BOP files:

* ``DIR/rotenv_export.json``: the sweep configuration and, per ``scene_id``, the scene name, episode and seed;
* ``DIR/test/{scene_id:06d}/rotenv_views.json``: per image its view (``axis``, ``view`` label, ``rpy_deg``,
  ``angle_deg``), the rotation relative to its reference image (``ref_im_id`` 0): ``R_cur_ref`` row-wise 9
  numbers and ``t_cur_ref`` (mm) with ``x_cur = R_cur_ref x_ref + t_cur_ref``; per object its name, kind,
  symmetry, ``scale_m`` (largest extent) and ``obj_id``.

Depth is the configured depth source's (default ``gt``: the rendered depth); masks are the renderer's
segmentation (``mask_visib``) and the projected model silhouette (``mask``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from rotenv.errors import InvalidConfigError, InvalidOutputError
from rotenv.io import bop
from rotenv.io.records import check_output_dir

EXPORT_FILE = "rotenv_export.json"
VIEWS_FILE = "rotenv_views.json"
FORMAT = "rotenv-bop-export/1"
SPLIT = "test"


def _write_image(d: Path, im_id: int, obs: dict, env, obj_ids: list[int], cams: dict, gts: dict,
                 infos: dict) -> None:
    K = np.asarray(env.intrinsics.K, dtype=np.float64)
    motion = env.last_camera_motion
    R_wc, p_wc = motion.R_world_cam, motion.p_world_cam
    depth = np.asarray(obs["depth"], dtype=np.float32)
    bop.write_rgb_png(d / "rgb" / f"{im_id:06d}.png", obs["rgb"])
    bop.write_depth_png(d / "depth" / f"{im_id:06d}.png", depth)
    cams[str(im_id)] = bop.camera_entry(K, R_wc.T, -R_wc.T @ p_wc)
    gts[str(im_id)], infos[str(im_id)] = [], []
    shape = obs["segmentation"].shape
    for i, o in enumerate(env.last_truth):
        mesh = o.canonical_mesh
        v_cam = o.scale_m * np.asarray(mesh.vertices) @ o.R_cam_obj.T + o.t_cam_obj
        mask = bop.silhouette(v_cam, mesh.faces, K, shape)
        visib = obs["segmentation"] == i + 1
        bop.write_mask_png(d / "mask" / f"{im_id:06d}_{i:06d}.png", mask)
        bop.write_mask_png(d / "mask_visib" / f"{im_id:06d}_{i:06d}.png", visib)
        gts[str(im_id)].append(bop.gt_entry(obj_ids[i], o.R_cam_obj, o.t_cam_obj))
        infos[str(im_id)].append(bop.gt_info_entry(mask, visib, depth))


def export_bop(cfg, out_dir: str | Path, progress: bool = True) -> dict:
    """Write every episode of sweep ``cfg`` (:class:`rotenv.agents.sweep_config.SweepConfig`) as a BOP scene into
    ``out_dir`` (a new or empty folder); returns the paths written."""
    import trimesh

    from dataclasses import replace

    from rotenv.agents.sweep import make_env

    if cfg.frames is not None:
        raise InvalidConfigError(f"rotenv export writes simulated sweeps as BOP scenes; this sweep reads the frame "
                                 f"folder {cfg.frames} (its frames are already recordings: import them with "
                                 "`rotenv frames import` or score them with `rotenv sweep --frames`)")
    out = check_output_dir(out_dir, "DIR")
    if out.exists() and any(out.iterdir()):
        raise InvalidOutputError(f"{out} is not empty; `rotenv export` writes a new BOP dataset into a new or "
                                 "empty folder")
    # the views only: no model needs to run (the truth is written), so the cheapest pipeline
    kw = {k: v for k, v in cfg.env_kwargs.items() if k not in ("pose_stage", "pose_stage_kwargs", "gar_kwargs")}
    kw.update(reconstructor="oracle", reconstructor_kwargs={}, gar=False, mde_metrics=False)
    view_cfg = replace(cfg, env_kwargs=kw)
    views = cfg.views()
    episodes = [(sc, ep, seed) for sc in cfg.scene_list for ep, seed in enumerate(cfg.seed_list)]
    models_info: dict[str, dict] = {}
    scenes, next_obj_id = [], 1
    bar = tqdm(total=len(episodes) * (len(views) + 1), desc="export", unit="image", disable=not progress)
    envs: dict = {}
    try:
        for scene_id, (sc, ep, seed) in enumerate(episodes):
            env = envs.get(sc) or envs.setdefault(sc, make_env(view_cfg, sc))
            obs, _ = env.reset(seed=seed)
            d = out / SPLIT / f"{scene_id:06d}"
            obj_ids = list(range(next_obj_id, next_obj_id + len(env.last_truth)))
            objects = []
            for i, o in enumerate(env.last_truth):
                obj_id = obj_ids[i]
                v_mm = np.asarray(o.canonical_mesh.vertices, dtype=np.float64) * o.scale_m * bop.MM_PER_M
                m = trimesh.Trimesh(v_mm, np.asarray(o.canonical_mesh.faces), process=False)
                (out / "models").mkdir(parents=True, exist_ok=True)
                m.export(out / "models" / f"obj_{obj_id:06d}.ply")
                models_info[str(obj_id)] = bop.model_info(v_mm, o.symmetry)
                objects.append({"gt_idx": i, "obj_id": obj_id, "name": o.name, "kind": o.kind,
                                "symmetry": o.symmetry, "scale_m": float(o.scale_m)})
            next_obj_id += len(env.last_truth)
            cams: dict = {}
            gts: dict = {}
            infos: dict = {}
            _write_image(d, 0, obs, env, obj_ids, cams, gts, infos)
            images = {"0": {"ref_im_id": 0, "reference": True, "axis": "", "view": "reference",
                            "rpy_deg": [0.0, 0.0, 0.0], "angle_deg": 0.0, "R_cur_ref": bop._rows(np.eye(3)),
                            "t_cur_ref": [0.0, 0.0, 0.0]}}
            bar.update()
            for k, v in enumerate(views, start=1):
                obs, *_ = env.step(np.radians(np.asarray(v.rpy_deg, dtype=np.float64)))
                _write_image(d, k, obs, env, obj_ids, cams, gts, infos)
                motion = env.last_camera_motion
                images[str(k)] = {"ref_im_id": 0, "reference": False, "axis": v.axis, "view": v.label,
                                  "rpy_deg": list(v.rpy_deg), "angle_deg": float(v.angle_deg),
                                  "R_cur_ref": bop._rows(motion.R_cur_ref),
                                  "t_cur_ref": bop._rows(motion.t_cur_ref * bop.MM_PER_M)}
                bar.update()
            bop.write_json(d / "scene_camera.json", cams)
            bop.write_json(d / "scene_gt.json", gts)
            bop.write_json(d / "scene_gt_info.json", infos)
            bop.write_json(d / VIEWS_FILE, {"scene": sc, "episode": ep, "seed": seed, "objects": objects,
                                            "images": images})
            scenes.append({"scene_id": scene_id, "scene": sc, "episode": ep, "seed": seed,
                           "path": f"{SPLIT}/{scene_id:06d}"})
    finally:
        bar.close()
        for env in envs.values():
            env.close()
    bop.write_json(out / "models" / "models_info.json", models_info)
    bop.write_json(out / EXPORT_FILE, {"format": FORMAT, "sweep": cfg.to_dict(), "scenes": scenes,
                                       "depth_scale_mm": bop.DEPTH_SCALE_MM})
    return {"export": out / EXPORT_FILE, "models": out / "models", "scenes": out / SPLIT}


def read_export(views_dir: str | Path) -> dict:
    """``rotenv_export.json`` of an export folder, checked; :class:`~rotenv.io.bop.BopFormatError` naming
    what is missing."""
    d = Path(views_dir)
    if not d.is_dir():
        raise bop.BopFormatError(f"--views {d}: not a folder (expected the folder `rotenv export` wrote)")
    meta = bop._load_json(d / EXPORT_FILE, "written by `rotenv export DIR --format bop`: the sweep and its scenes")
    if meta.get("format") != FORMAT:
        raise bop.BopFormatError(f"{d / EXPORT_FILE}: field 'format' is {meta.get('format')!r}, expected {FORMAT!r}")
    for f in ("sweep", "scenes"):
        if f not in meta:
            raise bop.BopFormatError(f"{d / EXPORT_FILE}: no field {f!r}")
    return meta


__all__ = ["EXPORT_FILE", "FORMAT", "SPLIT", "VIEWS_FILE", "export_bop", "read_export"]
