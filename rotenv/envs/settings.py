"""The settings every rotation env has, defined once: the pipeline (:class:`~rotenv.pipeline.pipeline.PipelineConfig`)
and the env's own (:class:`EnvSettings`).

The env factories take them as flat keyword arguments next to their view source's own (the scene, the frame
folder, the rotation protocol); :func:`split_settings` sorts and checks them (types, names, values), so a
setting means the same on every env and a bad one is one line naming it.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from rotenv.camera import AXES
from rotenv.config import config_from_kwargs
from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.evaluation.pair import GAR_METRICS, PER_OBJECT_METRICS
from rotenv.pipeline.pipeline import PipelineConfig

#: reward names: the mean over valid objects of one per-object info term (0 when no object is valid)
REWARDS = PER_OBJECT_METRICS + GAR_METRICS
RENDER_MODES = ("rgb_array",)
#: what ``render()`` shows: the wrist view with the 2D overlay, the third-person picture, or both side by side
RENDER_VIEWS = ("wrist", "third_person", "both")


@dataclass(frozen=True)
class EnvSettings:
    """What an env does with the pipeline's output.

    Attributes:
        width, height: the observation's image size in pixels (16..4096; 640x480 is the D435 colour mode).
        max_rotation_deg: action bounds for (roll, pitch, yaw), each in (0, 90].
        reward: the per-object ``info`` term whose mean over valid objects is the reward (:data:`REWARDS`).
        min_visible_pixels: visibility filter: fewer mask pixels in either view of a pair make the object invalid.
        record_timings: add wall-clock ``timings_ms`` to ``info`` (always in ``env.last_timings_ms``).
        mde_metrics: compute the MDE-side metrics; None: on exactly when the depth source is not the truth.
        render_mode: None, or ``"rgb_array"`` (``render()`` draws the layouts over the view).
        render_view: what ``render()`` returns (:data:`RENDER_VIEWS`): ``wrist`` the view with the layouts
            drawn over it, ``third_person`` an outside MuJoCo camera with the reconstructed meshes as ghosts
            (simulated scenes), ``both`` the two side by side (twice the width).
        scene_dir: None, or a folder: every ``reset`` and ``step`` writes the view's GLB scene there
            (``episode<k>_view<n>.glb``, :mod:`rotenv.viz.glb`; n = 0 is the reference view).
    """

    width: int = 640
    height: int = 480
    max_rotation_deg: tuple[float, float, float] = (30.0, 20.0, 20.0)
    reward: str = "icp_c_deg"
    min_visible_pixels: int = 150
    record_timings: bool = False
    mde_metrics: bool | None = None
    render_mode: str | None = None
    render_view: str = "wrist"
    scene_dir: str | None = None

    def __post_init__(self) -> None:
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise InvalidConfigError(f"image size {self.width}x{self.height} outside 16..4096 pixels")
        max_rot = np.asarray(self.max_rotation_deg, dtype=np.float64)
        if max_rot.shape != (3,) or not np.all((max_rot > 0) & (max_rot <= 90)):
            raise InvalidConfigError(f"max_rotation_deg must be 3 values in (0, 90] for {AXES}, got "
                                     f"{self.max_rotation_deg}")
        object.__setattr__(self, "max_rotation_deg", tuple(float(x) for x in max_rot))
        if self.reward not in REWARDS:
            raise UnknownNameError("reward", self.reward, REWARDS)
        if self.render_mode not in (None,) + RENDER_MODES:
            raise UnknownNameError("render_mode", str(self.render_mode), RENDER_MODES)
        if self.render_view not in RENDER_VIEWS:
            raise UnknownNameError("render_view", str(self.render_view), RENDER_VIEWS)
        if self.scene_dir is not None:
            from pathlib import Path

            if Path(self.scene_dir).exists() and not Path(self.scene_dir).is_dir():
                raise InvalidConfigError(f"scene_dir={self.scene_dir!r} is a file; expected a folder (made if missing) "
                                         "for the views' GLB scenes")
        if self.min_visible_pixels < 1:
            raise InvalidConfigError(f"min_visible_pixels must be >= 1, got {self.min_visible_pixels}")

    @property
    def max_rotation_rad(self) -> np.ndarray:
        return np.radians(np.asarray(self.max_rotation_deg, dtype=np.float64))


_KWARGS_FIELDS = ("depth_kwargs", "reconstructor_kwargs", "pose_stage_kwargs", "gar_kwargs", "gravity_kwargs")
#: the pipeline settings an env takes (PipelineConfig's sample sizes are not env settings)
PIPELINE_SETTINGS = tuple(f.name for f in dataclasses.fields(PipelineConfig)
                          if f.name not in ("n_canonical_points", "n_observed_points"))
ENV_SETTINGS = tuple(f.name for f in dataclasses.fields(EnvSettings))
SETTINGS = PIPELINE_SETTINGS + ENV_SETTINGS


def split_settings(settings: Mapping, source_kwargs: tuple[str, ...] = ()) -> tuple[PipelineConfig, EnvSettings]:
    """``(PipelineConfig, EnvSettings)`` from an env's flat settings, each checked; an unknown name lists
    every setting (with ``source_kwargs``, the env factory's own). ``None`` for a ``*_kwargs`` means ``{}``."""
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise InvalidConfigError(f"unknown env setting(s) {', '.join(map(repr, unknown))}; allowed: "
                                 f"{', '.join(sorted(set(SETTINGS) | set(source_kwargs)))}")
    pipe = {k: v for k, v in settings.items() if k in PIPELINE_SETTINGS}
    for k in _KWARGS_FIELDS:
        if k in pipe and pipe[k] is None:
            pipe[k] = {}
    pipeline = config_from_kwargs(PipelineConfig, pipe, "env settings")
    pipeline = dataclasses.replace(pipeline, **{k: dict(getattr(pipeline, k)) for k in _KWARGS_FIELDS})
    env = config_from_kwargs(EnvSettings, {k: v for k, v in settings.items() if k in ENV_SETTINGS}, "env settings")
    if env.reward.startswith("gar_") and not pipeline.gar:
        raise InvalidConfigError(f"reward={env.reward!r} is a GAR metric, but gar=False computes none (the reward "
                                 f"would always be 0); turn GAR on or use reward={env.reward[4:]!r}")
    return pipeline, env


__all__ = ["ENV_SETTINGS", "EnvSettings", "PIPELINE_SETTINGS", "RENDER_VIEWS", "REWARDS", "SETTINGS", "split_settings"]
