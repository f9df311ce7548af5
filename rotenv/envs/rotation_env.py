""":class:`RotationEnv`: the one Gymnasium env of rotenv (contract in ``docs/env.md``).

It composes a view source (:mod:`rotenv.envs.source`: a simulated scene or a frame folder, each with its
rotation protocol), the reconstruction pipeline (:mod:`rotenv.pipeline`) and a
:class:`~rotenv.evaluation.evaluator.ViewPairEvaluator`, and computes nothing itself: ``reset`` and ``step``
are one fixed sequence whatever the source. The public envs are factories of it with Gymnasium ids:
``rotenv/FrankaWristRotation-v0`` (:func:`rotenv.envs.franka.make_franka_env`) and ``rotenv/RecordedFrames-v0``
(:func:`rotenv.envs.frames.make_frames_env`).
"""
from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

from rotenv import threads
from rotenv.envs.overlay import overlay_frame
from rotenv.envs.settings import EnvSettings
from rotenv.envs.source import SourceView, ViewSource
from rotenv.errors import ResetNeeded, UsageError
from rotenv.evaluation.evaluator import ViewPairEvaluator, reward_from_info
from rotenv.evaluation.visibility import VisibilityConfig, mask_visibility
from rotenv.gravity.base import gravity_error_deg
from rotenv.observation import ObjectTruth, Observation, Privileged
from rotenv.pipeline.pipeline import Pipeline, PipelineConfig
from rotenv.pipeline.results import ViewResult
from rotenv.protocols.base import CameraMotion


def view_rng(noise_seed: int, action: np.ndarray) -> np.random.Generator:
    """The view's generator (sensor noise): a function of the episode's seed and the action's bits, so a
    resumed or parallel sweep draws the same noise; -0.0 and +0.0 give the same view."""
    bits = np.frombuffer((np.asarray(action, dtype=np.float64) + 0.0).tobytes(), dtype=np.uint32)
    return np.random.default_rng([int(noise_seed), *bits.tolist()])


class RotationEnv(gym.Env):
    """Rotate the camera of a view source; get layout drift, penetration and GAR-refined poses per step.

    ``source``: a :class:`~rotenv.envs.source.ViewSource`; ``pipeline``: what runs on each view;
    ``settings``: :class:`~rotenv.envs.settings.EnvSettings`; ``source_settings``: what the factory built the
    source from (kept for records). Build it with a factory (module docstring).
    Action: with ``source.control == "camera"`` the absolute camera rotation (roll, pitch, yaw) in radians
    relative to the episode's reference view, within ``max_rotation_deg``; with ``"joints"`` the 7 arm joint
    positions. See :mod:`rotenv.camera` for the conventions.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, source: ViewSource, pipeline: Pipeline, settings: EnvSettings,
                 source_settings: dict | None = None) -> None:
        self.source = source
        #: the view source's settings as its factory resolved them (rotation protocol, its options, ...)
        self.source_settings = dict(source_settings or {})
        self.pipeline = pipeline
        self.settings = settings
        source.check_gravity(pipeline.gravity.needs, pipeline.config.gravity)
        self.visibility = VisibilityConfig(min_pixels=settings.min_visible_pixels)
        self.reward_name = settings.reward
        # MDE-side metrics (SC-nIoD, AbsRel, normal error, propagation channels) need a point map that is not
        # the truth to say anything (with the truth they are ~0 by construction): by default they run only then
        is_truth = bool(getattr(pipeline.depth_source, "is_ground_truth", False))
        self.mde_metrics = (not is_truth) if settings.mde_metrics is None else settings.mde_metrics
        # a relative-depth source fitted to the true depth per frame says so in every info (and record)
        self.depth_aligned_to_truth = str(getattr(pipeline.depth_source, "aligned_to_truth", "") or "")
        # Wall-clock timings differ run to run; in info they would break seeded determinism (and Gymnasium's
        # check_env), so they go into info["timings_ms"] only on request; always in ``self.last_timings_ms``.
        self.record_timings = settings.record_timings
        self.last_timings_ms: dict = {}
        self.render_mode = settings.render_mode
        self.max_rotation_rad = settings.max_rotation_rad
        self.n_slots = source.n_slots
        self.evaluator = ViewPairEvaluator(self.n_slots, self.mde_metrics, self.depth_aligned_to_truth)
        self.action_space = source.action_space(self.max_rotation_rad)
        w, h = source.image_size
        self.observation_space = gym.spaces.Dict({
            "rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, 100.0, (h, w), np.float32),
            "segmentation": gym.spaces.Box(0, self.n_slots, (h, w), np.int32),
            "intrinsics": gym.spaces.Box(0.0, 1e5, (3, 3), np.float32),
            "gravity": gym.spaces.Box(-1.0, 1.0, (3,), np.float32),
        })
        self._view: SourceView | None = None
        self._last_rgb: np.ndarray | None = None
        self._last_pair: dict | None = None
        self.last_view: ViewResult | None = None
        self._episode_count, self._view_count = -1, 0  # the GLB names of scene_dir

    # -- what the episode is made of
    @property
    def protocol(self):
        """The view source's rotation protocol (:mod:`rotenv.protocols`)."""
        return self.source.protocol

    @property
    def intrinsics(self):
        """The observation's :class:`~rotenv.camera.Intrinsics` (a simulated scene's are known after ``reset``)."""
        return self.source.intrinsics

    @property
    def pipeline_config(self) -> PipelineConfig:
        return self.pipeline.config

    @property
    def last_camera_motion(self) -> CameraMotion:
        """The camera of the last observed view (the reference view after ``reset``): its pose in the world and
        relative to the reference view, as the view source achieved it."""
        self._require_reset()
        return self._motion

    @property
    def last_truth(self) -> tuple[ObjectTruth, ...]:
        """The truth per object in the camera frame of the last observed view (the reference view after
        ``reset``): what the evaluation compares with; no model is given it. ``()`` where there is none."""
        self._require_reset()
        return self._view.truth

    @property
    def last_rgb(self) -> np.ndarray:
        """(H, W, 3) uint8: the last observed view's image (the reference view after ``reset``)."""
        self._require_reset()
        return self._last_rgb

    # -- Gymnasium's MuJoCo-env handles (simulated sources)
    @property
    def model(self):
        """The MuJoCo model of the episode's simulated scene (a new one after each ``reset``)."""
        return self._sim_scene().model

    @property
    def data(self):
        """The MuJoCo data of the episode's simulated scene."""
        return self._sim_scene().data

    def _sim_scene(self):
        self._require_reset()
        if not hasattr(self.source, "scene"):
            raise UsageError(f"this env's view source ({type(self.source).__name__}) is not a MuJoCo simulation: it has "
                             "no model or data")
        return self.source.scene

    def _require_reset(self) -> None:
        if self._view is None:
            raise ResetNeeded("call reset() before using the env")

    # -- episode
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        with threads.limit():  # per-object work on one thread; learned models open their own pools
            return self._reset(seed, options)

    def _reset(self, seed: int | None, options: dict | None):
        super().reset(seed=seed)
        t0 = time.perf_counter()
        motion, extras = self.source.reset(self.np_random, options)
        # Sensor noise is a function of (episode, view): a resumed or parallel sweep sees the same noise.
        self._noise_seed = int(self.np_random.integers(2**63 - 1))
        t1 = time.perf_counter()
        n = self.source.n_objects
        obs, view, visible, reasons, gravity_err, rend_ms = self._observe(motion, np.zeros(3), np.ones(n, dtype=bool),
                                                                          None)
        self._last_pair = None
        info = self.evaluator.reference_info(view, visible, reasons, self.source.labels, gravity_err,
                                             self._view.frame.depth_m, self.intrinsics.K)
        info.update(extras)
        self.last_timings_ms = {self.source.reset_timing: 1e3 * (t1 - t0), "render": rend_ms, **view.timings_ms}
        if self.record_timings:
            info["timings_ms"] = dict(self.last_timings_ms)
        self._episode_count, self._view_count = self._episode_count + 1, 0
        self._save_scene(info)
        return obs, info

    def step(self, action):
        """One fixed sequence whatever the source: check the action, let the source move to the view,
        observe, reconstruct, compare with the reference view."""
        self._require_reset()
        with threads.limit():  # per-object work on one thread (rotenv.threads); models open their own pools
            return self._step(action)

    def _step(self, action):
        t0 = time.perf_counter()
        a = self.source.check_action(action, self.max_rotation_rad)
        motion = self.source.apply(a)
        g_ref = self.evaluator.view.gravity_cam  # the reference view's cue, carried by the known rotation
        # NaN where the reference view had no estimate: the cue then says its own is unchecked
        prior = None if g_ref is None else motion.R_cur_ref @ g_ref
        obs, view, visible, reasons, gravity_err, rend_ms = self._observe(motion, a, self.evaluator.visible, prior)
        sv = self._view
        info, m_timings = self.evaluator.pair_info(view, visible, reasons, gravity_err, motion, sv.truth,
                                                   sv.frame.depth_m)
        info: dict[str, Any]
        info["camera_rotation_rad"] = motion.rotation_rad
        info["camera_translation_m"] = motion.translation_m
        info.update(self.source.step_info(motion))
        timings = {"render": rend_ms, **view.timings_ms, **m_timings}
        timings["step_total"] = 1e3 * (time.perf_counter() - t0)
        self.last_timings_ms = timings
        if self.record_timings:
            info["timings_ms"] = dict(timings)
        reward = reward_from_info(info, self.reward_name)
        self._last_pair = {"ref": self.evaluator.view, "cur": view, "R_cur_ref": motion.R_cur_ref,
                           "t_cur_ref": motion.t_cur_ref, "valid": info["valid"]}
        self._view_count += 1
        self._save_scene(info)
        return obs, reward, False, False, info

    #: the documented reward: mean of ``info[name]`` over valid objects, 0 when none is valid
    reward_from_info = staticmethod(reward_from_info)

    def render(self):
        """With ``render_mode="rgb_array"``: (H, W, 3) uint8, by ``render_view``: the view with the layouts drawn
        over it (a legend in its corner), the third-person picture (:mod:`rotenv.viz.third_person`), or both
        side by side (H, 2W, 3); None before the first ``reset``."""
        if self.render_mode != "rgb_array":
            return None
        wrist = self.overlay_picture()
        if wrist is None or self.settings.render_view == "wrist":
            return wrist
        third = self.third_person_picture(wrist.shape[1], wrist.shape[0])
        return third if self.settings.render_view == "third_person" else np.hstack([wrist, third])

    def overlay_picture(self) -> np.ndarray | None:
        """(H, W, 3) uint8: the last view with the layouts drawn over it and a legend (:mod:`rotenv.envs.overlay`),
        whatever ``render_mode``; None before the first ``reset``."""
        if self._view is None:
            return None
        return overlay_frame(self._last_rgb, self.intrinsics.K, self.evaluator.view, self._last_pair,
                             self.evaluator.visible)

    def third_person_picture(self, width: int | None = None, height: int | None = None, **kwargs) -> np.ndarray:
        """(height, width, 3) uint8: the last view's scene from an outside camera, drawn by MuJoCo, with this
        view's layouts (and, after a step, the reference ones carried into it) as translucent ghosts next to
        the true objects, and a legend; ``kwargs`` go to :func:`rotenv.viz.third_person.render_third_person`
        (``layers``, ``camera``, ``profile``). Simulated scenes only."""
        from rotenv.viz import layers as L
        from rotenv.viz.third_person import render_third_person
        from rotenv.viz.view_scene import view_scene_from_env

        scene = self._sim_scene()
        w, h = self.source.image_size
        vs = view_scene_from_env(self, self._last_info_valid(), max_points=2000)  # the picture draws no points
        kwargs.setdefault("layers", (L.REFERENCE.name, L.CURRENT.name) if self._last_pair else (L.CURRENT.name,))
        kwargs.setdefault("profile", getattr(getattr(self.source, "render", None), "profile", "fast"))
        return render_third_person(scene, vs, width or w, height or h, **kwargs)

    def _last_info_valid(self) -> dict:
        return {"valid": self._last_pair["valid"] if self._last_pair else self.evaluator.visible}

    def _save_scene(self, info: dict) -> None:
        """With ``scene_dir``: the view's GLB scene (:mod:`rotenv.viz.glb`)."""
        if self.settings.scene_dir is None:
            return
        from pathlib import Path

        from rotenv.viz.glb import write_glb
        from rotenv.viz.view_scene import view_scene_from_env

        name = f"episode{self._episode_count:04d}_view{self._view_count:03d}.glb"
        write_glb(view_scene_from_env(self, info), Path(self.settings.scene_dir) / name)

    def close(self) -> None:
        """Release the view source (renderers) and every pipeline component that has a ``close()``."""
        self.source.close()
        self.pipeline.close()

    # -- one view
    def _observe(self, motion: CameraMotion, action: np.ndarray, ref_visible: np.ndarray,
                 gravity_prior_cam: np.ndarray | None):
        """Observe the view, apply the visibility filter and reconstruct the objects that can count in the pair
        (those fully visible here and in the reference view ``ref_visible``; the others are invalid anyway and
        are skipped); ``gravity_prior_cam``: the reference view's gravity cue turned into this view (None at the
        reference view; NaN where the reference view had no estimate), for a gravity cue that checks against it (the known rotation goes to no model). Models get the :class:`Observation`; the truth goes to the components that declare it
        (as :class:`Privileged`) and, kept in ``self._view``, to the evaluation."""
        t0 = time.perf_counter()
        sv = self.source.observe(motion)
        rend_ms = 1e3 * (time.perf_counter() - t0)
        self._motion = motion
        frame = sv.frame
        n = self.source.n_objects
        visible, reasons = mask_visibility(frame.instance, n, self.visibility, sv.valid_px)
        self._view = sv
        K = self.intrinsics.K
        depth = frame.depth_m.view()
        depth.setflags(write=False)  # the evaluation compares with it: no component may change it
        observation = Observation(rgb=frame.rgb, instance=frame.instance, K=K, n_objects=n,
                                  depth_m=depth if sv.depth_is_measured else None, measured_gravity_cam=sv.gravity_measured_cam)
        g_true = sv.gravity_true_cam
        privileged = Privileged(truth=sv.truth, R_cur_ref=motion.R_cur_ref, t_cur_ref=motion.t_cur_ref,
                                gravity_cam=g_true if g_true is not None else np.full(3, np.nan), depth_gt_m=depth)
        view = self.pipeline.run(observation, privileged, view_rng(self._noise_seed, action),
                                 only=visible & ref_visible, gravity_prior_cam=gravity_prior_cam)
        self.last_view = view
        gravity_err = gravity_error_deg(view.gravity_cam, g_true)
        self._last_rgb = frame.rgb
        obs = {"rgb": frame.rgb, "depth": view.depth_m.astype(np.float32, copy=False),
               "segmentation": frame.instance, "intrinsics": K.astype(np.float32),
               "gravity": self.source.observed_gravity(sv, view.gravity_cam).astype(np.float32)}
        return obs, view, visible, reasons, gravity_err, rend_ms


__all__ = ["RotationEnv", "view_rng"]
