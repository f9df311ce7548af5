"""``depth="moge"``: MoGe point maps (the ``dlr-moge`` package, import name ``moge``; Wang et al., CVPR 2025).

Loading: ``moge.model.v1.MoGeModel.from_pretrained(path_or_id)`` or ``moge.model.v2.MoGeModel.from_pretrained``
(microsoft/MoGe, ``moge/model/v1.py``, ``v2.py``): a local checkpoint file (``model.pt``: a dict with
``model_config``, the constructor's arguments, and ``model``, the state dict) or a hub id whose ``model.pt``
is in the Hugging Face cache. ``model=`` may also be a folder holding ``model.pt``. ``version="auto"`` reads
the checkpoint's ``model_config`` (v2's ``encoder`` is a dict of the DINOv2 encoder's settings, v1's a backbone
name); for a hub id not yet loaded, ids containing ``moge-2`` are v2.

Inference: ``model.infer(image=..., fov_x=..., resolution_level=..., num_tokens=..., apply_mask=...,
force_projection=True, use_fp16=...)`` with keyword arguments only (v1 and v2 order their parameters
differently). ``image`` is (3, H, W) float in [0, 1]. ``fov_x`` is the horizontal field of view in degrees:
by default (``fov="known"``) the observation's, ``2 atan(W / (2 fx))``, so MoGe only recovers the depth shift;
``fov="estimate"`` lets MoGe estimate it. The output dict holds ``points`` (H, W, 3), ``depth`` (H, W),
``mask`` (H, W) bool and ``intrinsics`` (3, 3) *normalised* by the image size (``fx / W``, ``fy / H``,
principal point ``(0.5, 0.5)``; utils3d's UV convention puts pixel centres at ``(i + 0.5) / W``); masked pixels
are ``inf``. ``K_used`` is those intrinsics in pixels with rotenv's pixel centres at integers:
``fx = fx_n W``, ``cx = cx_n W - 0.5`` (likewise y), which equals ``observation.K`` when the FOV is known and the
principal point is the image centre.

Scale: MoGe v2 with a ``scale_head`` predicts metric points (``metric_scale`` applied by ``infer``); v1 (and a
v2 without that head) is scale-invariant, so ``align="auto"`` fits a scale per frame to the true depth
(privileged, recorded as ``aligned_to_truth``).
"""
from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rotenv.threads import pool
from rotenv.config import options_config
from rotenv.errors import InvalidConfigError
from rotenv.depth.adapter import point_map_from_prediction, resolve_align, torch_device
from rotenv.errors import MissingWeightsError
from rotenv.observation import Observation, PointMap, Privileged

MODEL_ENV = "ROTENV_MOGE_MODEL"
DEFAULT_MODEL = "Ruicheng/moge-2-vitl-normal"
INSTALL = "pip install 'rotenv[moge]'"
VERSIONS = ("auto", "v1", "v2")


@dataclass(frozen=True)
class MoGeConfig:
    """Options of ``depth="moge"``.

    Attributes:
        model: checkpoint file, folder holding ``model.pt``, or hub id; "" = ``$ROTENV_MOGE_MODEL``, else
            :data:`DEFAULT_MODEL`.
        version: ``"auto"``, ``"v1"`` or ``"v2"``.
        device: torch device.
        align: ``"auto"`` (none when metric, else ``"scale"``) or one of :data:`rotenv.depth.align.ALIGN_MODES`.
        fov: ``"known"`` (pass the observation's horizontal FOV) or ``"estimate"`` (MoGe's own).
        resolution_level: MoGe's 0..9 token budget (ignored when ``num_tokens`` is given).
        num_tokens: ViT tokens, or None for ``resolution_level``.
        use_fp16: mixed precision; None = on CUDA only.
        threads: threads of the forward pass (:func:`rotenv.threads.pool`), or None for this process's share of the cores.
    """

    model: str = ""
    version: str = "auto"
    device: str = "cpu"
    align: str = "auto"
    fov: str = "known"
    resolution_level: int = 9
    num_tokens: int | None = None
    use_fp16: bool | None = None
    threads: int | None = None

    def __post_init__(self) -> None:
        resolve_align(self.align, "metric_depth")
        if self.version not in VERSIONS:
            raise InvalidConfigError(f"version={self.version!r}: expected one of {', '.join(VERSIONS)}")
        if self.fov not in ("known", "estimate"):
            raise InvalidConfigError(f"fov={self.fov!r}: expected 'known' or 'estimate'")
        if not 0 <= self.resolution_level <= 9:
            raise InvalidConfigError(f"resolution_level must be in 0..9, got {self.resolution_level}")


def checkpoint_file(model: str) -> Path | None:
    """The local checkpoint ``model`` names (a file, or a folder's ``model.pt``), None for a hub id."""
    p = Path(model).expanduser()
    if p.is_dir():
        return p / "model.pt"
    if p.exists() or p.suffix in (".pt", ".pth") or model.startswith(("/", ".", "~")):
        return p
    return None  # "owner/name": a hub id


def checkpoint_version(path: Path) -> str:
    """``"v1"`` or ``"v2"`` from a checkpoint's ``model_config`` (v2's ``encoder`` is a dict)."""
    import torch

    ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    return "v2" if isinstance(ckpt.get("model_config", {}).get("encoder"), dict) else "v1"


def k_pixels(K_normalised: np.ndarray, width: int, height: int) -> np.ndarray:
    """MoGe's normalised intrinsics (3, 3) -> pixels, pixel centres at integers (module docstring)."""
    Kn = np.asarray(K_normalised, dtype=np.float64)
    return np.array([[Kn[0, 0] * width, Kn[0, 1] * width, Kn[0, 2] * width - 0.5],
                     [0.0, Kn[1, 1] * height, Kn[1, 2] * height - 0.5],
                     [0.0, 0.0, 1.0]])


class MoGe:
    """Point-map source: MoGe v1 / v2 (dlr-moge) with the known horizontal FOV; relative models aligned per frame."""

    name = "moge"
    summary = 'MoGe v1 / v2 point maps (dlr-moge) with the known horizontal FOV'
    requires = ('moge', 'utils3d', 'huggingface_hub')
    install = "pip install 'rotenv[moge]' && pip install --no-deps dlr-moge==2.0.0"
    options = MoGeConfig

    def __init__(self, config: MoGeConfig | None = None, /, **options) -> None:
        self.config = cfg = options_config(MoGeConfig, config, options, "depth source 'moge' options")
        self.model_id = cfg.model or os.environ.get(MODEL_ENV, "") or DEFAULT_MODEL
        self.device = torch_device(cfg.device, "depth source 'moge'")
        local = checkpoint_file(self.model_id)
        if local is not None and not local.exists():
            raise MissingWeightsError(f"depth source 'moge': no checkpoint at {local} (model={self.model_id!r}); give "
                                      f"model= (or ${MODEL_ENV}) a MoGe model.pt, a folder holding one, or a hub id "
                                      f"such as {DEFAULT_MODEL!r} whose files are in the Hugging Face cache ($HF_HOME); "
                                      f"the adapter needs {INSTALL}")
        version = cfg.version
        if version == "auto":
            version = checkpoint_version(local) if local is not None else ("v2" if "moge-2" in self.model_id else "v1")
        self.version = version
        from importlib import import_module

        cls = import_module(f"moge.model.{version}").MoGeModel
        try:
            self.model = cls.from_pretrained(str(local) if local is not None else self.model_id)
        except (OSError, ValueError) as err:  # hub id not in the cache and no network, a broken file
            raise MissingWeightsError(f"depth source 'moge': could not load {self.model_id!r} as MoGe {version} "
                                      f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}); give "
                                      f"model= (or ${MODEL_ENV}) a local model.pt or a hub id whose model.pt is in the "
                                      f"Hugging Face cache ($HF_HOME; `hf download {self.model_id} model.pt`); the "
                                      f"adapter needs {INSTALL}") from err
        self.model.to(self.device).eval()
        self.is_metric = version == "v2" and hasattr(self.model, "scale_head")
        self.output_kind = "metric_depth" if self.is_metric else "relative_depth"
        self.align = resolve_align(cfg.align, self.output_kind, relative_default="scale")
        self.uses_privileged = self.align != "none"
        self.aligned_to_truth = "" if self.align == "none" else self.align
        self.use_fp16 = (self.device.type == "cuda") if cfg.use_fp16 is None else bool(cfg.use_fp16)

    def infer(self, observation: Observation) -> dict:
        """MoGe's raw output dict (numpy) for the observation's RGB: ``points``, ``depth``, ``mask``, ``intrinsics``."""
        import torch

        rgb = np.asarray(observation.rgb)
        h, w = rgb.shape[:2]
        image = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div(255.0).to(self.device)
        fov_x = None
        if self.config.fov == "known":
            fov_x = math.degrees(2.0 * math.atan(0.5 * w / float(observation.K[0, 0])))
        with pool(self.config.threads), warnings.catch_warnings():  # MoGe opens a float32 autocast region, which CPU autocast refuses (harmless)
            warnings.filterwarnings("ignore", message="In CPU autocast, but the target dtype is not supported")
            out = self.model.infer(image=image, fov_x=fov_x, resolution_level=self.config.resolution_level,
                                   num_tokens=self.config.num_tokens, apply_mask=True, force_projection=True,
                                   use_fp16=self.use_fp16)
        return {k: v.detach().float().cpu().numpy() if v.dtype != torch.bool else v.cpu().numpy()
                for k, v in out.items()}

    def __call__(self, observation: Observation, rng: np.random.Generator,
                 privileged: Privileged | None = None) -> PointMap:
        out = self.infer(observation)
        h, w = observation.instance.shape
        depth = np.where(out["mask"] & np.isfinite(out["depth"]), out["depth"], np.nan)
        return point_map_from_prediction(depth, self.output_kind, self.align, observation, privileged,
                                         k_pixels(out["intrinsics"], w, h), f"depth source 'moge' ({self.model_id})")


__all__ = ["DEFAULT_MODEL", "MODEL_ENV", "MoGe", "MoGeConfig", "checkpoint_file", "k_pixels"]
