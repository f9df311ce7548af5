"""``reconstructor="learned"``: rotenv's single-view reconstructor (the network, what it sees and predicts,
its training losses: :mod:`rotenv.learned.recon_net`)."""
from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from rotenv.threads import pool
from rotenv.errors import InvalidConfigError
from rotenv.learned.recon_net import (build_net, import_torch, net_inputs, rot6d_to_matrix_np, scaled_template,
                                      subsample_indices, template_mesh)
from rotenv.observation import Observation
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed


class LearnedReconstructor:
    """The learned single-view reconstructor (module docstring). ``weights``: a shipped name (``"upright"``,
    ``"augmented"``), a model folder or a ``.safetensors`` file; ``min_points``: fewer valid mask points fail
    the object; ``threads``: threads of the forward pass (:func:`rotenv.threads.pool`; None: this process's
    share of the cores)."""

    name = "learned"
    summary = 'PointNet over the masked points + RGB: label, 6D rotation, offset, extents; template mesh (trained on upright views)'

    def __init__(self, weights: str | Path = "upright", min_points: int = 50, threads: int | None = None) -> None:
        from rotenv.learned.weights import WeightsError, load_weights

        if isinstance(min_points, bool) or not isinstance(min_points, int) or min_points < 1:
            raise InvalidConfigError(f"learned min_points must be a positive integer, got {min_points!r}")
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise InvalidConfigError(f"learned threads must be a positive integer or None, got {threads!r}")
        import_torch()  # a missing torch is one clear error before the weights load
        #: threads of the forward pass (:func:`rotenv.threads.pool`; None: this process's share of the cores)
        self.threads = threads
        state, arch, path = load_weights("recon", weights)
        try:
            self.net = build_net(**arch)
            self.net.load_state_dict(state)
        except (TypeError, RuntimeError, KeyError) as err:
            raise WeightsError(f"{path}: its tensors or architecture do not fit the recon network ({err})") from err
        self.net.eval()
        self.arch = self.net.arch
        self.labels: list[str] = list(self.arch["labels"])
        self.weights_path = path
        self.min_points = min_points
        self._lock = threading.Lock()
        for label in self.labels:  # fail now, not mid-episode, when the object set lacks a label
            template_mesh(label, self.arch["scene"])

    def _inputs(self, observation: Observation, i: int) -> tuple[np.ndarray, np.ndarray]:
        pm = observation.point_map
        if pm is None:
            raise ReconstructionFailed("the observation has no point map (the point-map source runs first)")
        pts = observation.object_points(i)
        if len(pts) < self.min_points:
            raise ReconstructionFailed(f"{len(pts)} valid points in the mask (< {self.min_points})")
        if observation.rgb.shape[:2] != pm.valid.shape or observation.instance.shape != pm.valid.shape:
            raise ReconstructionFailed(f"RGB {observation.rgb.shape[:2]}, instance {observation.instance.shape} and "
                                       f"point map {pm.valid.shape} sizes differ; the learned reconstructor needs "
                                       "them aligned")
        mask = (observation.instance == i + 1) & pm.valid  # row-major, the order of object_points
        rgb = observation.rgb[mask]
        take = subsample_indices(len(pts), self.arch["n_points"], seed=i)
        return pts[take], rgb[take]

    def predict(self, points_cam: np.ndarray, rgb: np.ndarray) -> dict[str, np.ndarray]:
        """Raw predictions for (B, P, 3) camera-frame points (m) and (B, P, 3) uint8 colours: ``label`` (B,),
        ``prob`` (B, L), ``R`` (B, 3, 3) camera <- canonical, ``t_m`` (B, 3), ``extent_m`` (B, 3)."""
        torch = import_torch()
        feats, view, c = net_inputs(points_cam, rgb, self.arch["norm_m"])
        with self._lock, pool(self.threads), torch.no_grad():
            out = self.net(torch.from_numpy(feats), torch.from_numpy(view))
        prob = torch.softmax(out["logits"], dim=1).numpy().astype(np.float64)
        return {"label": prob.argmax(axis=1), "prob": prob, "R": rot6d_to_matrix_np(out["rot6d"].numpy()),
                "t_m": c + out["offset_m"].numpy().astype(np.float64),
                "extent_m": np.exp(out["log_extent_m"].numpy().astype(np.float64))}

    def _recon(self, p: dict[str, np.ndarray], k: int) -> ObjectRecon:
        ext = p["extent_m"][k]
        s = float(ext.max())
        mesh = scaled_template(self.labels[int(p["label"][k])], ext / s, self.arch["scene"])
        return ObjectRecon(mesh, p["R"][k], p["t_m"][k], s).check()

    def reconstruct_view(self, observation: Observation,
                         indices: Sequence[int]) -> Mapping[int, ObjectRecon | Exception]:
        """All ``indices`` of one view in one forward; an object that fails maps to its exception."""
        out: dict[int, ObjectRecon | Exception] = {}
        good, P, C = [], [], []
        for i in indices:
            try:
                pts, rgb = self._inputs(observation, int(i))
            except ReconstructionFailed as err:
                out[int(i)] = err
                continue
            good.append(int(i))
            P.append(pts)
            C.append(rgb)
        if good:
            p = self.predict(np.stack(P), np.stack(C))
            for k, i in enumerate(good):
                try:
                    out[i] = self._recon(p, k)
                except ReconstructionFailed as err:
                    out[i] = err
        return out

    def reconstruct(self, observation: Observation, i: int) -> ObjectRecon:
        res = self.reconstruct_view(observation, [i])[i]
        if isinstance(res, Exception):
            raise res
        return res


__all__ = ["LearnedReconstructor"]
