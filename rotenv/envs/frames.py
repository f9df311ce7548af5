"""``rotenv/RecordedFrames-v0``: the study's protocol on recorded RGB-D frames (a frame folder, ``docs/frames.md``).

:func:`make_frames_env` builds a :class:`~rotenv.envs.rotation_env.RotationEnv` whose view source is a
:class:`RecordedFrames`: each episode is one frame of the folder, its reference view
(``reset(options={"frame": i})``; without it, a frame drawn with the env's seeded generator); a camera
rotation is synthesised as the study's constant-FOV crop of the frame (``rotation_mode="frames"``,
:mod:`rotenv.protocols.frames`). The consistency metrics (ICP-C, drifts, PenRate, GAR) need only the masks and
the known rotation; accuracy metrics (``tilt_err_deg``) are added where the frame has every object's pose, the
gravity error where it has the camera's pose in a world of known gravity; otherwise NaN.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rotenv.camera import Intrinsics
from rotenv.envs.rotation_env import RotationEnv
from rotenv.envs.settings import split_settings
from rotenv.envs.source import SourceView, check_rotation_action, rotation_action_space
from rotenv.errors import InvalidConfigError
from rotenv.evaluation.evaluator import ObjectLabels
from rotenv.io.frames import FrameData, FrameFolder, read_frame_folder
from rotenv.observation import ObjectTruth
from rotenv.pipeline.pipeline import Pipeline
from rotenv.protocols.base import CameraMotion, RotationProtocol
from rotenv.registry import ROTATION_PROTOCOLS
from rotenv.sim.render import RenderConfig


def frame_truth(fr: FrameData) -> tuple[ObjectTruth, ...]:
    """Per object, its truth in the frame's camera frame; () unless every object has a pose."""
    if not fr.objects or not all(o.has_pose for o in fr.objects):
        return ()
    out = []
    for o in fr.objects:
        mesh = None
        if o.mesh_path is not None:
            import trimesh

            mesh = trimesh.load(o.mesh_path, force="mesh", process=False)
        out.append(ObjectTruth(o.name, o.kind, o.symmetry, mesh, float(o.scale_m or np.nan),
                               np.asarray(o.R_cam_obj), np.asarray(o.t_cam_obj_m)))
    return tuple(out)


class RecordedFrames:
    """The view source of a frame folder: one frame per episode, rotated by a frame protocol (``frames``).

    ``reset`` info: ``settled`` (True), ``settle_time_s`` (0), ``frame_id``, ``frame_index``; step info:
    ``frame_id``, ``frame_index``. ``obs["gravity"]`` is the gravity cue GAR used (0 where none could be had).
    """

    reset_timing = "load"
    control = "camera"

    def __init__(self, folder: FrameFolder, frames_dir: Path, protocol: RotationProtocol) -> None:
        self.folder = folder
        self.frames_dir = frames_dir
        self.protocol = protocol
        self.n_slots = max(1, folder.max_objects)
        t = protocol.intrinsics
        self.image_size = (t.width, t.height)
        self.frame: FrameData | None = None
        self.index = -1

    @property
    def intrinsics(self) -> Intrinsics:
        return self.protocol.intrinsics

    @property
    def n_objects(self) -> int:
        return len(self.frame.objects)

    @property
    def labels(self) -> ObjectLabels:
        objs = self.frame.objects
        return ObjectLabels(tuple(o.name for o in objs), tuple(o.kind for o in objs), tuple(o.symmetry for o in objs))

    def check_gravity(self, needs: str, cue: str) -> None:
        """Every frame must carry what the gravity cue needs: refused here, not in the middle of a sweep."""
        for i, e in enumerate(self.folder.entries):
            if needs == "truth" and self.folder.true_gravity_cam(i) is None:
                raise InvalidConfigError(f"gravity={cue!r} needs the true gravity, but frame {e.frame_id!r} of "
                                         f"{self.frames_dir} has no T_world_cam or the folder no gravity_world; use "
                                         "gravity='plane' (or 'imu' where the frames carry gravity_cam)")
            if needs == "measured" and e.gravity_cam is None:
                raise InvalidConfigError(f"gravity={cue!r} needs each frame's gravity_cam, which frame {e.frame_id!r} "
                                         f"of {self.frames_dir} does not have; use gravity='plane'")

    def validate(self, indices=None) -> None:
        """Read and check the frames ``indices`` (default: all) before the first view, so that a bad frame is one
        error up front, not a failure in the middle of a sweep: every file readable with the documented shapes,
        the depth plausible for a tabletop (the error names the depth unit), and the target crop inside every
        frame's field of view (the error names the widest crop they all allow)."""
        from rotenv.protocols.crop import fov_deg

        idx = range(len(self.folder)) if indices is None else indices
        fits = getattr(self.protocol, "source_intrinsics", None)
        t = self.protocol.intrinsics
        narrow, widest = [], 180.0
        for i in idx:
            fr = self.folder.load(int(i))
            if fits is None:
                continue
            h, w = fr.depth_m.shape
            fs_h, fs_v = fov_deg(w, float(fr.K[0, 0])), fov_deg(h, float(fr.K[1, 1]))
            # the widest hfov of a square-pixel crop of the target's aspect that fits this frame both ways
            widest = min(widest, fs_h, float(np.degrees(2 * np.arctan(t.width / t.height * np.tan(np.radians(fs_v) / 2)))))
            try:
                fits(fr)
            except InvalidConfigError:
                narrow.append(fr.frame_id)
        if narrow:
            raise InvalidConfigError(
                f"the target crop ({fov_deg(t.width, t.fx):.2f} x {fov_deg(t.height, t.fy):.2f} deg at {t.width}x{t.height}) "
                f"does not fit {len(narrow)} frame(s) of {self.frames_dir} ({', '.join(map(repr, narrow[:5]))}"
                f"{', ...' if len(narrow) > 5 else ''}): the widest crop every frame allows is target_hfov_deg < "
                f"{widest:.2f}; e.g. rotation_kwargs={{'target_hfov_deg': {np.floor(widest * 10) / 10 - 0.1:.1f}}}")

    def action_space(self, max_rotation_rad: np.ndarray) -> gym.spaces.Box:
        return rotation_action_space(max_rotation_rad)

    def check_action(self, action, max_rotation_rad: np.ndarray) -> np.ndarray:
        return check_rotation_action(action, max_rotation_rad)

    def reset(self, rng: np.random.Generator, options: dict | None) -> tuple[CameraMotion, dict[str, Any]]:
        k = (options or {}).get("frame")
        if k is None:  # a frame drawn with the seeded generator, as the Franka env draws its scene
            k = int(rng.integers(len(self.folder)))
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < len(self.folder):
            raise InvalidConfigError(f"options['frame'] = {k!r}: expected a frame index in 0..{len(self.folder) - 1} "
                                     f"of {self.frames_dir}")
        self.index = int(k)
        self.frame = fr = self.folder.load(self.index)
        self._g_true_ref = self.folder.true_gravity_cam(self.index)
        self._truth_ref = frame_truth(fr)
        motion = self.protocol.reset(fr)
        return motion, {"settled": True, "settle_time_s": 0.0, "frame_id": fr.frame_id, "frame_index": self.index}

    def apply(self, action: np.ndarray) -> CameraMotion:
        return self.protocol.apply(action)

    def observe(self, motion: CameraMotion) -> SourceView:
        frame, valid_px = self.protocol.observe()
        R = motion.R_cur_ref
        fr = self.frame
        g_true = None if self._g_true_ref is None else R @ self._g_true_ref
        g_meas = None if fr.gravity_cam is None else R @ fr.gravity_cam
        truth = tuple(ObjectTruth(o.name, o.kind, o.symmetry, o.canonical_mesh, o.scale_m, R @ o.R_cam_obj,
                                  R @ o.t_cam_obj) for o in self._truth_ref)
        return SourceView(frame, valid_px, truth, g_true, g_meas, depth_is_measured=True)

    def step_info(self, motion: CameraMotion) -> dict[str, Any]:
        return {"frame_id": self.frame.frame_id, "frame_index": self.index}

    def observed_gravity(self, view: SourceView, cue_cam: np.ndarray) -> np.ndarray:
        return cue_cam if np.isfinite(cue_cam).all() else np.zeros(3)

    def close(self) -> None:
        self.protocol.close()


def best_gravity_cue(folder: FrameFolder) -> str:
    """The best gravity cue every frame of ``folder`` carries: the truth (``gt``: ``T_world_cam`` and
    ``gravity_world``), else a measured gravity (``imu``: ``gravity_cam``), else the table plane (``plane``)."""
    n = len(folder)
    if all(folder.true_gravity_cam(i) is not None for i in range(n)):
        return "gt"
    if all(e.gravity_cam is not None for e in folder.entries):
        return "imu"
    return "plane"


#: the frames env's own keyword arguments (the rest are the settings of every env, rotenv.envs.settings)
FRAMES_KWARGS = ("frames", "rotation_mode", "rotation_kwargs")


def make_frames_env(frames: str | Path | None = None, rotation_mode: str = "frames",
                    rotation_kwargs: dict | None = None, **settings) -> RotationEnv:
    """``rotenv/RecordedFrames-v0``: a :class:`RotationEnv` over the frame folder ``frames``.

    ``rotation_mode``: a registered rotation protocol for recorded frames (``frames``: the constant-FOV crop),
    with ``rotation_kwargs`` its options (``frames``: ``target_hfov_deg`` or ``target``). ``settings``: the
    pipeline and env settings every rotation env takes (:mod:`rotenv.envs.settings`; ``docs/env.md``);
    ``width`` x ``height`` is the target crop's size. Without ``gravity`` (or with ``gravity=None``) GAR uses the
    best cue the folder carries (:func:`best_gravity_cue`: truth, then measured, then plane); the one used is
    ``env.pipeline_config.gravity`` (a sweep records it).
    """
    if frames is None:
        raise InvalidConfigError("rotenv/RecordedFrames-v0 needs frames=DIR, a frame folder (docs/frames.md); make one "
                                 "with `rotenv frames import` or `rotenv frames write-sim`")
    ROTATION_PROTOCOLS.entry(rotation_mode)
    if settings.get("gravity", "") is None:
        settings = {k: v for k, v in settings.items() if k != "gravity"}
    split_settings(settings, FRAMES_KWARGS)  # every setting checked before the folder is read
    folder = read_frame_folder(frames)
    if "gravity" not in settings:  # no real recording has the truth: the best cue this folder carries
        settings = {**settings, "gravity": best_gravity_cue(folder)}
    pipeline_config, env_settings = split_settings(settings, FRAMES_KWARGS)
    render = RenderConfig(width=env_settings.width, height=env_settings.height)
    protocol = ROTATION_PROTOCOLS.make(rotation_mode, context={"render": render, "control": "camera"},
                                       **dict(rotation_kwargs or {}))
    if getattr(protocol, "subject", "scene") != "frame":
        protocol.close()
        raise InvalidConfigError(f"rotation_mode={rotation_mode!r} rotates simulated scenes, not recorded frames; "
                                 "the frames env takes rotation_mode='frames' (or a plugin's frame protocol)")
    source = RecordedFrames(folder, Path(frames), protocol)
    try:
        # how the folder's masks were made (`rotenv frames masks` records it; {} for a source's own masks): the
        # masks change every number, so the records carry it
        return RotationEnv(source, Pipeline(pipeline_config), env_settings, source_settings={
            "source": "frames", "rotation_mode": rotation_mode, "rotation_kwargs": dict(rotation_kwargs or {}),
            "masks": dict(folder.source.get("masks") or {})})
    except BaseException:
        source.close()
        raise


make_frames_env.metadata = RotationEnv.metadata


__all__ = ["FRAMES_KWARGS", "RecordedFrames", "best_gravity_cue", "frame_truth", "make_frames_env"]
