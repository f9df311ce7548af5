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

Depth is the configured depth source's (default ``gt``: the rendered depth); ``mask_visib`` is the renderer's
segmentation, ``mask`` the model's silhouette rasterised at pixel centres (occlusion ignored) and
``scene_gt_info.json`` is computed as bop_toolkit's ``scripts/calc_gt_info.py`` does (the whole silhouette on
a canvas three times the image, so ``px_count_all`` and the unclipped ``bbox_obj`` include what lies outside
the image). Root files as the toolkit expects them: ``camera.json``, ``test_targets_bop19.json``,
``dataset_info.md``; per scene ``scene_gt_coco.json``; ``models/`` and ``models_eval/`` as ASCII PLY with
vertex normals.
"""
from __future__ import annotations

from pathlib import Path

import json

import numpy as np
from tqdm.auto import tqdm

from rotenv.errors import InvalidConfigError, InvalidOutputError
from rotenv.io import bop
from rotenv.io.bop_coco import scene_coco
from rotenv.io.ply import write_ply
from rotenv.io.records import check_output_dir

EXPORT_FILE = "rotenv_export.json"
VIEWS_FILE = "rotenv_views.json"
FORMAT = "rotenv-bop-export/1"
SPLIT = "test"
TARGETS_FILE = "test_targets_bop19.json"
#: BOP 2019 targets: instances at least this visible (scripts/enumerate_test_targets.py, min_visib_fract)
MIN_VISIB_FRACT = 0.1
#: models_eval/: longest edge, as a fraction of the diameter (BOP's eval models are resampled surfaces)
EVAL_MAX_EDGE = 0.05
DATASET_INFO = """# rotenv export

A BOP dataset written by `rotenv export DIR --format bop` (rotenv; the format: github thodan/bop_toolkit
docs/bop_datasets_format.md). {n_scenes} test scene(s), {width}x{height} px images, simulated (MuJoCo) views of a
wrist camera rotating over a table: image 0 of each scene is the reference view, images 1..N the sweep's views.

- Units: mm (models, translations); depth_mm = depth png * depth_scale (0.1).
- Every object of a scene is a model of its own (obj_ids unique across the dataset), annotated in every image.
- mask_visib/ is the renderer's segmentation (exact visibility, not BOP's depth test with delta);
  mask/ and scene_gt_info.json follow scripts/calc_gt_info.py (full silhouette on a 3x canvas).
- models_eval/: the models' surfaces subdivided to edges of at most 5 % of the diameter.
- test_targets_bop19.json: every instance with visib_fract >= 0.1.
- rotenv_export.json and test/*/rotenv_views.json are rotenv's own (the sweep, the views' rotations).

Sweep: `{sweep}`
"""


def _write_image(d: Path, im_id: int, obs: dict, env, obj_ids: list[int], cams: dict, gts: dict,
                 infos: dict, coco: list) -> None:
    K = np.asarray(env.intrinsics.K, dtype=np.float64)
    motion = env.last_camera_motion
    R_wc, p_wc = motion.R_world_cam, motion.p_world_cam
    depth = np.asarray(obs["depth"], dtype=np.float32)
    bop.write_rgb_png(d / "rgb" / f"{im_id:06d}.png", obs["rgb"])
    bop.write_depth_png(d / "depth" / f"{im_id:06d}.png", depth)
    cams[str(im_id)] = bop.camera_entry(K, R_wc.T, -R_wc.T @ p_wc)
    gts[str(im_id)], infos[str(im_id)] = [], []
    shape = obs["segmentation"].shape
    large_shape, origin = bop.canvas(shape)
    instances = []
    for i, o in enumerate(env.last_truth):
        mesh = o.canonical_mesh
        v_cam = o.scale_m * np.asarray(mesh.vertices) @ o.R_cam_obj.T + o.t_cam_obj
        # the whole silhouette on BOP's enlarged canvas (calc_gt_info.py), the image part is mask/
        large = bop.silhouette(v_cam, mesh.faces, K, large_shape, origin)
        mask = bop.crop_canvas(large, shape)
        visib = obs["segmentation"] == i + 1
        bop.write_mask_png(d / "mask" / f"{im_id:06d}_{i:06d}.png", mask)
        bop.write_mask_png(d / "mask_visib" / f"{im_id:06d}_{i:06d}.png", visib)
        gts[str(im_id)].append(bop.gt_entry(obj_ids[i], o.R_cam_obj, o.t_cam_obj))
        infos[str(im_id)].append(bop.gt_info_entry(large, visib, depth))
        instances.append({"obj_id": obj_ids[i], "mask": mask, "mask_visib": visib,
                          "visib_fract": infos[str(im_id)][-1]["visib_fract"]})
    if any(e["visib_fract"] >= MIN_VISIB_FRACT for e in instances):  # a target image (calc_gt_coco.py)
        coco.append({"im_id": im_id, "file_name": f"rgb/{im_id:06d}.png", "width": shape[1], "height": shape[0],
                     "instances": instances})


def _write_model(out: Path, obj_id: int, o) -> dict:
    """``models/obj_{obj_id}.ply`` (the canonical mesh at its size, mm, vertex normals) and its
    ``models_eval/`` twin (the same surface, subdivided to edges of at most :data:`EVAL_MAX_EDGE` of the
    diameter); returns the ``models_info.json`` entry."""
    import trimesh

    v_mm = np.asarray(o.canonical_mesh.vertices, dtype=np.float64) * o.scale_m * bop.MM_PER_M
    f = np.asarray(o.canonical_mesh.faces)
    info = bop.model_info(v_mm, o.symmetry)
    write_ply(out / "models" / f"obj_{obj_id:06d}.ply", v_mm, f)
    v_e, f_e = trimesh.remesh.subdivide_to_size(v_mm, f, max_edge=EVAL_MAX_EDGE * info["diameter"], max_iter=12)
    m = trimesh.Trimesh(v_e, f_e, process=False)
    m.merge_vertices()
    write_ply(out / "models_eval" / f"obj_{obj_id:06d}.ply", m.vertices, m.faces)
    return info


def _write_root_files(out: Path, K: np.ndarray, shape: tuple[int, int], infos_by_scene: dict, gts_by_scene: dict,
                      cfg) -> None:
    """``camera.json``, ``test_targets_bop19.json`` (``scripts/enumerate_test_targets.py``: per image and
    obj_id the instances with ``visib_fract >= 0.1``) and ``dataset_info.md``."""
    h, w = shape
    bop.write_json(out / "camera.json", {"cx": float(K[0, 2]), "cy": float(K[1, 2]), "depth_scale": bop.DEPTH_SCALE_MM,
                                         "fx": float(K[0, 0]), "fy": float(K[1, 1]), "height": int(h), "width": int(w)})
    targets = []
    for scene_id in sorted(gts_by_scene):
        gts, infos = gts_by_scene[scene_id], infos_by_scene[scene_id]
        for im in sorted(gts, key=int):
            count: dict[int, int] = {}
            for g, gi in zip(gts[im], infos[im]):
                if gi["visib_fract"] >= MIN_VISIB_FRACT:
                    count[g["obj_id"]] = count.get(g["obj_id"], 0) + 1
            targets += [{"im_id": int(im), "inst_count": n, "obj_id": oid, "scene_id": scene_id}
                        for oid, n in count.items()]
    bop.write_json(out / TARGETS_FILE, targets)
    (out / "dataset_info.md").write_text(DATASET_INFO.format(n_scenes=len(gts_by_scene), width=w, height=h,
                                                             sweep=json.dumps(cfg.to_dict(), sort_keys=True)))


def export_bop(cfg, out_dir: str | Path, progress: bool = True) -> dict:
    """Write every episode of sweep ``cfg`` (:class:`rotenv.agents.sweep_config.SweepConfig`) as a BOP scene into
    ``out_dir`` (a new or empty folder); returns the paths written."""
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
    gts_by_scene: dict = {}
    infos_by_scene: dict = {}
    K_first, shape = np.eye(3), (0, 0)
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
                models_info[str(obj_id)] = _write_model(out, obj_id, o)
                objects.append({"gt_idx": i, "obj_id": obj_id, "name": o.name, "kind": o.kind,
                                "symmetry": o.symmetry, "scale_m": float(o.scale_m)})
            next_obj_id += len(env.last_truth)
            cams: dict = {}
            gts: dict = {}
            infos: dict = {}
            coco: list = []
            _write_image(d, 0, obs, env, obj_ids, cams, gts, infos, coco)
            images = {"0": {"ref_im_id": 0, "reference": True, "axis": "", "view": "reference",
                            "rpy_deg": [0.0, 0.0, 0.0], "angle_deg": 0.0, "R_cur_ref": bop._rows(np.eye(3)),
                            "t_cur_ref": [0.0, 0.0, 0.0]}}
            bar.update()
            for k, v in enumerate(views, start=1):
                obs, *_ = env.step(np.radians(np.asarray(v.rpy_deg, dtype=np.float64)))
                _write_image(d, k, obs, env, obj_ids, cams, gts, infos, coco)
                motion = env.last_camera_motion
                images[str(k)] = {"ref_im_id": 0, "reference": False, "axis": v.axis, "view": v.label,
                                  "rpy_deg": list(v.rpy_deg), "angle_deg": float(v.angle_deg),
                                  "R_cur_ref": bop._rows(motion.R_cur_ref),
                                  "t_cur_ref": bop._rows(motion.t_cur_ref * bop.MM_PER_M)}
                bar.update()
            gts_by_scene[scene_id], infos_by_scene[scene_id] = gts, infos
            K_first = np.asarray(env.intrinsics.K, dtype=np.float64)
            shape = obs["segmentation"].shape
            bop.write_json(d / "scene_camera.json", cams)
            bop.write_json(d / "scene_gt.json", gts)
            bop.write_json(d / "scene_gt_info.json", infos)
            # compact: the RLE runs would take a line each
            (d / "scene_gt_coco.json").write_text(json.dumps(scene_coco(coco, obj_ids, f"rotenv export, scene "
                                                                        f"{scene_id:06d}"), sort_keys=True) + "\n")
            bop.write_json(d / VIEWS_FILE, {"scene": sc, "episode": ep, "seed": seed, "objects": objects,
                                            "images": images})
            scenes.append({"scene_id": scene_id, "scene": sc, "episode": ep, "seed": seed,
                           "path": f"{SPLIT}/{scene_id:06d}"})
    finally:
        bar.close()
        for env in envs.values():
            env.close()
    bop.write_json(out / "models" / "models_info.json", models_info)
    bop.write_json(out / "models_eval" / "models_info.json", models_info)
    _write_root_files(out, K_first, shape, infos_by_scene, gts_by_scene, cfg)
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
