"""``depth="learned"``: rotenv's monocular depth network as a point-map source (the network, its input and
output conventions: :mod:`rotenv.learned.depth_net`)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from rotenv.threads import pool
from rotenv.errors import RotenvInputError, UsageError
from rotenv.learned.depth_net import FAMILY, DepthUNet, build_model, rgb_to_tensor
from rotenv.observation import Observation, PointMap


class LearnedDepth:
    """Point-map source: metric depth from the observation's RGB and K with a trained :class:`DepthUNet`.

    ``weights``: a shipped name (``"upright"``), a model folder or a ``.safetensors`` file
    (:func:`rotenv.learned.weights.load_weights`), loaded and verified once here. ``threads``: threads of the forward
    pass (:func:`rotenv.threads.pool`; None: this process's share of the cores). Reads ``observation.rgb`` (H, W, 3) uint8 and
    ``observation.K`` (3, 3) only; returns a metric :class:`PointMap` at (H, W), ``K_used = observation.K``.
    """

    name = "learned"
    summary = 'monocular metric depth from the RGB and K (small U-Net trained on upright views)'

    def __init__(self, weights: str | Path = "upright", threads: int | None = None) -> None:
        from rotenv.learned.weights import WeightsError, load_weights

        if threads is not None and not (isinstance(threads, int) and threads >= 1):
            raise RotenvInputError(f"threads must be a positive integer or None, got {threads!r}")
        #: threads of the forward pass (:func:`rotenv.threads.pool`; None: this process's share of the cores)
        self.threads = threads
        state, arch, path = load_weights(FAMILY, weights)
        self.model = build_model(arch)
        try:
            self.model.load_state_dict(state)
        except RuntimeError as err:
            raise WeightsError(f"{path}: its tensors do not fit the architecture {arch} ({err})") from err
        self.model.eval()
        self.weights_path: Path | None = path
        self.arch = arch

    @classmethod
    def from_model(cls, model: DepthUNet, threads: int | None = None) -> "LearnedDepth":
        """A source around an in-memory model (training's validation), without a weights file."""
        self = cls.__new__(cls)
        self.model, self.arch, self.weights_path, self.threads = model.eval(), dict(model.arch), None, threads
        return self

    def predict_depth(self, rgb: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Metric planar depth (H, W) float32 metres for ``rgb`` (H, W, 3) uint8 with intrinsics ``K`` (3, 3)."""
        if self.model is None:
            raise UsageError("this LearnedDepth was closed; build a new one")
        rgb = np.asarray(rgb)
        K = np.asarray(K, dtype=np.float64)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise RotenvInputError(f"learned depth needs an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
        if K.shape != (3, 3) or not (np.isfinite(K[0, 0]) and K[0, 0] > 0):
            raise RotenvInputError(f"learned depth needs (3, 3) intrinsics with fx > 0, got {K.tolist()}")
        h, w = rgb.shape[:2]
        nw, nh = self.arch["net_width"], self.arch["net_height"]
        small = rgb if (w, h) == (nw, nh) else cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA)
        with pool(self.threads), torch.inference_mode():
            log_d = self.model(rgb_to_tensor(small))[0, 0]
            d_net = torch.exp(log_d).numpy().astype(np.float32)
        d = d_net if (w, h) == (nw, nh) else cv2.resize(d_net, (w, h), interpolation=cv2.INTER_LINEAR)
        scale = K[0, 0] * (nw / w) / self.arch["fx_train_px"]  # canonical focal -> this camera's focal
        return (d * np.float32(scale)).astype(np.float32, copy=False)

    def __call__(self, observation: Observation, rng: np.random.Generator) -> PointMap:
        """The view's metric point map (camera frame, metres); ``rng`` is unused (the net is deterministic)."""
        return PointMap.from_depth(self.predict_depth(observation.rgb, observation.K), observation.K)

    def close(self) -> None:
        """Release the model (the env's ``close()`` calls it)."""
        self.model = None


__all__ = ["LearnedDepth"]
