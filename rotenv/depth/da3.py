"""``depth="da3"``: Depth Anything 3 (the ``depth-anything-3`` package, import name ``depth_anything_3``;
ByteDance Seed, 2025), one view at a time.

Only the bare network is used. ``depth-anything-3`` 0.1.1 declares ``numpy<2`` and a CUDA stack, so it is installed
with ``--no-deps`` plus what its network imports (``addict``, ``omegaconf``, ``einops``). Its high-level
``depth_anything_3.api.DepthAnything3`` is *not* imported: its input processor
(``utils/io/input_processor.py``) needs torchvision, and no torchvision wheel works with rotenv's torch here.

Loading (``model`` a hub id or a local folder): the files ``DepthAnything3.save_pretrained`` writes
(``PyTorchModelHubMixin``, ``api.py``): ``config.json`` with the preset name (``{"model_name": "da3-small"}``) and
``model.safetensors`` with the network's weights under the ``model.`` prefix (``safetensors.torch.save_model``:
tensors the network shares are stored once, so it is read back with ``load_model``, as the mixin does). A hub id
is read with ``huggingface_hub.snapshot_download`` (the local cache, ``HF_HOME``). The network is built as
``api.py`` builds it, ``create_object(load_config(MODEL_REGISTRY[model_name]))`` (``cfg.py``, ``registry.py``,
the preset's YAML in ``configs/``), and every tensor of the network must be in the checkpoint.

Per view (``api.py``'s ``inference`` pipeline without torchvision): the image is resized with its longest side
to ``process_res`` and each side rounded to a multiple of 14 (``input_processor.py``'s ``upper_bound_resize``;
bilinear with antialiasing here, cv2 there), ImageNet-normalised, run through ``DepthAnything3Net.forward``
(``model/da3.py``; images ``(B, N, 3, h, w)``, ``N = 1`` view, float32 on the CPU, ``api.py``'s autocast on CUDA)
and converted by ``utils/io/output_processor.py``'s ``OutputProcessor`` into a ``Prediction`` (``specs.py``:
``depth`` (N, h, w), ``conf``, ``intrinsics``, ``is_metric``). The depth is resized back to the image (bilinear).

What the depth means (``model_name``):

* ``da3nested-*``: metric depth (metres; the network sets ``is_metric = 1``, and a prediction from any other
  preset has a false ``is_metric``: ``0``, or ``{}`` from ``OutputProcessor``'s ``getattr`` on an ``addict.Dict``);
* ``da3metric-*``: metric after DA3's conversion ``depth * focal / 300`` (``utils/alignment.py``,
  ``apply_metric_scaling``), with the observation's focal length at the processing resolution;
* the any-view presets (``da3-small`` ... ``da3-giant``) and ``da3mono-*``: relative depth (up to scale);
  ``align="auto"`` fits ``"scale_shift"`` (a superset of the scale it needs; ``align="scale"`` fits the scale only).

The points are back-projected with the observation's ``K`` (``K_used``), not the network's estimated intrinsics
(kept in :meth:`DA3Depth.raw`'s ``Prediction``). The known intrinsics are not passed to the network: DA3
conditions on a camera only through its camera encoder, together with extrinsics, which one view does not have.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rotenv.threads import pool
from rotenv.config import options_config
from rotenv.errors import InvalidConfigError, RotenvInputError
from rotenv.depth.adapter import point_map_from_prediction, resolve_align, torch_device
from rotenv.errors import MissingWeightsError
from rotenv.observation import Observation, PointMap, Privileged

#: environment variable naming the default model (a hub id or a local folder)
MODEL_ENV = "ROTENV_DA3_MODEL"
#: the model used when neither ``model=`` nor the environment variable names one (metric, single view)
DEFAULT_MODEL = "depth-anything/DA3METRIC-LARGE"
INSTALL = ("pip install 'rotenv[da3]' && pip install --no-deps depth-anything-3==0.1.1")
PATCH = 14
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
METRIC_FOCAL = 300.0  # apply_metric_scaling's scale_factor (depth_anything_3/utils/alignment.py)


@dataclass(frozen=True)
class DA3Config:
    """Options of ``depth="da3"``.

    Attributes:
        model: hub id or local ``save_pretrained`` folder; "" = ``$ROTENV_DA3_MODEL``, else :data:`DEFAULT_MODEL`.
        device: torch device (``"cpu"``, ``"cuda"``, ``"cuda:1"``).
        align: ``"auto"`` or one of :data:`rotenv.depth.align.ALIGN_MODES`.
        process_res: the longest side of the network's input, px (DA3's default 504).
        local_files_only: never reach the network (``snapshot_download``'s ``local_files_only``).
        threads: threads of the forward pass (:func:`rotenv.threads.pool`), or None for this process's share of the cores.
    """

    model: str = ""
    device: str = "cpu"
    align: str = "auto"
    process_res: int = 504
    local_files_only: bool = False
    threads: int | None = None

    def __post_init__(self) -> None:
        resolve_align(self.align, "metric_depth")  # validates the name
        if self.process_res < PATCH:
            raise InvalidConfigError(f"process_res must be >= {PATCH} px, got {self.process_res}")
        if self.threads is not None and self.threads < 1:
            raise InvalidConfigError(f"threads must be >= 1 or None, got {self.threads}")


def output_kind_of(model_name: str) -> str:
    """What a DA3 preset's depth is (module docstring): ``"metric_depth"`` or ``"relative_depth"``."""
    return "metric_depth" if model_name.startswith(("da3nested", "da3metric")) else "relative_depth"


def process_size(h: int, w: int, process_res: int) -> tuple[int, int]:
    """The network's input size (h', w') px for an (h, w) image: longest side ``process_res``, each side then
    rounded to the nearest multiple of 14 (at least 14), as ``input_processor.py``'s ``upper_bound_resize``."""
    s = process_res / max(h, w)
    nh, nw = max(1, round(h * s)), max(1, round(w * s))
    return max(PATCH, round(nh / PATCH) * PATCH), max(PATCH, round(nw / PATCH) * PATCH)


def looks_like_hub_id(model: str) -> bool:
    """Whether ``model`` reads as a hub id ``"org/name"`` rather than a path."""
    return not model.startswith(("/", ".", "~")) and model.count("/") == 1


class DA3Depth:
    """Point-map source: Depth Anything 3's bare network on one view; relative presets aligned per frame."""

    name = "da3"
    summary = "Depth Anything 3's bare network, one view; relative presets aligned per frame"
    requires = ('depth_anything_3', 'addict', 'omegaconf', 'einops', 'safetensors', 'huggingface_hub')
    install = "pip install 'rotenv[da3]' && pip install --no-deps depth-anything-3==0.1.1"
    options = DA3Config

    def __init__(self, config: DA3Config | None = None, /, **options) -> None:
        import torch
        from safetensors.torch import load_model

        from depth_anything_3.cfg import create_object, load_config
        from depth_anything_3.registry import MODEL_REGISTRY

        self.config = cfg = options_config(DA3Config, config, options, "depth source 'da3' options")
        self.model_id = cfg.model or os.environ.get(MODEL_ENV, "") or DEFAULT_MODEL
        self.device = torch_device(cfg.device, "depth source 'da3'")
        folder = self._folder()
        try:
            meta = json.loads((folder / "config.json").read_text())
        except (OSError, ValueError) as err:
            raise self._missing(f"{folder} holds no readable config.json ({type(err).__name__}: {err})") from err
        self.model_name = meta.get("model_name", "da3-large")  # DepthAnything3.__init__'s default
        if self.model_name not in MODEL_REGISTRY:
            raise InvalidConfigError(f"depth source 'da3': {self.model_id!r} names the preset {self.model_name!r}, "
                                     f"which depth_anything_3 does not have ({', '.join(MODEL_REGISTRY)})")
        self.net = create_object(load_config(MODEL_REGISTRY[self.model_name]))
        holder = torch.nn.Module()  # DepthAnything3 keeps the network as .model: the checkpoint's "model." keys
        holder.model = self.net
        weights = folder / "model.safetensors"
        if not weights.is_file():
            raise self._missing(f"{folder} holds no model.safetensors")
        try:  # as PyTorchModelHubMixin._load_as_safetensor (huggingface_hub/hub_mixin.py; shared tensors stored once)
            missing, unexpected = load_model(holder, str(weights), strict=False)
        except (RuntimeError, OSError, ValueError) as err:
            raise self._missing(f"its weights do not fit the preset {self.model_name!r} "
                                f"({type(err).__name__}: {str(err).strip().splitlines()[0][:300]})") from err
        if missing:  # the mixin's default strict=False would leave these random: refused
            raise self._missing(f"its weights do not fit the preset {self.model_name!r} ({len(missing)} of the "
                                f"network's tensors are not in model.safetensors, e.g. {sorted(missing)[0]!r})")
        #: checkpoint tensors the network has no place for (ignored, as the mixin's default strict=False does)
        self.unexpected_keys = tuple(sorted(unexpected))
        self.net.to(self.device).eval()
        self.output_kind = output_kind_of(self.model_name)
        self.align = resolve_align(cfg.align, self.output_kind)
        #: reads privileged truth to align; the pipeline then passes ``privileged=``
        self.uses_privileged = self.align != "none"
        #: the alignment every point map of this source is fitted with ("" = none); reported in the records
        self.aligned_to_truth = "" if self.align == "none" else self.align

    def _missing(self, why: str) -> MissingWeightsError:
        where = "hub id" if looks_like_hub_id(self.model_id) and not os.path.isdir(self.model_id) else "local folder"
        return MissingWeightsError(
            f"depth source 'da3': could not load the {where} {self.model_id!r}: {why}. Give model= (or ${MODEL_ENV}) "
            f"a hub id whose files are in the Hugging Face cache ($HF_HOME, default ~/.cache/huggingface; fetch them "
            f"where there is network with `hf download {self.model_id}`) or a local folder holding config.json and "
            f"model.safetensors (DepthAnything3.save_pretrained); the adapter needs {INSTALL}")

    def _folder(self) -> Path:
        if os.path.isdir(self.model_id):
            return Path(self.model_id)
        if not looks_like_hub_id(self.model_id):
            raise self._missing("no such folder")
        from huggingface_hub import snapshot_download

        try:
            return Path(snapshot_download(self.model_id, allow_patterns=["config.json", "model.safetensors"],
                                          local_files_only=self.config.local_files_only))
        except Exception as err:  # huggingface_hub's errors: not cached, not found, no network, bad id
            raise self._missing(f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}") from err

    def preprocess(self, rgb: np.ndarray):
        """The network's input (1, 1, 3, h', w') float32 on the device from an (H, W, 3) uint8 image."""
        import torch
        import torch.nn.functional as F

        h, w = rgb.shape[:2]
        x = torch.from_numpy(np.ascontiguousarray(rgb[..., :3])).permute(2, 0, 1)[None].float() / 255.0
        x = F.interpolate(x, size=process_size(h, w, self.config.process_res), mode="bilinear",
                          align_corners=False, antialias=True)
        mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
        return ((x - mean) / std)[None].to(self.device)

    def raw(self, observation: Observation):
        """DA3's ``Prediction`` (``depth_anything_3/specs.py``) for the view, at the processing resolution."""
        import torch

        from depth_anything_3.utils.io.output_processor import OutputProcessor

        x = self.preprocess(np.asarray(observation.rgb))
        with pool(self.config.threads), torch.inference_mode():
            if self.device.type == "cuda":  # api.py's DepthAnything3.forward
                dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
                with torch.autocast(device_type="cuda", dtype=dtype):
                    out = self.net(x)
            else:
                out = self.net(x)
        return OutputProcessor()(out)

    def predict(self, observation: Observation) -> tuple[np.ndarray, np.ndarray]:
        """The prediction (H, W) float64 at the image's size (:attr:`output_kind`; metres when metric) and the
        intrinsics (3, 3) it is back-projected with (the observation's)."""
        import torch
        import torch.nn.functional as F

        h, w = np.asarray(observation.rgb).shape[:2]
        K = np.asarray(observation.K, dtype=np.float64)
        raw = self.raw(observation)
        if bool(raw.is_metric) != self.model_name.startswith("da3nested"):
            raise RotenvInputError(f"depth source 'da3' ({self.model_id}): the {self.model_name!r} network says "
                             f"is_metric={raw.is_metric!r}, which its preset does not (output {self.output_kind!r})")
        d = np.asarray(raw.depth[0], dtype=np.float32)  # (h', w')
        if self.model_name.startswith("da3metric"):  # apply_metric_scaling with the known focal length
            fx, fy = K[0, 0] * d.shape[1] / w, K[1, 1] * d.shape[0] / h
            d = d * (0.5 * (fx + fy) / METRIC_FOCAL)
        up = F.interpolate(torch.from_numpy(d)[None, None], size=(h, w), mode="bilinear", align_corners=False)
        return up[0, 0].numpy().astype(np.float64), K

    def __call__(self, observation: Observation, rng: np.random.Generator,
                 privileged: Privileged | None = None) -> PointMap:
        pred, K_used = self.predict(observation)
        return point_map_from_prediction(pred, self.output_kind, self.align, observation, privileged, K_used,
                                         f"depth source 'da3' ({self.model_id})")


__all__ = ["DA3Config", "DA3Depth", "DEFAULT_MODEL", "MODEL_ENV", "looks_like_hub_id", "output_kind_of", "process_size"]
