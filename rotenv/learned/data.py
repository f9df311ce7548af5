"""Training data from the env: views of random tabletop scenes from a camera distribution, as NPZ shards.

Seeds. Training and validation scenes use seeds >= :data:`MIN_TRAIN_SEED` (1,000,000) only; every smaller
seed is reserved for evaluation, tests and demos, so ``env.reset(seed=k)`` with a small ``k`` is a scene the
learned models never saw. A dataset ``seed`` picks disjoint scene-seed blocks: training scene ``k`` is
``1_000_000 + 20_000 * seed + k``, validation scene ``k`` is ``1_000_000 + 20_000 * seed + 10_000 + k``. A
scene seed gives the same scene as ``RotEnv.reset(seed=scene_seed)`` (the same generator, Gymnasium's
``np_random``).

Camera distributions (:data:`CAMERAS`), relative to the scene's reach pose, per view:

* ``upright`` -- how a person or robot holding the camera level would: roll, pitch and yaw uniform in
  +-3 deg, optical centre jittered uniformly by +-2 cm per axis;
* ``augmented`` -- the env's action box: roll +-30, pitch and yaw +-20 deg, the same position jitter.

Format (``docs/learned.md``): a folder with ``dataset.json`` (config, object-name vocabulary, counts, the
shard list) and shards ``train_00000.npz`` / ``val_00000.npz`` (``numpy.savez_compressed``), each holding
``views_per_shard`` views:

===================== ===================== ==========================================================
key                   shape, dtype          meaning
===================== ===================== ==========================================================
``rgb``               (V, h, w, 3) uint8    the view downsampled to the depth net's size (INTER_AREA)
``depth_m``           (V, h, w) float32     true planar depth at that size (nearest), metres
``K``                 (V, 3, 3) float64     intrinsics at that size (pixel centres at integers)
``scene_seed``        (V,) int64            the scene's seed
``view_rpy_deg``      (V, 3) float64        the view's (roll, pitch, yaw) about the reach pose
``obj_view``          (M,) int32            view index (in the shard) of each object sample
``obj_index``         (M,) int32            the object's index in its scene (instance id - 1)
``obj_label``         (M,) int32            index into ``dataset.json``'s ``labels`` (the object entry)
``obj_points_cam``    (M, P, 3) float32     P masked points of the full-resolution true point map, camera frame, m
``obj_rgb``           (M, P, 3) uint8       their colours
``obj_R_cam_obj``     (M, 3, 3) float64     true rotation camera <- canonical
``obj_t_cam_m``       (M, 3) float64        true canonical origin (bbox centre) in the camera frame, m
``obj_scale_m``       (M,) float64          true scale (largest extent), m
``obj_extent``        (M, 3) float64        canonical bbox extents (largest = 1)
``obj_symmetry``      (M,) int32            index into ``SYMMETRIES`` (none, z2, axial_z)
===================== ===================== ==========================================================

Only objects fully visible in their view (the env's visibility rule) are sampled. The writer is
deterministic for its config and resumable: a shard that exists and loads is kept.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from rotenv.camera import backproject
from rotenv.errors import InvalidConfigError, RotenvInputError, UnknownNameError

MIN_TRAIN_SEED = 1_000_000
SEED_BLOCK = 20_000
SYMMETRIES = ("none", "z2", "axial_z")
#: camera distributions: (max |roll|, |pitch|, |yaw|) deg, max |position jitter| m per axis
CAMERAS = {"upright": ((3.0, 3.0, 3.0), 0.02), "augmented": ((30.0, 20.0, 20.0), 0.02)}
FORMAT_VERSION = 1


@dataclass(frozen=True)
class DatasetConfig:
    """What to render. Sizes in pixels; ``width``/``height`` are the render's, ``net_width``/``net_height``
    the stored images' (the depth net's input)."""

    camera: str = "upright"
    seed: int = 0
    train_scenes: int = 300
    val_scenes: int = 40
    views_per_scene: int = 4
    views_per_shard: int = 64
    points_per_object: int = 512
    scene: str = "tabletop"
    width: int = 640
    height: int = 480
    net_width: int = 160
    net_height: int = 120

    def __post_init__(self) -> None:
        if self.camera not in CAMERAS:
            raise UnknownNameError("camera distribution", self.camera, list(CAMERAS))
        if not (0 <= self.seed < 40):
            raise InvalidConfigError(f"dataset seed must be in [0, 40) (it picks a block of scene seeds "
                                     f">= {MIN_TRAIN_SEED}), got {self.seed}")
        for k in ("train_scenes", "val_scenes", "views_per_scene", "views_per_shard", "points_per_object"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= (0 if k == "val_scenes" else 1)):
                raise InvalidConfigError(f"dataset {k} must be a positive integer, got {v!r}")
        if self.train_scenes > SEED_BLOCK // 2 or self.val_scenes > SEED_BLOCK // 2:
            raise InvalidConfigError(f"at most {SEED_BLOCK // 2} scenes per split, got {self.train_scenes}, "
                                     f"{self.val_scenes}")

    def scene_seeds(self, split: str) -> np.ndarray:
        """The scene seeds of ``split`` ("train" or "val"), all >= MIN_TRAIN_SEED."""
        base = MIN_TRAIN_SEED + SEED_BLOCK * self.seed
        if split == "train":
            return base + np.arange(self.train_scenes)
        if split == "val":
            return base + SEED_BLOCK // 2 + np.arange(self.val_scenes)
        raise UnknownNameError("split", split, ["train", "val"])


def check_training_seed(scene_seed: int) -> int:
    """Refuse a scene seed reserved for evaluation (< MIN_TRAIN_SEED)."""
    if int(scene_seed) < MIN_TRAIN_SEED:
        raise InvalidConfigError(f"scene seed {scene_seed} is reserved for evaluation, tests and demos; "
                                 f"training data uses seeds >= {MIN_TRAIN_SEED}")
    return int(scene_seed)


def object_labels(scene: str = "tabletop") -> list[str]:
    """The object-entry names of a scene's object set (what the recon net classifies), in spec order."""
    from rotenv.sim.scene import load_scene_spec

    return [e["name"] for e in load_scene_spec(scene).object_spec["objects"]]


def entry_name(asset_name: str) -> str:
    """``book_0`` -> ``book``: the object-set entry an asset instance was drawn from."""
    return asset_name.rsplit("_", 1)[0]


def _view_camera(rng: np.random.Generator, camera: str) -> tuple[np.ndarray, np.ndarray]:
    (r, p, y), dp = CAMERAS[camera]
    rpy = rng.uniform(-1.0, 1.0, 3) * np.array([r, p, y])
    return rpy, rng.uniform(-dp, dp, 3)


def render_scene_views(config: DatasetConfig, scene_seed: int) -> dict[str, list]:
    """All views of one scene as lists of per-view / per-object arrays (see the module table)."""
    from gymnasium.utils import seeding

    from rotenv.protocols.camera import CameraReRender
    from rotenv.sim.render import RenderConfig
    from rotenv.sim.scene import build_scene, load_scene_spec
    from rotenv.evaluation.visibility import VisibilityConfig, mask_visibility

    check_training_seed(scene_seed)
    spec = load_scene_spec(config.scene)
    labels = [e["name"] for e in spec.object_spec["objects"]]
    scene = build_scene(spec, seeding.np_random(int(scene_seed))[0])
    proto = CameraReRender(RenderConfig(width=config.width, height=config.height, profile="fast"))
    proto.reset(scene)
    K_full = proto.intrinsics.K
    sx, sy = config.net_width / config.width, config.net_height / config.height
    K_net = K_full.copy()
    K_net[0, 0] *= sx
    K_net[1, 1] *= sy
    K_net[0, 2] = (K_full[0, 2] + 0.5) * sx - 0.5
    K_net[1, 2] = (K_full[1, 2] + 0.5) * sy - 0.5
    cam = scene.camera_id
    pos0 = scene.model.cam_pos[cam].copy()
    rng = np.random.default_rng([int(scene_seed), FORMAT_VERSION])
    out: dict[str, list] = {k: [] for k in _KEYS}
    vis_cfg = VisibilityConfig()
    try:
        for v in range(config.views_per_scene):
            rpy, dp = _view_camera(rng, config.camera)
            # position jitter in the camera's body frame, then the rotation about the (moved) optical centre
            scene.model.cam_pos[cam] = pos0 + dp
            motion = proto.apply(np.radians(rpy))
            frame, _ = proto.observe()
            n = len(scene.objects)
            visible, _ = mask_visibility(frame.instance, n, vis_cfg)
            pts_full = backproject(frame.depth_m, K_full)
            R_wc, p_wc = motion.R_world_cam, motion.p_world_cam
            vi = len(out["rgb"])
            out["rgb"].append(cv2.resize(frame.rgb, (config.net_width, config.net_height),
                                         interpolation=cv2.INTER_AREA))
            out["depth_m"].append(cv2.resize(frame.depth_m.astype(np.float32), (config.net_width, config.net_height),
                                             interpolation=cv2.INTER_NEAREST))
            out["K"].append(K_net)
            out["scene_seed"].append(int(scene_seed))
            out["view_rpy_deg"].append(rpy)
            for i, a in enumerate(scene.objects):
                if not visible[i]:
                    continue
                m = (frame.instance == i + 1) & (frame.depth_m > 0)
                idx = np.flatnonzero(m.ravel())
                take = rng.choice(idx, config.points_per_object, replace=len(idx) < config.points_per_object)
                R_wo, p_wo = scene.object_pose_world(i)
                out["obj_view"].append(vi)
                out["obj_index"].append(i)
                out["obj_label"].append(labels.index(entry_name(a.name)))
                out["obj_points_cam"].append(pts_full.reshape(-1, 3)[take].astype(np.float32))
                out["obj_rgb"].append(frame.rgb.reshape(-1, 3)[take])
                out["obj_R_cam_obj"].append(R_wc.T @ R_wo)
                out["obj_t_cam_m"].append(R_wc.T @ (p_wo - p_wc))
                out["obj_scale_m"].append(float(a.scale_m))
                out["obj_extent"].append(np.asarray(a.canonical_mesh.extents, dtype=np.float64))
                out["obj_symmetry"].append(SYMMETRIES.index(a.symmetry))
    finally:
        proto.close()
    return out


_KEYS = {"rgb": np.uint8, "depth_m": np.float32, "K": np.float64, "scene_seed": np.int64,
         "view_rpy_deg": np.float64, "obj_view": np.int32, "obj_index": np.int32, "obj_label": np.int32, "obj_points_cam": np.float32,
         "obj_rgb": np.uint8, "obj_R_cam_obj": np.float64, "obj_t_cam_m": np.float64, "obj_scale_m": np.float64,
         "obj_extent": np.float64, "obj_symmetry": np.int32}


def _stack(parts: list[dict[str, list]], config: DatasetConfig) -> dict[str, np.ndarray]:
    out, offset = {}, 0
    views = []
    for p in parts:
        views.append([vi + offset for vi in p["obj_view"]])
        offset += len(p["rgb"])
    for k, dt in _KEYS.items():
        rows = [x for p in parts for x in p[k]] if k != "obj_view" else [x for v in views for x in v]
        if rows:
            out[k] = np.asarray(np.stack(rows) if np.ndim(rows[0]) else np.asarray(rows), dtype=dt)
        else:
            shape = {"obj_points_cam": (0, config.points_per_object, 3), "obj_rgb": (0, config.points_per_object, 3),
                     "obj_R_cam_obj": (0, 3, 3), "obj_t_cam_m": (0, 3), "obj_extent": (0, 3)}.get(k, (0,))
            out[k] = np.zeros(shape, dtype=dt)
    return out


def _shard_ok(path: Path) -> bool:
    try:
        with np.load(path) as z:
            return set(_KEYS) <= set(z.files)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError):
        return False


def write_dataset(config: DatasetConfig, out_dir: str | Path, progress: bool = True) -> Path:
    """Render ``config``'s train and val scenes into ``out_dir`` (shards + dataset.json); returns the folder.
    Resumable: complete shards already there (same config) are kept."""
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta_path = out / "dataset.json"
    cfg = asdict(config)
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old.get("config") != cfg:
            raise InvalidConfigError(f"{meta_path} holds a dataset of another config ({old.get('config')}); "
                                     f"give a new folder or remove it (wanted {cfg})")
    labels = object_labels(config.scene)
    meta = {"format_version": FORMAT_VERSION, "config": cfg, "labels": labels, "symmetries": list(SYMMETRIES),
            "shards": {"train": [], "val": []}, "complete": False}
    meta_path.write_text(json.dumps(meta, indent=1))
    scenes_per_shard = max(1, config.views_per_shard // config.views_per_scene)
    jobs = [(split, j, config.scene_seeds(split)[j:j + scenes_per_shard])
            for split in ("train", "val") for j in range(0, len(config.scene_seeds(split)), scenes_per_shard)]
    counts = {"train": [0, 0], "val": [0, 0]}
    bar = tqdm(total=config.train_scenes + config.val_scenes, desc=f"rendering {config.camera} scenes",
               unit="scene", disable=not progress)
    for split, j, seeds in jobs:
        path = out / f"{split}_{j // scenes_per_shard:05d}.npz"
        if not _shard_ok(path):
            arrays = _stack([render_scene_views(config, int(s)) for s in seeds], config)
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, **arrays)
            tmp.replace(path)
        with np.load(path) as z:
            counts[split][0] += len(z["rgb"])
            counts[split][1] += len(z["obj_label"])
        meta["shards"][split].append(path.name)
        bar.update(len(seeds))
    bar.close()
    meta.update(complete=True, views={s: c[0] for s, c in counts.items()}, objects={s: c[1] for s, c in counts.items()})
    meta_path.write_text(json.dumps(meta, indent=1))
    return out


def read_meta(folder: str | Path) -> dict:
    path = Path(folder) / "dataset.json"
    if not path.is_file():
        raise RotenvInputError(f"{folder} is not a rotenv training dataset: no dataset.json (write one with "
                               "rotenv.learned.data.write_dataset or `rotenv train ... --data DIR`)")
    meta = json.loads(path.read_text())
    if not meta.get("complete"):
        raise RotenvInputError(f"{path}: the dataset is incomplete (the writer was interrupted); run it again "
                               "to finish it")
    return meta


def load_split(folder: str | Path, split: str) -> dict[str, np.ndarray]:
    """All shards of ``split`` concatenated (``obj_view`` re-indexed to the concatenated views)."""
    meta = read_meta(folder)
    if split not in meta["shards"]:
        raise UnknownNameError("split", split, list(meta["shards"]))
    parts = []
    for name in meta["shards"][split]:
        path = Path(folder) / name
        try:
            with np.load(path) as z:
                parts.append({k: z[k] for k in _KEYS})
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
            raise RotenvInputError(f"{path}: unreadable dataset shard ({err}); remove it and run the writer "
                                   "again") from err
    if not parts:
        raise RotenvInputError(f"{folder}: split {split!r} has no shards")
    out, offset = {}, 0
    for p in parts:
        p["obj_view"] = p["obj_view"] + offset
        offset += len(p["rgb"])
    for k in _KEYS:
        out[k] = np.concatenate([p[k] for p in parts])
    return out


__all__ = ["CAMERAS", "DatasetConfig", "MIN_TRAIN_SEED", "SYMMETRIES", "check_training_seed", "entry_name",
           "load_split", "object_labels", "read_meta", "render_scene_views", "write_dataset"]
