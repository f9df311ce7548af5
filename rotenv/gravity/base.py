"""The gravity-cue protocol and the cue's error against the truth."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from rotenv import so3
from rotenv.observation import Observation, Privileged

#: what a cue may need from a view source
NEEDS = ("truth", "measured", "point_map")


@dataclass(frozen=True)
class GravityEstimate:
    """What a cue may return instead of a bare (3,) vector: ``gravity_cam`` (3,) unit, the camera frame;
    ``note``: what the cue did (e.g. "fell back to the reference view's estimate: ..."), "" when nothing
    to say; ``details``: numbers of the estimate for ``info`` and the records (scalar values)."""

    gravity_cam: np.ndarray
    note: str = ""
    details: dict = field(default_factory=dict)


class GravityCue(Protocol):
    """``cue(observation, privileged) -> (3,)`` unit gravity in the view's camera frame (or a
    :class:`GravityEstimate`)."""

    name: str
    needs: ClassVar[str]

    def __call__(self, observation: Observation, privileged: Privileged) -> np.ndarray:
        ...


def gravity_error_deg(g_used: np.ndarray | None, g_true: np.ndarray | None) -> float:
    """Angle (deg) between the gravity cue GAR used and the true gravity; NaN when either is unknown."""
    if g_used is None or g_true is None or not (np.isfinite(g_used).all() and np.isfinite(g_true).all()):
        return float("nan")
    return float(so3.vector_angle_deg(g_used, g_true))


__all__ = ["GravityCue", "GravityEstimate", "NEEDS", "gravity_error_deg"]
