"""The study's protocol on recorded frames: :class:`RecordedFrameCrop` (a rotation protocol over a frame folder)
and :class:`FrameRotationEnv` (a Gymnasium env with the Franka env's action, observation and info keys).

Each episode is one frame of a frame folder (``docs/frames.md``), its reference view. A camera rotation ``a``
is synthesised as the study's constant-FOV homography crop of that frame (:func:`rotenv.homography.warp_view`,
arXiv 2606.22987 Eqs. 2-4): the frame's own pinhole intrinsics are the source, the target crop is the paper's
56.9 deg camera scaled to ``width`` (or ``homography_kwargs``' ``target_hfov_deg`` / ``target``). The optical
centre does not move, so ``t_cur_ref = 0``. The consistency metrics (ICP-C, drifts, PenRate, GAR) need only
the masks and the known rotation; accuracy metrics (``tilt_err_deg``) are added where the frame has every
object's pose, the gravity error where it has the camera's pose in a world of known gravity; otherwise NaN.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from rotenv.camera import AXES, Intrinsics, action_from_rot, rot_from_action
from rotenv import view_pair as vp
from rotenv.errors import InvalidConfigError, UnknownNameError, import_open3d
from rotenv.evaluation import GAR_METRICS, PER_OBJECT_METRICS, gravity_cue, gravity_error_deg, scene_depth_errors
from rotenv.homography import HOMOGRAPHY_KWARGS, HomographyConfig, warp_view
from rotenv.homography import config_from_kwargs as homography_config_from_kwargs
from rotenv.io.frames import FrameData, FrameFolder, read_frame_folder
from rotenv.observation import ObjectTruth, Observation, Privileged
from rotenv.pipeline import Pipeline, PipelineConfig, ViewResult
from rotenv.rotation import CameraMotion
from rotenv.sim.render import Frame
from rotenv.views import VisibilityConfig, mask_visibility

#: gravity cues on frames: the truth (camera pose + the folder's gravity_world), the frame's measured
#: gravity_cam ("imu"), or the supporting plane of the view's point map
FRAME_GRAVITY_SOURCES = ("gt", "imu", "plane")
REWARDS = PER_OBJECT_METRICS + GAR_METRICS
_TARGET_KWARGS = ("target_hfov_deg", "target")


def target_intrinsics(homography_kwargs: dict | None, width: int, height: int) -> Intrinsics:
    """The target crop: the paper's camera at ``width`` x ``height`` or ``homography_kwargs``' target (checked
    as the Franka env's homography mode checks it); a ``source`` is refused: each frame's own camera is it."""
    kw = dict(homography_kwargs or {})
    if "source" in kw:
        allowed = "; ".join(f"{k!r}: {HOMOGRAPHY_KWARGS[k]}" for k in _TARGET_KWARGS)
        raise InvalidConfigError(f"homography_kwargs: 'source' does not apply to frames (the source is each frame's "
                                 f"own camera); allowed keys on frames: {allowed}")
    return homography_config_from_kwargs(kw, width, height).target


class RecordedFrameCrop:
    """``frames``: the rotation protocol of recorded frames (the fourth implementation, next to ``camera``,
    ``homography`` and ``robot``): ``reset(frame)`` takes a :class:`~rotenv.io.frames.FrameData` instead of a
    simulated scene; ``apply(a)`` returns the pure rotation ``R_cur_ref = Rot(a)^T``; ``observe()`` the
    homography crop of the frame and its valid pixels."""

    name = "frames"

    def __init__(self, target: Intrinsics) -> None:
        self.intrinsics = target
        self.frame: FrameData | None = None
        self.homography_config: HomographyConfig | None = None
        self._R_cur_ref = np.eye(3)

    def reset(self, frame: FrameData, arm_qpos=None) -> CameraMotion:
        K = np.asarray(frame.K, dtype=np.float64)
        h, w = frame.depth_m.shape
        src = Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(w), int(h))
        try:
            self.homography_config = HomographyConfig(source=src, target=self.intrinsics)
        except InvalidConfigError as e:
            raise InvalidConfigError(f"frame {frame.frame_id!r}: {e}; choose a narrower target crop with "
                                     "homography_kwargs={'target_hfov_deg': ...}") from None
        self.frame = frame
        self._src = Frame(rgb=frame.rgb, depth_m=frame.depth_m.astype(np.float32, copy=False),
                          instance=frame.instance.astype(np.int32, copy=False))
        self._R_cur_ref = np.eye(3)
        return self._motion(np.eye(3))

    def _motion(self, R_cur_ref: np.ndarray) -> CameraMotion:
        T = self.frame.T_world_cam
        R_wc0 = np.eye(3) if T is None else np.asarray(T[:3, :3])
        p_wc0 = np.zeros(3) if T is None else np.asarray(T[:3, 3])
        return CameraMotion(R_wc0 @ R_cur_ref.T, p_wc0.copy(), R_cur_ref, np.zeros(3))

    def apply(self, action: np.ndarray) -> CameraMotion:
        self._R_cur_ref = rot_from_action(action).T
        return self._motion(self._R_cur_ref)

    def observe(self) -> tuple[Frame, np.ndarray]:
        t = self.intrinsics
        return warp_view(self._src, self.homography_config.source, t, self._R_cur_ref, (t.width, t.height))

    def close(self) -> None:
        self.frame = None


class FrameRotationEnv(gym.Env):
    """The Franka env's protocol on a frame folder: each episode is one frame (``reset(options={"frame": i})``;
    without it, a frame drawn with the env's seeded generator); the action (roll, pitch, yaw) in radians rotates the camera virtually.

    Same action space, observation keys and info keys as :class:`rotenv.env.FrankaWristRotationEnv` with
    ``rotation_mode="homography"``; ``obs["gravity"]`` is the gravity cue GAR used (0 where none could be
    estimated); ``info`` adds ``gravity_err_deg``, ``frame_id`` and ``frame_index``. ``gravity``: one of
    :data:`FRAME_GRAVITY_SOURCES`; ``plane_kwargs``: :class:`rotenv.gravity_plane.PlaneGravityConfig` fields.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, frames: str | Path, depth: str = "gt", depth_kwargs: dict | None = None,
                 reconstructor: str = "geometric", reconstructor_kwargs: dict | None = None,
                 pose_stage: str | None = None, pose_stage_kwargs: dict | None = None, gar: bool = True,
                 gar_kwargs: dict | None = None, gravity: str = "gt", plane_kwargs: dict | None = None,
                 width: int = 640, height: int = 480,
                 max_rotation_deg: tuple[float, float, float] = (30.0, 20.0, 20.0), reward: str = "icp_c_deg",
                 min_visible_pixels: int = 150, record_timings: bool = False, mde_metrics: bool | None = None,
                 homography_kwargs: dict | None = None, render_mode: str | None = None) -> None:
        from rotenv.errors import config_from_kwargs
        from rotenv.gravity_plane import PlaneGravityConfig

        if gravity not in FRAME_GRAVITY_SOURCES:
            raise UnknownNameError("gravity source", gravity, FRAME_GRAVITY_SOURCES)
        if reward not in REWARDS:
            raise UnknownNameError("reward", reward, REWARDS)
        if render_mode not in (None, "rgb_array"):
            raise UnknownNameError("render_mode", str(render_mode), ["rgb_array"])
        max_rot = np.asarray(max_rotation_deg, dtype=np.float64)
        if max_rot.shape != (3,) or not np.all((max_rot > 0) & (max_rot <= 90)):
            raise InvalidConfigError(f"max_rotation_deg must be 3 values in (0, 90] for {AXES}, got {max_rotation_deg}")
        self.folder: FrameFolder = read_frame_folder(frames)
        self.frames_dir = Path(frames)
        # every frame must carry what the gravity source needs: refused here, not in the middle of a sweep
        for i, e in enumerate(self.folder.entries):
            if gravity == "gt" and self.folder.true_gravity_cam(i) is None:
                raise InvalidConfigError(f"gravity='gt' needs the true gravity, but frame {e.frame_id!r} of {frames} "
                                         "has no T_world_cam or the folder no gravity_world; use gravity='plane' "
                                         "(or 'imu' where the frames carry gravity_cam)")
            if gravity == "imu" and e.gravity_cam is None:
                raise InvalidConfigError(f"gravity='imu' needs each frame's gravity_cam, which frame {e.frame_id!r} "
                                         f"of {frames} does not have; use gravity='plane'")
        if reward.startswith("gar_") and not gar:
            raise InvalidConfigError(f"reward={reward!r} is a GAR metric, but gar=False computes none (the reward "
                                     f"would always be 0); turn GAR on or use reward={reward[4:]!r}")
        self.gravity = gravity
        if gravity == "plane":  # the estimate needs open3d: say so now, not as a NaN in every view
            import_open3d("gravity='plane' (its RANSAC plane fit)")
        self.plane_config = config_from_kwargs(PlaneGravityConfig, dict(plane_kwargs or {}), "plane_kwargs")
        self.pipeline = Pipeline(PipelineConfig(
            reconstructor=reconstructor, reconstructor_kwargs=dict(reconstructor_kwargs or {}), depth=depth,
            depth_kwargs=dict(depth_kwargs or {}), pose_stage=pose_stage,
            pose_stage_kwargs=dict(pose_stage_kwargs or {}), gar=bool(gar), gar_kwargs=dict(gar_kwargs or {})))
        self.visibility = VisibilityConfig(min_pixels=int(min_visible_pixels))
        # a relative-depth source fitted to the recorded depth per frame says so in every info (and record)
        self.depth_aligned_to_truth = str(getattr(self.pipeline.depth_source, "aligned_to_truth", "") or "")
        self.reward_name = reward
        self.mde_metrics = (depth != "gt") if mde_metrics is None else bool(mde_metrics)
        self.record_timings = bool(record_timings)
        self.last_timings_ms: dict = {}
        self.render_mode = render_mode
        self.max_rotation_rad = np.radians(max_rot)
        self.n_slots = max(1, self.folder.max_objects)
        self.protocol = RecordedFrameCrop(target_intrinsics(homography_kwargs, width, height))
        self.intrinsics = self.protocol.intrinsics
        self.action_space = gym.spaces.Box(-self.max_rotation_rad.astype(np.float32),
                                           self.max_rotation_rad.astype(np.float32), dtype=np.float32)
        w, h = self.intrinsics.width, self.intrinsics.height
        self.observation_space = gym.spaces.Dict({
            "rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, 100.0, (h, w), np.float32),
            "segmentation": gym.spaces.Box(0, self.n_slots, (h, w), np.int32),
            "intrinsics": gym.spaces.Box(0.0, 1e5, (3, 3), np.float32),
            "gravity": gym.spaces.Box(-1.0, 1.0, (3,), np.float32),
        })
        self._frame: FrameData | None = None
        self._last_rgb = None
        self._last_overlay = None

    def _require_reset(self) -> None:
        if self._frame is None:
            raise RuntimeError("call reset() before using the env")

    # -- episode
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        t0 = time.perf_counter()
        k = (options or {}).get("frame")
        if k is None:  # a frame drawn with the seeded generator, as the Franka env draws its scene
            k = int(self.np_random.integers(len(self.folder)))
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < len(self.folder):
            raise InvalidConfigError(f"options['frame'] = {k!r}: expected a frame index in 0..{len(self.folder) - 1} "
                                     f"of {self.frames_dir}")
        self._index = int(k)
        self._frame = fr = self.folder.load(self._index)
        self._g_true_ref = self.folder.true_gravity_cam(self._index)
        if self.gravity == "gt" and self._g_true_ref is None:
            raise InvalidConfigError(f"gravity='gt' needs the true gravity, but frame {fr.frame_id!r} of "
                                     f"{self.frames_dir} has no T_world_cam or the folder no gravity_world; use "
                                     "gravity='plane' (or 'imu' where the frames carry gravity_cam)")
        if self.gravity == "imu" and fr.gravity_cam is None:
            raise InvalidConfigError(f"gravity='imu' needs the frame's gravity_cam, which frame {fr.frame_id!r} of "
                                     f"{self.frames_dir} does not have; use gravity='plane'")
        self._truth_ref = self._truth(fr)
        self.protocol.reset(fr)
        self._noise_seed = int(self.np_random.integers(2**63 - 1))
        t1 = time.perf_counter()
        self._ref_visible = np.ones(len(fr.objects), dtype=bool)
        obs, view, frame, self._ref_visible, self._ref_reasons, rend_ms = self._observe(np.eye(3), np.zeros(3))
        self._ref_view: ViewResult = view
        self._ref_scene_err = (scene_depth_errors(view.point_map, frame.depth_m, self.intrinsics.K)
                               if self.mde_metrics else (np.nan, np.nan))
        self._ref_pen_cache: dict = {}
        self._last_overlay = None
        valid = vp.pad(self._ref_visible & np.array([o.ok for o in view.objects], dtype=bool), self.n_slots, False)
        errors = vp.object_errors(view, view, self._ref_reasons, self._ref_visible, self.n_slots)
        info = vp.view_info(view, self._layout_info(view), valid, errors, self._gravity_err_deg,
                            self.depth_aligned_to_truth)
        info.update(settled=True, settle_time_s=0.0, frame_id=fr.frame_id, frame_index=self._index)
        self.last_timings_ms = {"load": 1e3 * (t1 - t0), "render": rend_ms, **view.timings_ms}
        if self.record_timings:
            info["timings_ms"] = dict(self.last_timings_ms)
        return obs, info

    def step(self, action):
        self._require_reset()
        t0 = time.perf_counter()
        a = self._check_action(action)
        motion = self.protocol.apply(a)
        R_cur_ref, t_cur_ref = motion.R_cur_ref, motion.t_cur_ref
        obs, view, frame, vis_cur, reasons_cur, rend_ms = self._observe(R_cur_ref, a)
        pair_vis = self._ref_visible & vis_cur
        valid, metrics, m_timings = vp.pair_metrics(
            self._ref_view, view, pair_vis, R_cur_ref, t_cur_ref, self.n_slots, self._last_truth,
            self._ref_pen_cache, self.mde_metrics, frame.depth_m, self.intrinsics.K, self._ref_scene_err)
        timings = {"render": rend_ms, **view.timings_ms, **m_timings}
        errors = vp.object_errors(view, self._ref_view, vp.pair_reasons(self._ref_reasons, reasons_cur),
                                  pair_vis, self.n_slots)
        info: dict[str, Any] = vp.view_info(view, self._layout_info(view), valid, errors, self._gravity_err_deg,
                                            self.depth_aligned_to_truth)
        info.update(metrics)
        info["camera_rotation_rad"] = action_from_rot(R_cur_ref.T).astype(np.float64)
        info["camera_translation_m"] = np.zeros(3)
        info["frame_id"], info["frame_index"] = self._frame.frame_id, self._index
        timings["step_total"] = 1e3 * (time.perf_counter() - t0)
        self.last_timings_ms = timings
        if self.record_timings:
            info["timings_ms"] = dict(timings)
        self._last_overlay = {"ref": self._ref_view, "cur": view, "R_cur_ref": R_cur_ref, "t_cur_ref": t_cur_ref,
                              "valid": valid}
        return obs, vp.reward_from_info(info, self.reward_name), False, False, info

    #: the documented reward: mean of ``info[name]`` over valid objects, 0 when none is valid
    reward_from_info = staticmethod(vp.reward_from_info)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return vp.overlay_frame(self._last_rgb, self.intrinsics.K, self._ref_view, self._last_overlay, self._ref_visible)

    def close(self) -> None:
        self.protocol.close()
        self.pipeline.close()

    # -- helpers
    def _check_action(self, action) -> np.ndarray:
        return vp.check_rotation_action(action, self.max_rotation_rad)

    @staticmethod
    def _truth(fr: FrameData) -> tuple[ObjectTruth, ...]:
        """Per object, its truth in the reference camera frame; () unless every object has a pose."""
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

    def _observe(self, R_cur_ref: np.ndarray, action_rad: np.ndarray):
        t0 = time.perf_counter()
        frame, valid_px = self.protocol.observe()
        rend_ms = 1e3 * (time.perf_counter() - t0)
        fr = self._frame
        n = len(fr.objects)
        visible, reasons = mask_visibility(frame.instance, n, self.visibility, valid_px)
        g_true = None if self._g_true_ref is None else R_cur_ref @ self._g_true_ref
        g_meas = None if fr.gravity_cam is None else R_cur_ref @ fr.gravity_cam
        self._last_truth = tuple(ObjectTruth(o.name, o.kind, o.symmetry, o.canonical_mesh, o.scale_m,
                                             R_cur_ref @ o.R_cam_obj, R_cur_ref @ o.t_cam_obj)
                                 for o in self._truth_ref)
        depth = frame.depth_m.view()
        depth.setflags(write=False)  # the camera's depth: the evaluation compares with it
        observation = Observation(rgb=frame.rgb, instance=frame.instance, K=self.intrinsics.K, n_objects=n,
                                  depth_m=depth)
        # the true gravity only (NaN where the frame has none): a measured one is an observation, not truth
        privileged = Privileged(truth=self._last_truth, R_cur_ref=R_cur_ref, t_cur_ref=np.zeros(3),
                                gravity_cam=g_true if g_true is not None else np.full(3, np.nan), depth_gt_m=depth)
        cue = gravity_cue(self.gravity, g_true, g_meas, self.plane_config)
        view = self.pipeline.run(observation, privileged, cue, vp.view_rng(self._noise_seed, action_rad),
                                 only=visible & self._ref_visible)
        self._gravity_err_deg = gravity_error_deg(view.gravity_cam, g_true)
        self._last_rgb = frame.rgb
        g_obs = view.gravity_cam if np.isfinite(view.gravity_cam).all() else np.zeros(3)
        obs = {"rgb": frame.rgb, "depth": view.depth_m.astype(np.float32, copy=False),
               "segmentation": frame.instance, "intrinsics": self.intrinsics.K.astype(np.float32),
               "gravity": g_obs.astype(np.float32)}
        return obs, view, frame, visible, reasons, rend_ms

    def _layout_info(self, view: ViewResult) -> dict:
        objs = self._frame.objects
        return vp.layout_info(view, self.n_slots, [o.name for o in objs], [o.kind for o in objs],
                              [o.symmetry for o in objs])


__all__ = ["FRAME_GRAVITY_SOURCES", "FrameRotationEnv", "RecordedFrameCrop", "target_intrinsics"]
