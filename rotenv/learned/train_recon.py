"""Train the learned reconstructor (:mod:`rotenv.learned.recon_net`) on the env's own views, on a CPU.

``train(config, out_dir)`` renders the dataset (:func:`rotenv.learned.data.write_dataset`; resumable), trains,
validates on the held-out validation scenes of the same camera distribution and writes ``model.safetensors``
(family ``"recon"``, arch = the network's constructor arguments incl. the label list), ``model_card.json`` /
``model_card.md`` and ``loss.png`` into ``out_dir``. Same config and thread count -> identical weights.

Loss per object (camera frame): cross-entropy on the label + the symmetry-aware rotation loss
(:func:`rotenv.learned.recon_net.rotation_loss`) + ``offset_weight * |offset error| / norm_m`` (L1, summed
over axes) + ``extent_weight * |log extent error|`` (L1 on log metres, summed over axes).

Augmentation (training batches only; validation sees clean inputs, like the true-depth env): a fresh random
``n_points`` of the 512 stored points per object each epoch; with probability ``noise_prob`` D435-like depth
noise along each pixel's ray, sigma = U(0, 1) * ``depth_noise_coef`` * z^2 (2.5 mm at 0.5 m at the top of the
range); with probability ``dropout_prob`` up to ``max_dropout`` of the points replaced by copies of the
others (holes); per-object brightness U(1 -/+ ``colour_jitter``). Nothing rotates the camera: the camera
distribution is the dataset's ("upright" or "augmented"), which is the comparison the study makes.

Run: ``python -m rotenv.learned.train_recon --camera upright --out runs/recon_upright --data /tmp/recon_data``.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rotenv.errors import InvalidConfigError
from rotenv.learned import card as card_mod
from rotenv.learned import data as data_mod
from rotenv.learned.recon_net import (build_net, net_inputs, rot6d_to_matrix, rot6d_to_matrix_np, rotation_loss,
                                      subsample_indices)
from rotenv.learned.weights import FILE, save_weights
from rotenv import so3


@dataclass(frozen=True)
class ReconTrainConfig:
    """One training run. Dataset fields go to :class:`rotenv.learned.data.DatasetConfig` (seed picks the
    scene-seed block and seeds the model); lengths in metres; ``threads``: torch CPU threads (reproducibility
    holds per thread count)."""

    camera: str = "upright"
    seed: int = 0
    train_scenes: int = 400
    val_scenes: int = 40
    views_per_scene: int = 4
    epochs: int = 30
    batch: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-5
    warmup_frac: float = 0.03
    grad_clip: float = 5.0
    n_points: int = 256
    point_widths: tuple[int, ...] = (64, 128, 256)
    head_widths: tuple[int, ...] = (256, 128)
    norm_m: float = 0.1
    rot_weight: float = 5.0
    offset_weight: float = 1.0
    extent_weight: float = 2.0
    tilt_weight: float = 1.0
    noise_prob: float = 0.5
    depth_noise_coef: float = 0.01  # sigma_z = coef * z^2, z in m (D435-like)
    dropout_prob: float = 0.5
    max_dropout: float = 0.3
    colour_jitter: float = 0.15
    threads: int = 1
    scene: str = "tabletop"

    def __post_init__(self) -> None:
        self.dataset()  # validates camera, seed and sizes
        for k in ("epochs", "batch", "n_points", "threads"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidConfigError(f"recon training {k} must be a positive integer, got {v!r}")
        if self.n_points > 512:
            raise InvalidConfigError(f"recon training n_points must be <= 512 (the dataset's points per object), "
                                     f"got {self.n_points}")
        for k in ("lr", "norm_m"):
            if not getattr(self, k) > 0:
                raise InvalidConfigError(f"recon training {k} must be positive, got {getattr(self, k)!r}")
        for k in ("noise_prob", "dropout_prob", "max_dropout", "colour_jitter", "warmup_frac"):
            if not 0.0 <= getattr(self, k) < 1.0 + (k.endswith("prob")):
                raise InvalidConfigError(f"recon training {k} must be in [0, 1], got {getattr(self, k)!r}")

    def dataset(self) -> data_mod.DatasetConfig:
        return data_mod.DatasetConfig(camera=self.camera, seed=self.seed, train_scenes=self.train_scenes,
                                      val_scenes=self.val_scenes, views_per_scene=self.views_per_scene,
                                      points_per_object=512, scene=self.scene)

    @classmethod
    def tiny(cls, camera: str = "upright", seed: int = 0) -> "ReconTrainConfig":
        """A few batches end to end (tests): 3 training scenes, 1 validation scene, 2 views each, 4 epochs."""
        return cls(camera=camera, seed=seed, train_scenes=3, val_scenes=1, views_per_scene=2, epochs=4, batch=8,
                   n_points=64, point_widths=(16, 32), head_widths=(32,))


_FIELDS = ("obj_points_cam", "obj_rgb", "obj_R_cam_obj", "obj_t_cam_m", "obj_scale_m", "obj_extent", "obj_label",
           "obj_symmetry")


def _arrays(folder: Path, split: str) -> dict[str, np.ndarray]:
    d = data_mod.load_split(folder, split)
    return {k: d[k] for k in _FIELDS}


def _augment(pts: np.ndarray, rgb: np.ndarray, cfg: ReconTrainConfig,
             rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(B, P, 3) camera-frame points (m), (B, P, 3) colours -> augmented copies (see the module docstring)."""
    B, P, _ = pts.shape
    pts = pts.astype(np.float64)
    z = np.maximum(pts[..., 2:3], 1e-3)
    noisy = rng.random(B) < cfg.noise_prob
    sigma = (rng.random(B) * noisy)[:, None, None] * cfg.depth_noise_coef * z**2
    pts = pts * (1.0 + sigma * rng.standard_normal((B, P, 1)) / z)  # along the ray: z changes, the pixel does not
    drop = rng.random(B) < cfg.dropout_prob
    keep_n = np.maximum(1, np.round(P * (1.0 - drop * rng.random(B) * cfg.max_dropout))).astype(int)
    ar = np.arange(P)[None]
    idx = np.where(ar < keep_n[:, None], ar, np.floor(rng.random((B, P)) * keep_n[:, None]).astype(int))
    pts = np.take_along_axis(pts, idx[..., None], axis=1)
    rgb = np.take_along_axis(rgb.astype(np.float64), idx[..., None], axis=1)
    gain = 1.0 + rng.uniform(-cfg.colour_jitter, cfg.colour_jitter, (B, 1, 1))
    return pts, np.clip(rgb * gain, 0.0, 255.0)


def _losses(net, pts: np.ndarray, rgb: np.ndarray, a: dict[str, np.ndarray], rows: np.ndarray,
            cfg: ReconTrainConfig) -> tuple[Any, dict[str, float]]:
    """The mean training loss (torch scalar) over ``rows`` of ``a`` for the given inputs, and its parts."""
    import torch

    feats, view, c = net_inputs(pts, rgb, cfg.norm_m)
    out = net(torch.from_numpy(feats), torch.from_numpy(view))
    label = torch.from_numpy(a["obj_label"][rows].astype(np.int64))
    sym = torch.from_numpy(a["obj_symmetry"][rows].astype(np.int64))
    R_true = torch.from_numpy(a["obj_R_cam_obj"][rows].astype(np.float32))
    off_true = torch.from_numpy((a["obj_t_cam_m"][rows] - c).astype(np.float32))
    log_ext = torch.from_numpy(np.log(a["obj_scale_m"][rows, None] * a["obj_extent"][rows]).astype(np.float32))
    ce = torch.nn.functional.cross_entropy(out["logits"], label)
    rot = rotation_loss(rot6d_to_matrix(out["rot6d"]), R_true, sym, cfg.tilt_weight).mean()
    off = (out["offset_m"] - off_true).abs().sum(1).mean() / 0.01 * cfg.offset_weight  # 1 per cm
    ext = (out["log_extent_m"] - log_ext).abs().sum(1).mean() * cfg.extent_weight
    total = ce + cfg.rot_weight * rot + off + ext
    return total, {k: float(v.detach()) for k, v in (("label", ce), ("rotation", rot), ("offset", off), ("extent", ext))}


def _eval_inputs(a: dict[str, np.ndarray], n_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic clean inputs, as at inference: object row k subsampled with seed k."""
    n, P0 = a["obj_points_cam"].shape[:2]
    idx = np.stack([subsample_indices(P0, n_points, seed=k) for k in range(n)]) if n else np.zeros((0, n_points), int)
    return (np.take_along_axis(a["obj_points_cam"], idx[..., None], axis=1),
            np.take_along_axis(a["obj_rgb"], idx[..., None], axis=1))


def layout_errors(R_pred: np.ndarray, t_pred_m: np.ndarray, s_pred_m: np.ndarray, R_true: np.ndarray,
                  t_true_m: np.ndarray, s_true_m: np.ndarray, symmetry: np.ndarray) -> dict[str, np.ndarray]:
    """Per-object errors (N,): ``tilt_deg`` (angle between predicted and true canonical +Z), ``rot_deg``
    (symmetry-aware: none geodesic; z2 the smaller to R or R Rz(pi); axial_z the tilt), ``trans_cm``,
    ``scale_pct``. ``symmetry``: indices into :data:`rotenv.learned.data.SYMMETRIES`."""
    tilt = np.array([so3.vector_angle_deg(a[:, 2], b[:, 2]) for a, b in zip(R_pred, R_true)], dtype=np.float64)
    rot = np.empty(len(R_pred))
    flip = np.diag([-1.0, -1.0, 1.0])
    for k, (Rp, Rt, sy) in enumerate(zip(R_pred, R_true, symmetry)):
        name = data_mod.SYMMETRIES[int(sy)]
        if name == "axial_z":
            rot[k] = tilt[k]
        else:
            d = so3.relative_angle_deg(Rp, Rt)
            rot[k] = min(d, so3.relative_angle_deg(Rp, Rt @ flip)) if name == "z2" else d
    return {"tilt_deg": tilt, "rot_deg": rot, "trans_cm": 100.0 * np.linalg.norm(t_pred_m - t_true_m, axis=1),
            "scale_pct": 100.0 * np.abs(s_pred_m - s_true_m) / s_true_m}


def evaluate(net, a: dict[str, np.ndarray], labels: list[str], n_points: int, norm_m: float) -> dict[str, dict]:
    """Validation metrics ``{kind or "overall": {metric: value}}``: medians of :func:`layout_errors`, label
    accuracy (%), object count; clean deterministic inputs as at inference."""
    import torch

    pts, rgb = _eval_inputs(a, n_points)
    preds = {"label": [], "R": [], "t": [], "s": []}
    with torch.no_grad():
        for j in range(0, len(pts), 256):
            feats, view, c = net_inputs(pts[j:j + 256], rgb[j:j + 256], norm_m)
            out = net(torch.from_numpy(feats), torch.from_numpy(view))
            preds["label"].append(out["logits"].argmax(1).numpy())
            preds["R"].append(rot6d_to_matrix_np(out["rot6d"].numpy()))
            preds["t"].append(c + out["offset_m"].numpy().astype(np.float64))
            preds["s"].append(np.exp(out["log_extent_m"].numpy().astype(np.float64)).max(1))
    p = {k: np.concatenate(v) for k, v in preds.items()}
    err = layout_errors(p["R"], p["t"], p["s"], a["obj_R_cam_obj"], a["obj_t_cam_m"], a["obj_scale_m"],
                        a["obj_symmetry"])
    ok = p["label"] == a["obj_label"]
    rows: dict[str, dict] = {}
    for name, sel in [(lab, a["obj_label"] == k) for k, lab in enumerate(labels)] + [("overall", slice(None))]:
        n = int(np.count_nonzero(ok[sel] | ~ok[sel]))
        if n == 0:
            continue
        rows[name] = {"objects": n, **{f"median_{k}": float(np.median(v[sel])) for k, v in err.items()},
                      "label_acc_pct": float(100.0 * ok[sel].mean())}
    return rows


def _lr_at(step: int, total: int, cfg: ReconTrainConfig) -> float:
    warm = max(1, int(cfg.warmup_frac * total))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    return cfg.lr * (0.02 + 0.98 * 0.5 * (1.0 + np.cos(np.pi * (step - warm) / max(1, total - warm))))


def train(config: ReconTrainConfig, out_dir: str | Path, data_dir: str | Path | None = None,
          progress: bool = True) -> dict:
    """Render the dataset (into ``data_dir``, default ``out_dir/"data"``; resumable), train, validate and write
    the model folder into ``out_dir``. Returns the model card (dict)."""
    import torch
    from tqdm import tqdm

    cfg = config
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data_dir = Path(data_dir) if data_dir is not None else out / "data"
    t0 = time.perf_counter()
    ds = cfg.dataset()
    data_mod.write_dataset(ds, data_dir, progress=progress)
    meta = data_mod.read_meta(data_dir)
    labels = list(meta["labels"])
    tr, va = _arrays(data_dir, "train"), _arrays(data_dir, "val")
    if len(tr["obj_label"]) == 0:
        raise InvalidConfigError(f"{data_dir}: the training split has no object samples; use more scenes")
    t_data = time.perf_counter() - t0

    card_mod.seed_everything(cfg.seed, cfg.threads)
    net = build_net(labels, n_points=cfg.n_points, point_widths=cfg.point_widths, head_widths=cfg.head_widths,
                    norm_m=cfg.norm_m, scene=cfg.scene)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    n = len(tr["obj_label"])
    per_epoch = max(1, int(np.ceil(n / cfg.batch)))
    total = per_epoch * cfg.epochs
    rng = np.random.default_rng([cfg.seed, 7321])
    va_pts, va_rgb = _eval_inputs(va, cfg.n_points) if len(va["obj_label"]) else (None, None)
    history: dict[str, list[float]] = {"train": [], "val": []}
    step = 0
    t1 = time.perf_counter()
    bar = tqdm(total=total, desc=f"training recon ({cfg.camera})", unit="batch", disable=not progress)
    for epoch in range(cfg.epochs):
        net.train()
        order = rng.permutation(n)
        run, seen = 0.0, 0
        for j in range(per_epoch):
            rows = np.sort(order[j * cfg.batch:(j + 1) * cfg.batch])
            sub = np.argsort(rng.random((len(rows), tr["obj_points_cam"].shape[1])), axis=1)[:, :cfg.n_points]
            pts = np.take_along_axis(tr["obj_points_cam"][rows], sub[..., None], axis=1)
            rgb = np.take_along_axis(tr["obj_rgb"][rows], sub[..., None], axis=1)
            pts, rgb = _augment(pts, rgb, cfg, rng)
            for g in opt.param_groups:
                g["lr"] = _lr_at(step, total, cfg)
            loss, _ = _losses(net, pts, rgb, tr, rows, cfg)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            opt.step()
            step += 1
            run += float(loss.detach()) * len(rows)
            seen += len(rows)
            bar.update(1)
        history["train"].append(run / seen)
        net.eval()
        if va_pts is not None:
            with torch.no_grad():
                vl = [float(_losses(net, va_pts[k:k + 256], va_rgb[k:k + 256], va, np.arange(k, min(k + 256, len(va_pts))),
                                    cfg)[0]) * len(va_pts[k:k + 256]) for k in range(0, len(va_pts), 256)]
            history["val"].append(sum(vl) / len(va_pts))
        bar.set_postfix(train=f"{history['train'][-1]:.3f}", val=f"{history['val'][-1]:.3f}" if history["val"] else "-")
    bar.close()
    t_train = time.perf_counter() - t1
    net.eval()
    metrics = evaluate(net, va, labels, cfg.n_points, cfg.norm_m) if va_pts is not None else {}
    digest = save_weights(net.state_dict(), "recon", net.arch, out / FILE)
    card_mod.plot_losses(history, out / "loss.png", title=f"learned reconstructor ({cfg.camera} camera)")
    card = _card(cfg, net, meta, metrics, history, digest, t_data, t_train, time.perf_counter() - t0)
    card_mod.write_card(out, card)
    return card


def _card(cfg: ReconTrainConfig, net, meta: dict, metrics: dict, history: dict, digest: str, t_data: float,
          t_train: float, t_total: float) -> dict:
    import torch

    ds = cfg.dataset()
    (r, p, y), dp = data_mod.CAMERAS[cfg.camera]
    tr_seeds, va_seeds = ds.scene_seeds("train"), ds.scene_seeds("val")
    return {
        "title": f"rotenv learned reconstructor -- {cfg.camera} camera, seed {cfg.seed}",
        "summary": (f"A PointNet over {cfg.n_points} masked point-map points (camera frame) + RGB per object that "
                    "predicts the object-set label, a 6D rotation (Gram-Schmidt), the canonical origin as an offset "
                    "from the points' centroid and the canonical bbox extents; the canonical mesh is the label's "
                    "closed template scaled to those extents. Trained on the env's own "
                    f"'{cfg.camera}' views only; it never sees truth, gravity or the camera motion at inference."),
        "data": {"camera distribution": f"{cfg.camera}: roll +-{r}, pitch +-{p}, yaw +-{y} deg about the reach pose, "
                                        f"optical centre jitter +-{100 * dp:.0f} cm per axis",
                 "scene": cfg.scene, "dataset seed": cfg.seed,
                 "train scene seeds": f"{int(tr_seeds[0])}..{int(tr_seeds[-1])} ({len(tr_seeds)} scenes)",
                 "val scene seeds": (f"{int(va_seeds[0])}..{int(va_seeds[-1])} ({len(va_seeds)} scenes)"
                                     if len(va_seeds) else "none"),
                 "views per scene": cfg.views_per_scene, "views": meta.get("views"), "objects": meta.get("objects"),
                 "depth": "true rendered depth (640x480), 512 masked points stored per object",
                 "labels": meta["labels"]},
        "model": {"architecture": (f"PointNet: per-point MLP 6->{'->'.join(map(str, cfg.point_widths))} (ReLU), max "
                                   f"pool, + 4 view features (centroid direction, distance), head "
                                   f"{'->'.join(map(str, cfg.head_widths))} -> {len(meta['labels'])} logits + 6D "
                                   "rotation + 3 offset + 3 log extents"),
                  "why": ("permutation-invariant, robust to missing points (max pool) and fast on a CPU: a few dense "
                          "layers over (B, P, 6); the metric, centroid-centred xyz keeps size visible; no batch "
                          "norm so a view's output does not depend on its batch"),
                  "parameters": card_mod.count_parameters(net), "input points": cfg.n_points,
                  "xyz normalisation": f"(p - centroid) / {cfg.norm_m} m", "sha256": digest},
        "symmetry_in_the_loss": {
            "none": "chordal |R_pred - R|^2 (full rotation)",
            "z2 (box, book)": "min(|R_pred - R|^2, |R_pred - R Rz(pi)|^2)",
            "axial_z (can, bowl, bottle, cup)": "0: only canonical +Z counts, via the tilt term",
            "all": f"+ {cfg.tilt_weight} * |R_pred e_z - R e_z|^2 (tilt, invariant under every symmetry)",
            "weighting": (f"{cfg.rot_weight} * rotation loss + label cross-entropy + {cfg.offset_weight} * L1(offset) / 1 cm + {cfg.extent_weight} * "
                            "L1(log extents)")},
        "augmentation": {"points": f"a fresh random {cfg.n_points} of the 512 stored points per object and epoch",
                         "depth noise": (f"p={cfg.noise_prob}: along the ray, sigma = U(0,1) * {cfg.depth_noise_coef}"
                                         " * z^2 (D435-like, <= 2.5 mm at 0.5 m)"),
                         "dropout": f"p={cfg.dropout_prob}: up to {cfg.max_dropout:.0%} of the points replaced by "
                                    "copies of the others",
                         "colour": f"brightness x U(1-{cfg.colour_jitter}, 1+{cfg.colour_jitter})",
                         "camera": "none beyond the dataset's camera distribution"},
        "training": {"epochs": cfg.epochs, "batch": cfg.batch, "optimiser": f"AdamW lr {cfg.lr}, weight decay "
                     f"{cfg.weight_decay}, {cfg.warmup_frac:.0%} warm-up then cosine to 2 %, grad clip {cfg.grad_clip}",
                     "seed": cfg.seed, "torch threads": cfg.threads, "torch": torch.__version__,
                     "data time s": round(t_data, 1), "training time s": round(t_train, 1),
                     "total time s": round(t_total, 1),
                     "final train loss": history["train"][-1] if history["train"] else None,
                     "final val loss": history["val"][-1] if history["val"] else None},
        "validation": metrics,
        "losses": {k: [round(float(x), 5) for x in v] for k, v in history.items()},
        "validation_note": ("held-out validation scenes of the same camera distribution, true depth, clean inputs "
                            "(deterministic subsample as at inference); tilt = angle between predicted and true "
                            "canonical +Z; rot = symmetry-aware rotation error (axial_z: tilt; z2: modulo a half "
                            "turn); trans = canonical-origin error; scale = |s_pred - s| / s; medians"),
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera", default="upright", choices=sorted(data_mod.CAMERAS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--data", default=None)
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--epochs", type=int, default=None)
    ap.add_argument("--train-scenes", type=int, default=None)
    args = ap.parse_args(argv)
    cfg = ReconTrainConfig.tiny(args.camera, args.seed) if args.tiny else ReconTrainConfig(args.camera, args.seed)
    if args.epochs:
        cfg = replace(cfg, epochs=args.epochs)
    if args.train_scenes:
        cfg = replace(cfg, train_scenes=args.train_scenes)
    c = train(cfg, args.out, args.data)
    for name, row in c["validation"].items():
        print(name, {k: round(v, 2) for k, v in row.items()})
    print("times", {k: v for k, v in c["training"].items() if k.endswith("time s")})


if __name__ == "__main__":
    main()


__all__ = ["ReconTrainConfig", "evaluate", "layout_errors", "train"]
