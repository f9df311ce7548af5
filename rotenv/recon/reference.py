"""Ground-truth-based reconstructors that test the harness: ``oracle`` and ``prior_bias``."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rotenv.errors import InvalidConfigError
from rotenv.recon.base import ObjectRecon, ReconInput


@dataclass(frozen=True)
class Oracle:
    """Ground-truth canonical mesh and pose from the simulator: zero drift by construction."""

    name: str = "oracle"

    def reconstruct(self, inp: ReconInput, i: int) -> ObjectRecon:
        o = inp.truth[i]
        return ObjectRecon(o.canonical_mesh, o.R_cam_obj.copy(), o.t_cam_obj.copy(), float(o.scale_m))


@dataclass(frozen=True)
class PriorBias:
    """A calibrated failure model: the predicted rotation follows only ``1 - alpha`` of the camera rotation,
    ``R_pred(a) = Exp((1 - alpha) Log R_a) R_gt(0) = Exp(-alpha Log R_a) R_gt(a)``, as if part of the
    prediction were anchored to the image frame. Translation and scale are exact. After compensation its
    rotation error is exactly ``alpha * |theta_a|`` (theta_a = angle of R_a)."""

    alpha: float = 0.5
    name: str = "prior_bias"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.alpha) and 0.0 <= self.alpha <= 1.0):
            raise InvalidConfigError(f"prior_bias alpha must be in [0, 1], got {self.alpha}")

    def reconstruct(self, inp: ReconInput, i: int) -> ObjectRecon:
        o = inp.truth[i]
        bias = Rotation.from_rotvec(-self.alpha * Rotation.from_matrix(inp.R_cur_ref).as_rotvec()).as_matrix()
        return ObjectRecon(o.canonical_mesh, bias @ o.R_cam_obj, o.t_cam_obj.copy(), float(o.scale_m))
