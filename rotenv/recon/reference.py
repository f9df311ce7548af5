"""Ground-truth-based reconstructors that test the harness: ``oracle`` and ``prior_bias``.

Both declare ``uses_privileged = True``: they read the simulator's truth (and ``prior_bias`` the known camera
motion) from :class:`~rotenv.observation.Privileged`, which no real model is given.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rotenv import so3
from rotenv.errors import InvalidConfigError
from rotenv.observation import Observation, Privileged
from rotenv.recon.base import ObjectRecon


@dataclass(frozen=True)
class Oracle:
    """Ground-truth canonical mesh and pose from the simulator: zero drift by construction."""

    name: str = "oracle"
    summary: ClassVar[str] = "harness check: the simulator's mesh and pose (zero drift; reads the truth)"
    uses_privileged: ClassVar[bool] = True

    def reconstruct(self, observation: Observation, i: int, privileged: Privileged) -> ObjectRecon:
        o = privileged.truth[i]
        return ObjectRecon(o.canonical_mesh, o.R_cam_obj.copy(), o.t_cam_obj.copy(), float(o.scale_m))


@dataclass(frozen=True)
class PriorBias:
    """A calibrated failure model: the predicted rotation follows only ``1 - alpha`` of the camera rotation,
    ``R_pred(a) = Exp((1 - alpha) Log R_a) R_gt(0) = Exp(-alpha Log R_a) R_gt(a)``, as if part of the
    prediction were anchored to the image frame. Translation and scale are exact. After compensation its
    rotation error is exactly ``alpha * |theta_a|`` (theta_a = angle of R_a)."""

    alpha: float = 0.5
    name: str = "prior_bias"
    summary: ClassVar[str] = "harness check: follows 1 - alpha of the camera rotation (drift alpha*theta)"
    uses_privileged: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.alpha) and 0.0 <= self.alpha <= 1.0):
            raise InvalidConfigError(f"prior_bias alpha must be in [0, 1], got {self.alpha}")

    def reconstruct(self, observation: Observation, i: int, privileged: Privileged) -> ObjectRecon:
        o = privileged.truth[i]
        bias = so3.exp(-self.alpha * so3.log(privileged.R_cur_ref))
        return ObjectRecon(o.canonical_mesh, bias @ o.R_cam_obj, o.t_cam_obj.copy(), float(o.scale_m))
