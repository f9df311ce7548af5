"""``gravity="gt"`` and ``gravity="imu"``: gravity that the view carries (the truth, or a measurement)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from rotenv.errors import RotenvInputError
from rotenv.observation import Observation, Privileged


@dataclass(frozen=True)
class TrueGravity:
    """The true gravity of the view (``privileged.gravity_cam``): in simulation ``g_a = R_a g_0``."""

    name: str = "gt"
    summary: ClassVar[str] = "the true gravity of the view (simulator; or camera pose + world gravity of a frame folder)"
    uses_privileged: ClassVar[bool] = True
    needs: ClassVar[str] = "truth"

    def __call__(self, observation: Observation, privileged: Privileged) -> np.ndarray:
        g = None if privileged is None else privileged.gravity_cam
        if g is None or not np.isfinite(g).all():
            raise RotenvInputError("gravity='gt': this view has no true gravity")
        return np.asarray(g, dtype=np.float64)


@dataclass(frozen=True)
class MeasuredGravity:
    """The gravity the camera measured itself (``observation.measured_gravity_cam``, e.g. a recording's IMU)."""

    name: str = "imu"
    summary: ClassVar[str] = "the gravity the camera measured itself (a recording's IMU, gravity_cam)"
    needs: ClassVar[str] = "measured"

    def __call__(self, observation: Observation, privileged: Privileged | None = None) -> np.ndarray:
        if observation.measured_gravity_cam is None:
            raise RotenvInputError("gravity='imu': this view has no measured gravity")
        return np.asarray(observation.measured_gravity_cam, dtype=np.float64)


__all__ = ["MeasuredGravity", "TrueGravity"]
