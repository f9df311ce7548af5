"""``rotenv/FrankaWristRotation-v0``: the Gymnasium env (contract in ``docs/env.md``). It composes scene,
rotation protocol, pipeline and metrics; it computes nothing itself.

Object slots: info arrays have ``N = max number of objects`` of the scene (``num_objects`` upper bound) so
that vector envs can stack them; slots past the episode's objects have an empty name, ``valid = False``
and NaN metrics.
"""
from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from rotenv.camera import AXES, action_from_rot
from rotenv.errors import InvalidActionError, InvalidConfigError, UnknownNameError, as_finite_vector, import_open3d
from rotenv import view_pair as vp
from rotenv.evaluation import GAR_METRICS, PER_OBJECT_METRICS, gravity_cue, gravity_error_deg, scene_depth_errors
from rotenv.observation import ObjectTruth, Observation, Privileged
from rotenv.pipeline import Pipeline, PipelineConfig, ViewResult
from rotenv.registry import ROTATION_PROTOCOLS
from rotenv.rotation import CONTROLS, CameraMotion, RotationProtocol
from rotenv.sim import robot
from rotenv.sim.render import RenderConfig
from rotenv.sim.scene import Scene, build_scene, load_scene_spec
from rotenv.views import VisibilityConfig, mask_visibility

#: the gravity cue GAR uses: the truth, or the supporting plane of the view's point map (rotenv.gravity_plane)
GRAVITY_SOURCES = ("gt", "plane")
#: reward names: the mean over valid objects of one per-object info term (0 when no object is valid)
REWARDS = PER_OBJECT_METRICS + GAR_METRICS
G_WORLD = np.array([0.0, 0.0, -1.0])


class FrankaWristRotationEnv(gym.Env):
    """Rotate the Panda's wrist camera; get layout drift, penetration and GAR-refined poses per step.

    Action (``control="camera"``): the absolute camera rotation (roll, pitch, yaw) in radians relative to
    the episode's reference view, within ``max_rotation_deg``. See :mod:`rotenv.camera` for conventions.
    Action (``control="joints"``): the 7 arm joint positions in radians, within the Panda's limits.

    ``rotation_mode="robot"`` moves the arm with position servos and physics for either control (IK on the
    camera site for camera actions, the joints as servo targets for joint actions; ``robot_kwargs`` are
    :class:`rotenv.robot_motion.RobotMotionConfig` fields); every step starts from the reference arm state
    (the scene's arm pose or ``reset(options={"arm_qpos": q})``), the metrics compensate the *achieved*
    camera pose, and ``info`` adds ``robot_ok``, ``robot_warning``, ``camera_rotation_error_deg`` (achieved vs
    requested), ``ik_converged``, ``at_joint_limit``, ``arm_settle_time_s``. In the other modes joint
    actions are applied kinematically. ``rotation_mode="homography"``: ``homography_kwargs`` (keys
    :data:`rotenv.homography.HOMOGRAPHY_KWARGS`) choose the source and target intrinsics; the target (default
    the paper's 56.9 deg, scaled to the image width) is the observation's ``intrinsics``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scene: str = "tabletop", num_objects: int | list[int] | None = None,
                 rotation_mode: str = "camera", control: str = "camera", depth: str = "gt",
                 depth_kwargs: dict | None = None, reconstructor: str = "geometric",
                 reconstructor_kwargs: dict | None = None, pose_stage: str | None = None,
                 pose_stage_kwargs: dict | None = None, gar: bool = True,
                 gar_kwargs: dict | None = None, gravity: str = "gt", width: int = 640, height: int = 480,
                 render_profile: str = "fast", max_rotation_deg: tuple[float, float, float] = (30.0, 20.0, 20.0),
                 reward: str = "icp_c_deg", min_visible_pixels: int = 150, record_timings: bool = False,
                 mde_metrics: bool | None = None, homography_kwargs: dict | None = None,
                 robot_kwargs: dict | None = None, rotation_kwargs: dict | None = None,
                 render_mode: str | None = None) -> None:
        ROTATION_PROTOCOLS.entry(rotation_mode)  # an unknown rotation_mode lists the known ones
        if control not in CONTROLS:
            raise UnknownNameError("control", control, CONTROLS)
        if gravity not in GRAVITY_SOURCES:
            raise UnknownNameError("gravity source", gravity, GRAVITY_SOURCES)
        if reward not in REWARDS:
            raise UnknownNameError("reward", reward, REWARDS)
        if reward.startswith("gar_") and not gar:
            raise InvalidConfigError(f"reward={reward!r} is a GAR metric, but gar=False computes none (the reward "
                                     f"would always be 0); turn GAR on or use reward={reward[4:]!r}")
        if render_mode not in (None, "rgb_array"):
            raise UnknownNameError("render_mode", str(render_mode), ["rgb_array"])
        max_rot = np.asarray(max_rotation_deg, dtype=np.float64)
        if max_rot.shape != (3,) or not np.all((max_rot > 0) & (max_rot <= 90)):
            raise InvalidConfigError(f"max_rotation_deg must be 3 values in (0, 90] for {AXES}, got {max_rotation_deg}")
        self.scene_spec = load_scene_spec(scene, num_objects)
        self.render_config = RenderConfig(width=int(width), height=int(height), profile=render_profile)
        self.pipeline = Pipeline(PipelineConfig(
            reconstructor=reconstructor, reconstructor_kwargs=dict(reconstructor_kwargs or {}),
            depth=depth, depth_kwargs=dict(depth_kwargs or {}), pose_stage=pose_stage,
            pose_stage_kwargs=dict(pose_stage_kwargs or {}), gar=bool(gar),
            gar_kwargs=dict(gar_kwargs or {})))
        self.visibility = VisibilityConfig(min_pixels=int(min_visible_pixels))
        self.gravity = gravity
        if gravity == "plane":  # the estimate needs open3d: say so now, not as a NaN in every view
            import_open3d("gravity='plane' (its RANSAC plane fit)")
        # a relative-depth source fitted to the true depth per frame says so in every info (and record)
        self.depth_aligned_to_truth = str(getattr(self.pipeline.depth_source, "aligned_to_truth", "") or "")
        self.reward_name = reward
        # MDE-side metrics (SC-nIoD, AbsRel, normal error, propagation channels) need a non-ground-truth
        # point map to say anything; by default they run only then (with "gt" they are ~0 by construction)
        self.mde_metrics = (depth != "gt") if mde_metrics is None else bool(mde_metrics)
        # Wall-clock timings differ run to run; in info they would break seeded determinism (and
        # Gymnasium's check_env), so they go into info["timings_ms"] only on request. They are always in
        # ``self.last_timings_ms``.
        self.record_timings = bool(record_timings)
        self.last_timings_ms: dict = {}
        self.render_mode = render_mode
        self.max_rotation_rad = np.radians(max_rot)
        self.n_slots = self.scene_spec.num_objects[1]

        self.control = control
        self.rotation_mode = rotation_mode
        self.homography_kwargs = dict(homography_kwargs or {})
        self.robot_kwargs = dict(robot_kwargs or {})
        for key, mode, given in (("homography_kwargs", "homography", self.homography_kwargs),
                                 ("robot_kwargs", "robot", self.robot_kwargs)):
            if given and rotation_mode != mode:
                raise InvalidConfigError(f"{key} {given!r} only apply to rotation_mode={mode!r}, got "
                                         f"rotation_mode={rotation_mode!r}")
        # the protocol's options: rotation_kwargs for any protocol; the built-ins' own names still work
        own = {"homography": self.homography_kwargs, "robot": self.robot_kwargs}.get(rotation_mode, {})
        if rotation_kwargs and own:
            raise InvalidConfigError(f"give the options of rotation_mode={rotation_mode!r} once: rotation_kwargs "
                                     f"{rotation_kwargs!r} or its own kwargs {own!r}, not both")
        #: the rotation protocol (camera re-render, homography crop, robot motion, or a plugin), built and
        #: validated here; every reset hands it the new scene
        self.protocol: RotationProtocol = ROTATION_PROTOCOLS.make(
            rotation_mode, context={"render": self.render_config, "control": control},
            **dict(rotation_kwargs or own))
        #: the homography protocol's source / target intrinsics (``rotation_mode="homography"``, else None);
        #: the target is the observation's intrinsics in that mode
        self.homography_config = getattr(self.protocol, "homography_config", None)
        #: how the arm moves in ``rotation_mode="robot"`` (servo settling, IK tolerances), else None
        self.robot_config = getattr(self.protocol, "robot_config", None)
        if control == "camera":
            self.action_space = gym.spaces.Box(-self.max_rotation_rad.astype(np.float32),
                                               self.max_rotation_rad.astype(np.float32), dtype=np.float32)
        else:  # the 7 arm joint positions (rad), within the Panda's limits; the camera follows by FK
            lim = robot.JOINT_LIMITS_RAD
            self.action_space = gym.spaces.Box(lim[:, 0].astype(np.float32), lim[:, 1].astype(np.float32),
                                               dtype=np.float32)
        w, h = self.render_config.width, self.render_config.height
        self.observation_space = gym.spaces.Dict({
            "rgb": gym.spaces.Box(0, 255, (h, w, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, 100.0, (h, w), np.float32),
            "segmentation": gym.spaces.Box(0, self.n_slots, (h, w), np.int32),
            "intrinsics": gym.spaces.Box(0.0, 1e5, (3, 3), np.float32),
            "gravity": gym.spaces.Box(-1.0, 1.0, (3,), np.float32),
        })
        self._scene: Scene | None = None
        self._last_rgb: np.ndarray | None = None
        self._last_overlay: dict | None = None

    # -- Gymnasium's MuJoCo-env style handles
    @property
    def model(self) -> mujoco.MjModel:
        self._require_reset()
        return self._scene.model

    @property
    def data(self) -> mujoco.MjData:
        self._require_reset()
        return self._scene.data

    @property
    def scene(self) -> Scene:
        self._require_reset()
        return self._scene

    @property
    def last_truth(self) -> tuple[ObjectTruth, ...]:
        """The simulator's truth per object in the camera frame of the last observed view (the reference
        view after ``reset``): what the evaluation compares with; no model is given it."""
        self._require_reset()
        return self._last_truth

    def _require_reset(self) -> None:
        if self._scene is None:
            raise RuntimeError("call reset() before using the env")

    # -- episode
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        t0 = time.perf_counter()
        self._scene = sc = build_scene(self.scene_spec, self.np_random)
        arm_q = (options or {}).get("arm_qpos")
        if arm_q is not None:  # the reference view from another arm pose (e.g. a trajectory's first frame)
            arm_q = self._check_joints(arm_q, "options['arm_qpos']")
        ref = self.protocol.reset(sc, arm_q)
        self.intrinsics = self.protocol.intrinsics
        # Sensor noise is a function of (episode, view): a resumed or parallel sweep sees the same noise.
        self._noise_seed = int(self.np_random.integers(2**63 - 1))
        self._R_world_cam_ref, self._p_world_cam_ref = ref.R_world_cam, ref.p_world_cam
        t1 = time.perf_counter()
        self._ref_visible = np.ones(len(sc.objects), dtype=bool)
        obs, view, frame, self._ref_visible, self._ref_reasons, rend_ms = self._observe(ref, np.zeros(3))
        self._ref_view: ViewResult = view
        self._ref_scene_err = (scene_depth_errors(view.point_map, frame.depth_m, self.intrinsics.K)
                               if self.mde_metrics else (np.nan, np.nan))
        self._ref_pen_cache: dict = {}
        self._last_overlay = None
        valid = vp.pad(self._ref_visible & np.array([o.ok for o in view.objects], dtype=bool), self.n_slots, False)
        errors = vp.object_errors(view, view, self._ref_reasons, self._ref_visible, self.n_slots)
        info = vp.view_info(view, self._layout_info(view), valid, errors, self._gravity_err_deg,
                            self.depth_aligned_to_truth)
        info.update(settled=sc.settled, settle_time_s=sc.settle_time_s)
        self.last_timings_ms = {"build_and_settle": 1e3 * (t1 - t0), "render": rend_ms, **view.timings_ms}
        if self.record_timings:
            info["timings_ms"] = dict(self.last_timings_ms)
        return obs, info

    def step(self, action):
        """One fixed sequence whatever the rotation protocol: check the action, let the protocol move to
        the view, observe, reconstruct, compare with the reference view."""
        self._require_reset()
        t0 = time.perf_counter()
        a = self._check_action(action)
        motion = self.protocol.apply(a)
        R_wc, p_wc = motion.R_world_cam, motion.p_world_cam
        R_cur_ref, t_cur_ref = motion.R_cur_ref, motion.t_cur_ref
        obs, view, frame, vis_cur, reasons_cur, rend_ms = self._observe(motion, a)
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
        info["camera_rotation_rad"] = action_from_rot(self._R_world_cam_ref.T @ R_wc).astype(np.float64)
        info["camera_translation_m"] = self._R_world_cam_ref.T @ (p_wc - self._p_world_cam_ref)
        info.update(motion.info)  # the protocol's own keys (robot mode: what the arm achieved)
        timings["step_total"] = 1e3 * (time.perf_counter() - t0)
        self.last_timings_ms = timings
        if self.record_timings:
            info["timings_ms"] = dict(timings)
        reward = vp.reward_from_info(info, self.reward_name)
        self._last_overlay = {"ref": self._ref_view, "cur": view, "R_cur_ref": R_cur_ref, "t_cur_ref": t_cur_ref,
                              "valid": valid}
        return obs, reward, False, False, info

    #: the documented reward: mean of ``info[name]`` over valid objects, 0 when none is valid
    reward_from_info = staticmethod(vp.reward_from_info)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return vp.overlay_frame(self._last_rgb, self.intrinsics.K, self._ref_view, self._last_overlay, self._ref_visible)

    def close(self) -> None:
        """Release the renderers and every pipeline component that has a ``close()`` (models, processes)."""
        self.protocol.close()
        self.pipeline.close()

    # -- helpers
    def _check_joints(self, q, what: str = "action") -> np.ndarray:
        q = as_finite_vector(q, 7, what, f"arm joint positions in radians ({', '.join(robot.ARM_JOINTS)})")
        lim = robot.JOINT_LIMITS_RAD
        bad = np.flatnonzero((q < lim[:, 0] - 1e-6) | (q > lim[:, 1] + 1e-6))
        if len(bad):
            j = bad[0]
            raise InvalidActionError(f"{what}: joint {j + 1} = {q[j]:.4f} rad is outside its limits "
                                     f"[{lim[j, 0]}, {lim[j, 1]}] rad (franka_description)")
        return q

    def _check_action(self, action) -> np.ndarray:
        if self.control == "joints":
            return self._check_joints(action)
        return vp.check_rotation_action(action, self.max_rotation_rad)

    def _truth(self, R_wc: np.ndarray, p_wc: np.ndarray) -> tuple[ObjectTruth, ...]:
        """Every object's ground truth in the camera frame of pose (R_wc, p_wc)."""
        sc = self._scene
        out = []
        for i, a in enumerate(sc.objects):
            R_wo, p_wo = sc.object_pose_world(i)
            out.append(ObjectTruth(a.name, a.kind, a.symmetry, a.canonical_mesh, a.scale_m,
                                   R_wc.T @ R_wo, R_wc.T @ (p_wo - p_wc)))
        return tuple(out)

    def _observe(self, motion: CameraMotion, action_rad: np.ndarray):
        """Observe the view, apply the visibility filter, reconstruct the objects that can count in the pair
        (those fully visible here and in the reference view; the others are invalid anyway and are skipped).
        The models get the :class:`Observation`; the truth of the view goes to the components that declare
        it (as :class:`Privileged`) and, kept in ``self._last_truth``, to the evaluation."""
        t0 = time.perf_counter()
        frame, valid_px = self.protocol.observe()
        rend_ms = 1e3 * (time.perf_counter() - t0)
        n = len(self._scene.objects)
        visible, reasons = mask_visibility(frame.instance, n, self.visibility, valid_px)
        g = motion.R_world_cam.T @ G_WORLD
        self._last_truth = self._truth(motion.R_world_cam, motion.p_world_cam)
        observation = Observation(rgb=frame.rgb, instance=frame.instance, K=self.intrinsics.K, n_objects=n)
        depth_gt = frame.depth_m.view()
        depth_gt.setflags(write=False)  # the evaluation compares with it: no component may change it
        privileged = Privileged(truth=self._last_truth, R_cur_ref=motion.R_cur_ref, t_cur_ref=motion.t_cur_ref,
                                gravity_cam=g, depth_gt_m=depth_gt)
        view = self.pipeline.run(observation, privileged, gravity_cue(self.gravity, g),
                                 vp.view_rng(self._noise_seed, action_rad), only=visible & self._ref_visible)
        self._gravity_err_deg = gravity_error_deg(view.gravity_cam, g)
        self._last_rgb = frame.rgb
        obs = {"rgb": frame.rgb, "depth": view.depth_m.astype(np.float32, copy=False),
               "segmentation": frame.instance, "intrinsics": self.intrinsics.K.astype(np.float32),
               "gravity": g.astype(np.float32)}
        return obs, view, frame, visible, reasons, rend_ms

    def _layout_info(self, view: ViewResult) -> dict:
        objs = self._scene.objects
        return vp.layout_info(view, self.n_slots, [a.name for a in objs], [a.kind for a in objs],
                              [a.symmetry for a in objs])
