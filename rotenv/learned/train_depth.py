"""Training of the monocular metric-depth U-Net (:mod:`rotenv.learned.depth_net`) on CPU.

``train(DepthTrainConfig(), out_dir)`` renders the dataset (:func:`rotenv.learned.data.write_dataset`,
resumable; scene seeds >= 1,000,000 only), trains, validates and writes a model folder: ``model.safetensors``
(family ``"depth"``, the :class:`~rotenv.learned.depth_net.DepthUNet` constructor arguments as ``arch``),
``model_card.json`` / ``model_card.md`` and ``loss.png``.

Loss: L1 on log depth over pixels with a true depth, plus ``grad_weight`` times a multi-scale
gradient-matching term on the log-depth residual (MegaDepth / MiDaS). L1 on log depth is a relative error
(``|log d - log d*| ~ |d - d*| / d*`` for small errors), i.e. what AbsRel measures, robust to the few
large errors at occlusion edges, and treats near and far pixels alike; the gradient term penalises
residuals that vary across the image (blurred or displaced object edges, tilted planes) that a per-pixel
loss lets through as a small average.

Reproducible: the same config (seed) gives the same weights bit for bit at the same thread count and torch
build (:func:`rotenv.learned.card.seed_everything`; batches, flips and colour jitter come from a
``torch.Generator`` seeded with the config's seed; no worker processes).

Validation (the model card): (1) the dataset's validation views (held-out scenes, the training camera
distribution, 160x120 against the stored true depth); (2) the validation scenes rendered again at the
reach pose (angle 0) at full resolution (640x480 by default), the prediction upsampled to it, against the
rendered true depth -- overall, table/background (instance 0) vs objects, and per object kind with exact
per-pixel kind labels from the render's instance ids; (3) inference time of
:class:`~rotenv.depth.learned.LearnedDepth` on a full-resolution frame.
"""
from __future__ import annotations

import os

# Idle OpenMP threads sleep instead of spinning: with another process on the cores, spinning threads of a
# 2-thread run stall each other (measured 4x slower than one thread); alone it costs nothing measurable.
# Effective only when this module is imported before torch (``python -m rotenv.learned.train_depth``).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import math
import platform
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rotenv.errors import InvalidConfigError
from rotenv.learned.data import CAMERAS, DatasetConfig, load_split, write_dataset
from rotenv.learned.depth_net import FAMILY, DepthUNet, rgb_to_tensor
from rotenv.depth.learned import LearnedDepth

DELTA1 = 1.25


@dataclass(frozen=True)
class DepthTrainConfig:
    """What to train. Dataset sizes go to :class:`~rotenv.learned.data.DatasetConfig` (:meth:`data_config`);
    ``seed`` picks both the dataset's scene-seed block and the initialisation / batch order."""

    camera: str = "upright"
    seed: int = 0
    train_scenes: int = 300
    val_scenes: int = 40
    views_per_scene: int = 4
    epochs: int = 6
    batch_size: int = 8
    lr: float = 3e-3
    weight_decay: float = 1e-4
    grad_weight: float = 0.5          # weight of the gradient-matching term
    grad_scales: int = 3              # its scales (1, 2, 4, ... px)
    hflip: bool = True                # mirror half the batches' images (a mirrored tabletop is a tabletop)
    color_jitter: float = 0.1         # per-image gain in [1 - j, 1 + j] and offset in +-j*64 grey levels
    base_channels: int = 16
    levels: int = 3
    threads: int = 2                  # torch threads (reproducibility holds at a fixed count)
    val_width: int = 640              # full-resolution validation render (pixels)
    val_height: int = 480
    val_full_scenes: int | None = None  # how many validation scenes to render again at angle 0 (None: all)
    timing_frames: int = 20           # full-resolution inference timings (median)

    def __post_init__(self) -> None:
        self.data_config()  # validates the camera, the dataset sizes and the seed
        for k in ("epochs", "batch_size", "base_channels", "levels", "threads", "grad_scales", "val_width",
                  "val_height", "timing_frames"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= 1):
                raise InvalidConfigError(f"DepthTrainConfig.{k} must be a positive integer, got {v!r}")
        for k in ("lr", "weight_decay", "grad_weight", "color_jitter"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InvalidConfigError(f"DepthTrainConfig.{k} must be a finite number >= 0, got {v!r}")
        if not self.lr > 0 or self.color_jitter >= 1:
            raise InvalidConfigError(f"DepthTrainConfig needs lr > 0 and color_jitter < 1, got lr={self.lr}, "
                                     f"color_jitter={self.color_jitter}")

    def data_config(self) -> DatasetConfig:
        return DatasetConfig(camera=self.camera, seed=self.seed, train_scenes=self.train_scenes,
                             val_scenes=self.val_scenes, views_per_scene=self.views_per_scene)

    @classmethod
    def tiny(cls, **overrides: Any) -> "DepthTrainConfig":
        """A few batches on a handful of scenes at a small validation resolution (tests, smoke runs)."""
        base = dict(train_scenes=4, val_scenes=2, views_per_scene=2, epochs=4, batch_size=4, base_channels=4,
                    val_width=160, val_height=120, timing_frames=1)
        return cls(**{**base, **overrides})


def _log_target(depth_m: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, h, w) metres -> (B, 1, h, w) log depth (0 where invalid) and the valid mask."""
    d = torch.from_numpy(np.ascontiguousarray(depth_m, dtype=np.float32))[:, None]
    valid = torch.isfinite(d) & (d > 0)
    return torch.where(valid, torch.log(d.clamp_min(1e-6)), torch.zeros_like(d)), valid


def depth_loss(pred_log: torch.Tensor, gt_log: torch.Tensor, valid: torch.Tensor, grad_weight: float,
               grad_scales: int) -> torch.Tensor:
    """L1 on log depth + ``grad_weight`` * multi-scale gradient matching of the log residual (all (B, 1, h, w))."""
    m = valid.float()
    n = m.sum().clamp_min(1.0)
    r = (pred_log - gt_log) * m
    loss = r.abs().sum() / n
    if grad_weight > 0:
        g = pred_log.new_zeros(())
        for s in range(grad_scales):
            step = 2**s
            rs, ms = r[..., ::step, ::step], m[..., ::step, ::step]
            mx = ms[..., :, 1:] * ms[..., :, :-1]
            my = ms[..., 1:, :] * ms[..., :-1, :]
            gx = (rs[..., :, 1:] - rs[..., :, :-1]).abs() * mx
            gy = (rs[..., 1:, :] - rs[..., :-1, :]).abs() * my
            g = g + (gx.sum() + gy.sum()) / (mx.sum() + my.sum()).clamp_min(1.0)
        loss = loss + grad_weight * g / grad_scales
    return loss


def _augment(x: torch.Tensor, log_d: torch.Tensor, valid: torch.Tensor, gen: torch.Generator,
             config: DepthTrainConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    b = x.shape[0]
    if config.hflip:
        flip = torch.rand(b, generator=gen) < 0.5
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        log_d = torch.where(flip[:, None, None, None], log_d.flip(-1), log_d)
        valid = torch.where(flip[:, None, None, None], valid.flip(-1), valid)
    if config.color_jitter > 0:
        j = config.color_jitter
        gain = 1 + (2 * torch.rand(b, 1, 1, 1, generator=gen) - 1) * j
        offset = (2 * torch.rand(b, 1, 1, 1, generator=gen) - 1) * j
        x = x * gain + offset
    return x, log_d, valid


def _predict_log(model: DepthUNet, rgb: np.ndarray, batch: int = 32) -> np.ndarray:
    """(N, h, w, 3) uint8 -> (N, h, w) float32 predicted log depth (canonical focal)."""
    model.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(rgb), batch):
            out.append(model(rgb_to_tensor(rgb[i:i + batch]))[:, 0].numpy())
    return np.concatenate(out) if out else np.zeros((0,) + rgb.shape[1:3], np.float32)


class _DepthStats:
    """Pooled per-pixel depth errors over many images: AbsRel, RMSE (m), delta < 1.25, pixel count."""

    def __init__(self) -> None:
        self.n = 0
        self.abs_rel = 0.0
        self.sq = 0.0
        self.d1 = 0

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        p, g = pred.astype(np.float64), gt.astype(np.float64)
        self.n += p.size
        self.abs_rel += float(np.sum(np.abs(p - g) / g))
        self.sq += float(np.sum((p - g) ** 2))
        self.d1 += int(np.sum(np.maximum(p / g, g / p) < DELTA1))

    def row(self) -> dict[str, float]:
        if self.n == 0:
            return {"AbsRel": float("nan"), "RMSE_m": float("nan"), "delta1": float("nan"), "pixels": 0}
        return {"AbsRel": self.abs_rel / self.n, "RMSE_m": math.sqrt(self.sq / self.n), "delta1": self.d1 / self.n,
                "pixels": self.n}


def _valid(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    return np.isfinite(pred) & (pred > 0) & np.isfinite(gt) & (gt > 0)


def validate_full_resolution(source: LearnedDepth, config: DepthTrainConfig) -> dict[str, Any]:
    """The validation scenes at the reach pose (angle 0), rendered at ``val_width`` x ``val_height``:
    pooled AbsRel / RMSE / delta1 overall, table vs objects and per object kind (exact per-pixel kinds from
    the instance ids), plus per-scene AbsRel mean and max."""
    from gymnasium.utils import seeding

    from rotenv.observation import Observation
    from rotenv.protocols.camera import CameraReRender
    from rotenv.sim.render import RenderConfig
    from rotenv.sim.scene import build_scene, load_scene_spec

    data = config.data_config()
    seeds = data.scene_seeds("val")
    if config.val_full_scenes is not None:
        seeds = seeds[:config.val_full_scenes]
    spec = load_scene_spec(data.scene)
    groups: dict[str, _DepthStats] = {"all": _DepthStats(), "table/background": _DepthStats(),
                                      "objects": _DepthStats()}
    kinds: dict[str, _DepthStats] = {}
    per_scene = []
    proto = CameraReRender(RenderConfig(width=config.val_width, height=config.val_height, profile="fast"))
    try:
        for s in seeds:
            scene = build_scene(spec, seeding.np_random(int(s))[0])
            proto.reset(scene)
            frame, _ = proto.observe()
            obs = Observation(rgb=frame.rgb, instance=frame.instance, K=proto.intrinsics.K,
                              n_objects=len(scene.objects))
            pred = source(obs, np.random.default_rng(0)).depth_m
            gt = frame.depth_m
            ok = _valid(pred, gt)
            one = _DepthStats()
            one.add(pred[ok], gt[ok])
            per_scene.append(one.row()["AbsRel"])
            groups["all"].add(pred[ok], gt[ok])
            bg = ok & (frame.instance == 0)
            groups["table/background"].add(pred[bg], gt[bg])
            groups["objects"].add(pred[ok & (frame.instance > 0)], gt[ok & (frame.instance > 0)])
            for i, a in enumerate(scene.objects):
                m = ok & (frame.instance == i + 1)
                kinds.setdefault(a.kind, _DepthStats()).add(pred[m], gt[m])
    finally:
        proto.close()
    rows = {k: v.row() for k, v in groups.items()}
    rows.update({f"kind: {k}": kinds[k].row() for k in sorted(kinds)})
    return {"scene_seeds": [int(seeds[0]), int(seeds[-1])] if len(seeds) else [], "scenes": len(seeds),
            "resolution_px": [config.val_width, config.val_height], "rows": rows,
            "per_scene_AbsRel_mean": float(np.mean(per_scene)) if per_scene else float("nan"),
            "per_scene_AbsRel_max": float(np.max(per_scene)) if per_scene else float("nan")}


def time_inference(source: LearnedDepth, width: int, height: int, frames: int) -> float:
    """Median wall time (ms) of one ``source(observation, rng)`` call on a ``width`` x ``height`` frame."""
    from rotenv.observation import Observation

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    K = np.array([[width * 0.9643, 0, (width - 1) / 2], [0, width * 0.9643, (height - 1) / 2], [0, 0, 1.0]])
    obs = Observation(rgb=rgb, instance=np.zeros((height, width), np.int32), K=K, n_objects=0)
    for _ in range(min(3, frames)):
        source(obs, rng)
    times = []
    for _ in range(frames):
        t = time.perf_counter()
        source(obs, rng)
        times.append(1e3 * (time.perf_counter() - t))
    return float(np.median(times))


def train(config: DepthTrainConfig, out_dir: str | Path, data_dir: str | Path | None = None,
          progress: bool = True) -> dict[str, Any]:
    """Render the data (resumable), train, validate; write the model folder ``out_dir``; returns the card."""
    from tqdm import tqdm

    from rotenv.learned.card import count_parameters, plot_losses, seed_everything, write_card
    from rotenv.learned.weights import FILE, save_weights

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data_dir = out / "data" if data_dir is None else Path(data_dir)
    load_start = os.getloadavg()
    t_start = time.perf_counter()
    seed_everything(config.seed, config.threads)
    dcfg = config.data_config()
    write_dataset(dcfg, data_dir, progress=progress)
    t_data = time.perf_counter()

    tr, va = load_split(data_dir, "train"), load_split(data_dir, "val")
    fx = np.unique(tr["K"][:, 0, 0])
    if len(fx) != 1 or not np.allclose(np.concatenate([fx, va["K"][:, 0, 0]]), fx[0]):
        raise InvalidConfigError(f"the dataset in {data_dir} mixes focal lengths ({fx}); the canonical-focal "
                                 "scheme trains at one")
    valid_tr = tr["depth_m"] > 0
    depth_init = float(np.median(tr["depth_m"][valid_tr]))
    model = DepthUNet(base_channels=config.base_channels, levels=config.levels, net_width=dcfg.net_width,
                      net_height=dcfg.net_height, fx_train_px=float(fx[0]), depth_init_m=depth_init)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    n = len(tr["rgb"])
    steps_per_epoch = max(1, n // config.batch_size)  # full batches only (BatchNorm)
    total = steps_per_epoch * config.epochs
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=config.lr, total_steps=total, pct_start=0.15,
                                                div_factor=10.0, final_div_factor=100.0)
    gen = torch.Generator().manual_seed(config.seed)
    va_log, va_valid = _log_target(va["depth_m"])
    history: dict[str, list[float]] = {"train": [], "val": []}
    bar = tqdm(total=total, desc="training depth net", unit="batch", disable=not progress)
    for epoch in range(config.epochs):
        model.train()
        perm = torch.randperm(n, generator=gen).numpy()
        losses = []
        for k in range(steps_per_epoch):
            idx = np.sort(perm[k * config.batch_size:(k + 1) * config.batch_size])
            x = rgb_to_tensor(tr["rgb"][idx])
            y, m = _log_target(tr["depth_m"][idx])
            x, y, m = _augment(x, y, m, gen, config)
            loss = depth_loss(model(x), y, m, config.grad_weight, config.grad_scales)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            losses.append(float(loss.detach()))
            bar.update(1)
            bar.set_postfix(epoch=epoch + 1, loss=f"{losses[-1]:.4f}")
        history["train"].append(float(np.mean(losses)))
        with torch.inference_mode():
            pred = torch.from_numpy(_predict_log(model, va["rgb"]))[:, None]
            history["val"].append(float(depth_loss(pred, va_log, va_valid, config.grad_weight, config.grad_scales)))
    bar.close()
    model.eval()
    t_train = time.perf_counter()

    arch = dict(model.arch)
    weights_path = out / FILE
    digest = save_weights(model.state_dict(), FAMILY, arch, weights_path)
    source = LearnedDepth.from_model(model, threads=config.threads)  # validation and timing on the card's count

    # (1) the dataset's validation views (160x120, the training camera distribution)
    pred = np.exp(_predict_log(model, va["rgb"]))
    st = _DepthStats()
    ok = _valid(pred, va["depth_m"])
    st.add(pred[ok], va["depth_m"][ok])
    # (2) the validation scenes at angle 0, full resolution
    full = validate_full_resolution(source, config)
    t_val = time.perf_counter()
    # (3) inference time at full resolution
    infer_ms = time_inference(source, config.val_width, config.val_height, config.timing_frames)
    t_end = time.perf_counter()

    tr_seeds, va_seeds = dcfg.scene_seeds("train"), dcfg.scene_seeds("val")
    abs_rel = full["rows"]["all"]["AbsRel"]
    card: dict[str, Any] = {
        "title": f"rotenv learned depth ({config.camera}, seed {config.seed})",
        "summary": (f"A {count_parameters(model):,}-parameter U-Net predicting metric depth from one "
                    f"{dcfg.net_width}x{dcfg.net_height} RGB image (canonical focal length "
                    f"{fx[0]:.2f} px at that size, output scaled by fx_actual / fx_train), trained on "
                    f"{n} views of {config.train_scenes} rendered tabletop scenes. Validation AbsRel at angle 0, "
                    f"{config.val_width}x{config.val_height}: {abs_rel:.4f}; inference {infer_ms:.1f} ms/frame "
                    f"with {config.threads} threads."),
        "data": {"camera distribution": config.camera, "camera ranges": (f"roll/pitch/yaw uniform in "
                 f"+-{CAMERAS[config.camera][0]} deg about the reach pose, optical centre +-"
                 f"{CAMERAS[config.camera][1]} m per axis"),
                 "scene": dcfg.scene, "train views": n, "val views": len(va["rgb"]),
                 "views per scene": dcfg.views_per_scene, "render": f"{dcfg.width}x{dcfg.height} fast profile",
                 "net input": f"{dcfg.net_width}x{dcfg.net_height} INTER_AREA; true depth there: INTER_NEAREST",
                 "train scene seeds": f"{int(tr_seeds[0])}..{int(tr_seeds[-1])}",
                 "val scene seeds": f"{int(va_seeds[0])}..{int(va_seeds[-1])}",
                 "seed rule": "all training and validation scenes have seeds >= 1,000,000; smaller seeds "
                              "(evaluation, tests, demos) were never seen"},
        "training": {"seed": config.seed, "epochs": config.epochs, "batch size": config.batch_size,
                     "steps": total, "optimizer": f"AdamW lr {config.lr} (one-cycle), weight decay "
                                                  f"{config.weight_decay}",
                     "loss": (f"L1 on log depth + {config.grad_weight} x gradient matching of the log residual "
                              f"at {config.grad_scales} scales"),
                     "why this loss": ("L1 on log depth is a relative error, what AbsRel measures, and robust to "
                                       "the few large errors at occlusion edges; the gradient term penalises "
                                       "spatially varying residuals (blurred or shifted object edges, tilted "
                                       "planes) that a per-pixel mean lets through"),
                     "augmentation": f"horizontal flip {config.hflip}, colour gain/offset +-{config.color_jitter}",
                     "threads": config.threads, "reproducible": "same seed and thread count: same weights bit for bit",
                     "config": asdict(config)},
        "architecture": {"class": "rotenv.learned.depth_net.DepthUNet", "arch": arch,
                         "parameters": count_parameters(model),
                         "weights file bytes": weights_path.stat().st_size, "sha256": digest,
                         "input": "normalised RGB + 2 pixel-coordinate channels",
                         "output": "log depth at the canonical focal; exp, bilinear upsampling, x fx_actual/fx_train"},
        "time": {"data rendering s": round(t_data - t_start, 1), "training s": round(t_train - t_data, 1),
                 "validation s": round(t_val - t_train, 1), "total s": round(t_end - t_start, 1),
                 "cpu": f"{os.cpu_count()} cores, {platform.processor() or platform.machine()}",
                 "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "(unset)"),
                 "load average at start / end": f"{load_start[0]:.2f} / {os.getloadavg()[0]:.2f}"},
        "validation (angle 0, full resolution)": full["rows"],
        "validation notes": {
            "scenes": f"{full['scenes']} validation scenes (seeds {full['scene_seeds']}), reach pose, angle 0, "
                      f"{config.val_width}x{config.val_height}, prediction upsampled bilinearly, against the "
                      "rendered true depth, pixels valid in both, pooled over all scenes",
            "groups": "table/background = instance id 0; objects = instance id > 0; kind = the object's kind "
                      "(exact per-pixel labels from the render's instance ids)",
            "per-scene AbsRel mean / max": f"{full['per_scene_AbsRel_mean']:.4f} / {full['per_scene_AbsRel_max']:.4f}",
            "target": "AbsRel <= 0.05 " + ("(met)" if abs_rel <= 0.05 else "(MISSED)")},
        "validation (dataset val views, 160x120)": {"all": st.row()},
        "inference": {"ms per frame": round(infer_ms, 2),
                      "frame": f"{config.val_width}x{config.val_height} RGB -> PointMap, {config.threads} threads, "
                               f"median of {config.timing_frames}",
                      "target": "<= 60 ms " + ("(met)" if infer_ms <= 60 else "(MISSED)")},
        "loss history": history,
    }
    write_card(out, card)
    plot_losses(history, out / "loss.png", title=f"depth net ({config.camera}, seed {config.seed})")
    return card


def main(argv: list[str] | None = None) -> None:
    """``python -m rotenv.learned.train_depth --out DIR [--data DIR] [--seed N] [--camera C] [--epochs N] [--tiny]``."""
    import argparse
    import json

    ap = argparse.ArgumentParser(description="train rotenv's monocular metric-depth U-Net on CPU")
    ap.add_argument("--out", required=True, help="model folder to write")
    ap.add_argument("--data", default=None, help="dataset folder (default OUT/data; resumable)")
    ap.add_argument("--camera", default="upright", choices=sorted(CAMERAS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--tiny", action="store_true", help="the tiny preset (a few batches; smoke test)")
    a = ap.parse_args(argv)
    kw: dict[str, Any] = dict(camera=a.camera, seed=a.seed)
    if a.epochs is not None:
        kw["epochs"] = a.epochs
    config = DepthTrainConfig.tiny(**kw) if a.tiny else DepthTrainConfig(**kw)
    card = train(config, a.out, a.data)
    print(json.dumps({k: card[k] for k in ("time", "validation (angle 0, full resolution)", "inference")},
                     indent=1, default=float))


if __name__ == "__main__":
    main()


__all__ = ["DepthTrainConfig", "depth_loss", "time_inference", "train", "validate_full_resolution"]
