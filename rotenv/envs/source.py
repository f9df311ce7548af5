"""View sources: what the camera of a :class:`~rotenv.envs.rotation_env.RotationEnv` looks at, and how a rotated
view of it comes about.

A source owns a rotation protocol (:mod:`rotenv.protocols`) and the thing it is applied to: a simulated scene
(:class:`rotenv.envs.franka.SimulatedScene`) or a frame folder (:class:`rotenv.envs.frames.RecordedFrames`).
The env's ``reset`` and ``step`` are one fixed sequence over these calls:

* ``reset(rng, options) -> (CameraMotion, info)``: start an episode (build a scene, load a frame) from the
  env's seeded generator and put the camera at the reference view; ``info`` holds the episode's own keys;
* ``apply(action) -> CameraMotion``: move to the view of an action (already checked by
  :meth:`check_action`);
* ``observe(motion) -> SourceView``: the current view's image, depth and masks with its truth and gravity;
* ``step_info(motion)``: the view's own ``info`` keys; ``observed_gravity(view, cue)``: ``obs["gravity"]``;
* ``check_gravity(needs)``: refuse a gravity cue whose need (:data:`rotenv.gravity.base.NEEDS`) it cannot meet.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from rotenv.camera import Intrinsics
from rotenv.config import as_finite_vector
from rotenv.errors import InvalidActionError
from rotenv.camera import AXES
from rotenv.evaluation.evaluator import ObjectLabels
from rotenv.observation import ObjectTruth
from rotenv.protocols.base import CameraMotion, RotationProtocol
from rotenv.sim.render import Frame


@dataclass(frozen=True)
class SourceView:
    """One observed view of a source.

    Attributes:
        frame: RGB (H, W, 3) uint8, depth (H, W) float32 metres, instance ids (H, W) int32.
        valid_px: (H, W) bool pixels that hold image data (a synthesised crop), or None when all do.
        truth: per object, its truth in this view's camera frame; ``()`` where there is none.
        gravity_true_cam: (3,) true gravity in this view's camera frame, or None where it is unknown.
        gravity_measured_cam: (3,) gravity the camera measured (an IMU), or None.
        depth_is_measured: the depth channel is the camera's own measurement (a recording), which point-map
            sources may read; False in simulation, where the rendered depth is privileged truth.
    """

    frame: Frame
    valid_px: np.ndarray | None
    truth: tuple[ObjectTruth, ...]
    gravity_true_cam: np.ndarray | None
    gravity_measured_cam: np.ndarray | None = None
    depth_is_measured: bool = False


class ViewSource(Protocol):
    """The calls :class:`~rotenv.envs.rotation_env.RotationEnv` makes (module docstring)."""

    protocol: RotationProtocol
    #: the most objects an episode can have (info arrays have this many slots)
    n_slots: int
    #: (width, height) of the observation in pixels
    image_size: tuple[int, int]
    #: "camera" (actions are rotations) or "joints" (the arm's joint positions)
    control: str
    #: the timing key of ``reset``'s set-up in ``info["timings_ms"]``
    reset_timing: str

    @property
    def intrinsics(self) -> Intrinsics | None: ...

    @property
    def n_objects(self) -> int: ...

    @property
    def labels(self) -> ObjectLabels: ...

    def reset(self, rng: np.random.Generator, options: dict | None) -> tuple[CameraMotion, dict[str, Any]]: ...

    def check_action(self, action, max_rotation_rad: np.ndarray) -> np.ndarray: ...

    def action_space(self, max_rotation_rad: np.ndarray) -> gym.spaces.Box: ...

    def apply(self, action: np.ndarray) -> CameraMotion: ...

    def observe(self, motion: CameraMotion) -> SourceView: ...

    def step_info(self, motion: CameraMotion) -> dict[str, Any]: ...

    def observed_gravity(self, view: SourceView, cue_cam: np.ndarray) -> np.ndarray: ...

    def check_gravity(self, needs: str, cue: str) -> None: ...

    def close(self) -> None: ...


def check_rotation_action(action, max_rotation_rad: np.ndarray) -> np.ndarray:
    """A camera action (roll, pitch, yaw) in radians as a float64 (3,) array within +-``max_rotation_rad``;
    :class:`InvalidActionError` naming what was given and the bounds otherwise."""
    a = as_finite_vector(action, 3, "action", "(roll, pitch, yaw) in radians")
    lim = np.asarray(max_rotation_rad, dtype=np.float64)
    if np.any(np.abs(a) > lim + 1e-6):
        raise InvalidActionError(
            f"action {np.degrees(a).round(3).tolist()} deg is outside the bounds +-{np.degrees(lim).round(3).tolist()} "
            f"deg for {AXES}; widen max_rotation_deg to allow it")
    return a


def rotation_action_space(max_rotation_rad: np.ndarray) -> gym.spaces.Box:
    """The Box of camera actions: (roll, pitch, yaw) in radians within +-``max_rotation_rad``."""
    lim = np.asarray(max_rotation_rad).astype(np.float32)
    return gym.spaces.Box(-lim, lim, dtype=np.float32)


__all__ = ["SourceView", "ViewSource", "check_rotation_action", "rotation_action_space"]
