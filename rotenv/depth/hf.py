"""``depth="hf"``: any Hugging Face transformers depth model (``AutoModelForDepthEstimation``).

Depth Anything (v1, v2, metric and relative), DPT / MiDaS, ZoeDepth, DepthPro, GLPN and Prompt Depth Anything
load through one path: ``AutoModelForDepthEstimation.from_pretrained(model)`` and
``AutoImageProcessor.from_pretrained(model)``, ``model`` a hub id (in the local Hugging Face cache, ``HF_HOME``)
or a local folder written by ``save_pretrained``. Per view: the processor prepares ``observation.rgb``, the model
predicts, and the processor's ``post_process_depth_estimation`` resizes the prediction to the image
(``target_sizes``; ZoeDepth also gets ``source_sizes`` to remove its padding).

What the prediction means (``output="auto"``, from the model's config, transformers 5.x):

* ``depth_anything`` / ``prompt_depth_anything`` with ``depth_estimation_type="metric"``: metric depth
  (``sigmoid * max_depth``, metres); ``"relative"``: relative disparity -- except Prompt Depth Anything given
  a prompt, whose output is rescaled to the prompt's depth range (metres);
* ``dpt``: relative disparity (MiDaS-style inverse depth, e.g. ``Intel/dpt-large``);
* ``zoedepth``, ``depth_pro``, ``glpn``: metric depth. DepthPro predicts a canonical inverse depth that its
  post-processing turns into metres with a field of view; with ``known_focal=True`` (default) the observation's
  ``fx`` gives that field of view instead of the model's own estimate.

Other model types need ``output=`` (:data:`rotenv.depth.adapter.OUTPUT_KINDS`). Relative predictions are
aligned per frame to the true depth by least squares (``align``, :mod:`rotenv.depth.align`); that reads
privileged truth, so the source then declares ``uses_privileged`` and its point maps say ``aligned_to_truth``.
The points are back-projected with ``observation.K`` (``K_used``), or with DepthPro's own focal length when
``known_focal=False``.

Prompt Depth Anything's prompt (``prompt``): ``"observation"`` is the depth channel a real RGB-D camera
measured (``observation.depth_m``); ``"sensor"`` is the D435-like noise model (:mod:`rotenv.depth.sensor`)
applied to the view's true depth (so it reads privileged truth, as ``depth="sensor"`` does); ``"auto"`` takes the
first of those that exists. Holes in the prompt are filled with the nearest valid reading.
"""
from __future__ import annotations

import inspect
import math
import os
from dataclasses import dataclass

import numpy as np

from rotenv.threads import pool
from rotenv.config import options_config
from rotenv.errors import InvalidConfigError, RotenvInputError
from rotenv.depth.adapter import OUTPUT_KINDS, point_map_from_prediction, resolve_align, torch_device
from rotenv.depth.base import true_depth
from rotenv.errors import MissingWeightsError
from rotenv.observation import Observation, PointMap, Privileged

#: environment variable naming the default model (a hub id or a local folder)
MODEL_ENV = "ROTENV_HF_DEPTH_MODEL"
#: the model used when neither ``model=`` nor the environment variable names one (metric, indoor)
DEFAULT_MODEL = "depth-anything/Depth-Anything-V2-Metric-Indoor-Small-hf"
INSTALL = "pip install 'rotenv[hf]'"
PROMPTS = ("auto", "observation", "sensor", "none")


@dataclass(frozen=True)
class HFDepthConfig:
    """Options of ``depth="hf"``.

    Attributes:
        model: hub id or local ``save_pretrained`` folder; "" = ``$ROTENV_HF_DEPTH_MODEL``, else
            :data:`DEFAULT_MODEL`.
        device: torch device (``"cpu"``, ``"cuda"``, ``"cuda:1"``).
        align: ``"auto"`` or one of :data:`rotenv.depth.align.ALIGN_MODES`.
        output: ``"auto"`` (from the config) or one of :data:`rotenv.depth.adapter.OUTPUT_KINDS`.
        prompt: Prompt Depth Anything's prompt depth, one of :data:`PROMPTS` (other models: ``"auto"`` or ``"none"``).
        known_focal: DepthPro: convert its inverse depth with the observation's focal length (else its own FOV).
        local_files_only: never reach the network (transformers' ``local_files_only``).
        threads: threads of the forward pass (:func:`rotenv.threads.pool`), or None for this process's share of the cores.
    """

    model: str = ""
    device: str = "cpu"
    align: str = "auto"
    output: str = "auto"
    prompt: str = "auto"
    known_focal: bool = True
    local_files_only: bool = False
    threads: int | None = None

    def __post_init__(self) -> None:
        resolve_align(self.align, "metric_depth")  # validates the name
        if self.output not in OUTPUT_KINDS + ("auto",):
            raise InvalidConfigError(f"output={self.output!r}: expected 'auto' or one of {', '.join(OUTPUT_KINDS)}")
        if self.prompt not in PROMPTS:
            raise InvalidConfigError(f"prompt={self.prompt!r}: expected one of {', '.join(PROMPTS)}")
        if self.threads is not None and self.threads < 1:
            raise InvalidConfigError(f"threads must be >= 1 or None, got {self.threads}")


def output_kind_of(config, prompted: bool) -> str:
    """What a transformers depth model's ``predicted_depth`` is, from its config (module docstring)."""
    mt = getattr(config, "model_type", "")
    if mt in ("depth_anything", "prompt_depth_anything"):
        if getattr(config, "depth_estimation_type", "relative") == "metric" or (mt == "prompt_depth_anything" and prompted):
            return "metric_depth"
        return "relative_disparity"
    if mt == "dpt":
        return "relative_disparity"
    if mt in ("zoedepth", "depth_pro", "glpn"):
        return "metric_depth"
    raise InvalidConfigError(f"depth source 'hf': cannot tell what a {mt!r} model predicts; pass output= one of "
                             f"{', '.join(OUTPUT_KINDS)}")


def fill_holes(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) depth with every pixel <= 0 or not finite set to its nearest valid pixel's value."""
    from scipy import ndimage

    bad = ~(np.isfinite(depth_m) & (depth_m > 0))
    if not bad.any():
        return depth_m
    if bad.all():
        raise RotenvInputError("the prompt depth has no valid pixel")
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return depth_m[tuple(idx)]


class HFDepth:
    """Point-map source: a transformers ``AutoModelForDepthEstimation`` (Depth Anything, DPT, ZoeDepth,
    DepthPro, Prompt Depth Anything), aligned per frame when relative."""

    name = "hf"
    summary = 'a transformers depth model (Depth Anything, DPT, ZoeDepth, DepthPro, Prompt Depth Anything); relative ones aligned per frame to the true depth'
    requires = ('transformers',)
    install = "pip install 'rotenv[hf]'"
    options = HFDepthConfig

    def __init__(self, config: HFDepthConfig | None = None, /, **options) -> None:
        from transformers import AutoImageProcessor, AutoModelForDepthEstimation

        self.config = cfg = options_config(HFDepthConfig, config, options, "depth source 'hf' options")
        self.model_id = cfg.model or os.environ.get(MODEL_ENV, "") or DEFAULT_MODEL
        self.device = torch_device(cfg.device, "depth source 'hf'")
        try:
            self.model = AutoModelForDepthEstimation.from_pretrained(self.model_id, local_files_only=cfg.local_files_only)
            self.processor = AutoImageProcessor.from_pretrained(self.model_id, local_files_only=cfg.local_files_only)
        except (OSError, ValueError) as err:
            where = "local folder" if os.path.isdir(self.model_id) else "hub id"
            raise MissingWeightsError(
                f"depth source 'hf': could not load the {where} {self.model_id!r} ({type(err).__name__}: "
                f"{str(err).splitlines()[0] if str(err) else ''}). Give model= (or ${MODEL_ENV}) a hub id whose files "
                f"are in the Hugging Face cache ($HF_HOME, default ~/.cache/huggingface; fetch them where there is "
                f"network with `hf download {self.model_id}`) or a local folder holding config.json, the weights "
                f"and preprocessor_config.json (save_pretrained); the adapter needs {INSTALL}") from err
        self.model.to(self.device).eval()
        mt = self.model.config.model_type
        self.is_prompted = mt == "prompt_depth_anything" and cfg.prompt != "none"
        if mt != "prompt_depth_anything" and cfg.prompt not in ("auto", "none"):
            raise InvalidConfigError(f"depth source 'hf': prompt={cfg.prompt!r} is for Prompt Depth Anything; "
                                     f"{self.model_id!r} is a {mt!r} model (use prompt='auto')")
        self.output_kind = cfg.output if cfg.output != "auto" else output_kind_of(self.model.config, self.is_prompted)
        self.align = resolve_align(cfg.align, self.output_kind)
        self.prompt_reads_truth = self.is_prompted and cfg.prompt in ("auto", "sensor")
        #: reads privileged truth: to align, or for a simulated prompt; the pipeline then passes ``privileged=``
        self.uses_privileged = self.align != "none" or self.prompt_reads_truth
        #: the alignment every point map of this source is fitted with ("" = none); reported in the records
        self.aligned_to_truth = "" if self.align == "none" else self.align
        post = self.processor.post_process_depth_estimation
        self._post_kwargs = set(inspect.signature(post).parameters)

    def _prompt(self, observation: Observation, rng: np.random.Generator, privileged: Privileged | None) -> np.ndarray:
        cfg = self.config
        if cfg.prompt in ("auto", "observation") and observation.depth_m is not None:
            return fill_holes(np.asarray(observation.depth_m, dtype=np.float32))
        if cfg.prompt == "observation":
            raise RotenvInputError("depth source 'hf': prompt='observation', but this view has no measured depth channel "
                             "(observation.depth_m is None); use prompt='sensor' in simulation")
        from rotenv.depth.sensor import SensorNoiseConfig, d435_sensor_depth

        return fill_holes(d435_sensor_depth(true_depth(privileged, "the simulated prompt", "aligns its prediction to", "use align='none'"), rng, SensorNoiseConfig()))

    def predict(self, observation: Observation, rng: np.random.Generator | None = None,
                privileged: Privileged | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The model's prediction (H, W) float64 at the image's size (:attr:`output_kind`) and the intrinsics
        (3, 3) that go with it."""
        import torch

        rgb = np.asarray(observation.rgb)
        h, w = rgb.shape[:2]
        extra = {}
        if self.is_prompted:
            extra = dict(prompt_depth=self._prompt(observation, rng or np.random.default_rng(0), privileged),
                         prompt_scale_to_meter=1.0)
        inputs = self.processor(images=rgb, return_tensors="pt", **extra).to(self.device)
        with pool(self.config.threads), torch.inference_mode():
            out = self.model(**inputs)
        K = np.asarray(observation.K, dtype=np.float64)
        fov = getattr(out, "field_of_view", None)
        if fov is not None and self.config.known_focal:  # DepthPro: our focal length, not its estimate
            out.field_of_view = torch.full_like(fov, math.degrees(2.0 * math.atan(0.5 * w / K[0, 0])))
        kw = {"target_sizes": [(h, w)]}
        if "source_sizes" in self._post_kwargs:
            kw["source_sizes"] = [(h, w)]
        res = self.processor.post_process_depth_estimation(out, **kw)[0]
        pred = res["predicted_depth"].detach().float().cpu().numpy().reshape(h, w).astype(np.float64)
        f = res.get("focal_length") if isinstance(res, dict) else None
        if f is not None and not self.config.known_focal:
            f = float(f)
            K = np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])
        return pred, K

    def __call__(self, observation: Observation, rng: np.random.Generator,
                 privileged: Privileged | None = None) -> PointMap:
        pred, K_used = self.predict(observation, rng, privileged)
        return point_map_from_prediction(pred, self.output_kind, self.align, observation, privileged, K_used,
                                         f"depth source 'hf' ({self.model_id})")


__all__ = ["DEFAULT_MODEL", "HFDepth", "HFDepthConfig", "MODEL_ENV", "output_kind_of"]
