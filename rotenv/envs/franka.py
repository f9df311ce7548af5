"""``rotenv/FrankaWristRotation-v0``: a MuJoCo Franka Panda's wrist camera over a table of objects.

:func:`make_franka_env` builds a :class:`~rotenv.envs.rotation_env.RotationEnv` whose view source is a
:class:`SimulatedScene`: each ``reset`` builds and settles a new scene from the env's seeded generator and
the rotation protocol (``rotation_mode``: ``camera``, ``homography``, ``robot`` or a plugin's) puts the
camera at the reference view; each step moves the camera (a rotation, or the arm's joints with
``control="joints"``) and renders. The truth of a view (object poses, gravity) is the simulator's.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from rotenv.camera import Intrinsics
from rotenv.config import as_finite_vector
from rotenv.envs.rotation_env import RotationEnv
from rotenv.envs.settings import split_settings
from rotenv.envs.source import SourceView, check_rotation_action, rotation_action_space
from rotenv.errors import InvalidActionError, InvalidConfigError, UnknownNameError
from rotenv.evaluation.evaluator import ObjectLabels
from rotenv.observation import ObjectTruth
from rotenv.pipeline.pipeline import Pipeline
from rotenv.protocols.base import CONTROLS, CameraMotion, RotationProtocol
from rotenv.registry import ROTATION_PROTOCOLS
from rotenv.sim import robot
from rotenv.sim.render import RenderConfig
from rotenv.sim.scene import Scene, SceneSpec, build_scene, load_scene_spec

#: world gravity (unit, z up)
G_WORLD = np.array([0.0, 0.0, -1.0])


def check_joints(q, what: str = "action") -> np.ndarray:
    """The 7 arm joint positions (rad) as float64 (7,), within the Panda's limits; :class:`InvalidActionError`
    naming the joint otherwise."""
    q = as_finite_vector(q, 7, what, f"arm joint positions in radians ({', '.join(robot.ARM_JOINTS)})")
    lim = robot.JOINT_LIMITS_RAD
    bad = np.flatnonzero((q < lim[:, 0] - 1e-6) | (q > lim[:, 1] + 1e-6))
    if len(bad):
        j = bad[0]
        raise InvalidActionError(f"{what}: joint {j + 1} = {q[j]:.4f} rad is outside its limits "
                                 f"[{lim[j, 0]}, {lim[j, 1]}] rad (franka_description)")
    return q


class SimulatedScene:
    """The view source of the Franka env: a scene built per episode and a rotation protocol applied to it.

    ``reset(options={"arm_qpos": q})`` takes the reference view from another arm pose (7 joint positions, rad).
    ``reset`` info: ``settled``, ``settle_time_s``; step info: the protocol's own keys (robot mode: how the
    arm move went). ``obs["gravity"]`` is the simulator's true gravity (a perfect accelerometer).
    """

    reset_timing = "build_and_settle"

    def __init__(self, spec: SceneSpec, render: RenderConfig, protocol: RotationProtocol, control: str) -> None:
        self.spec = spec
        self.render = render
        self.protocol = protocol
        self.control = control
        self.n_slots = spec.num_objects[1]
        self.image_size = (render.width, render.height)
        self._scene: Scene | None = None

    @property
    def scene(self) -> Scene:
        if self._scene is None:
            raise InvalidConfigError("the simulated scene is built by reset(); call reset() first")
        return self._scene

    @property
    def intrinsics(self) -> Intrinsics | None:
        return self.protocol.intrinsics

    @property
    def n_objects(self) -> int:
        return len(self.scene.objects)

    @property
    def labels(self) -> ObjectLabels:
        objs = self.scene.objects
        return ObjectLabels(tuple(a.name for a in objs), tuple(a.kind for a in objs), tuple(a.symmetry for a in objs))

    def check_gravity(self, needs: str, cue: str) -> None:
        if needs == "measured":
            raise InvalidConfigError(f"gravity={cue!r} needs a measured gravity (an IMU), which a simulated scene does "
                                     "not have; its truth is gravity='gt', an estimate gravity='plane'")

    def action_space(self, max_rotation_rad: np.ndarray) -> gym.spaces.Box:
        if self.control == "joints":  # the 7 arm joint positions (rad), within the Panda's limits
            lim = robot.JOINT_LIMITS_RAD
            return gym.spaces.Box(lim[:, 0].astype(np.float32), lim[:, 1].astype(np.float32), dtype=np.float32)
        return rotation_action_space(max_rotation_rad)

    def check_action(self, action, max_rotation_rad: np.ndarray) -> np.ndarray:
        if self.control == "joints":
            return check_joints(action)
        return check_rotation_action(action, max_rotation_rad)

    def reset(self, rng: np.random.Generator, options: dict | None) -> tuple[CameraMotion, dict[str, Any]]:
        self._scene = sc = build_scene(self.spec, rng)
        arm_q = (options or {}).get("arm_qpos")
        if arm_q is not None:  # the reference view from another arm pose (e.g. a trajectory's first frame)
            arm_q = check_joints(arm_q, "options['arm_qpos']")
        return self.protocol.reset(sc, arm_q), {"settled": sc.settled, "settle_time_s": sc.settle_time_s}

    def apply(self, action: np.ndarray) -> CameraMotion:
        return self.protocol.apply(action)

    def truth(self, R_wc: np.ndarray, p_wc: np.ndarray) -> tuple[ObjectTruth, ...]:
        """Every object's ground truth in the camera frame of pose (R_wc, p_wc)."""
        sc = self.scene
        out = []
        for i, a in enumerate(sc.objects):
            R_wo, p_wo = sc.object_pose_world(i)
            out.append(ObjectTruth(a.name, a.kind, a.symmetry, a.canonical_mesh, a.scale_m,
                                   R_wc.T @ R_wo, R_wc.T @ (p_wo - p_wc)))
        return tuple(out)

    def observe(self, motion: CameraMotion) -> SourceView:
        frame, valid_px = self.protocol.observe()
        return SourceView(frame, valid_px, self.truth(motion.R_world_cam, motion.p_world_cam),
                          motion.R_world_cam.T @ G_WORLD)

    def step_info(self, motion: CameraMotion) -> dict[str, Any]:
        return dict(motion.info)

    def observed_gravity(self, view: SourceView, cue_cam: np.ndarray) -> np.ndarray:
        return view.gravity_true_cam

    def close(self) -> None:
        self.protocol.close()


#: the Franka env's own keyword arguments (the rest are the settings of every env, rotenv.envs.settings)
FRANKA_KWARGS = ("scene", "num_objects", "rotation_mode", "rotation_kwargs", "control", "render_profile")


def make_franka_env(scene: str = "tabletop", num_objects: int | list[int] | None = None, rotation_mode: str = "camera",
                    rotation_kwargs: dict | None = None, control: str = "camera", render_profile: str = "fast",
                    **settings) -> RotationEnv:
    """``rotenv/FrankaWristRotation-v0``: a :class:`RotationEnv` over a :class:`SimulatedScene`.

    ``scene``: a name under ``scenes/`` or a path; ``num_objects``: an int or ``[min, max]`` (default the
    scene's); ``rotation_mode``: a registered rotation protocol for simulated scenes, with ``rotation_kwargs``
    its options (``rotenv list``); ``control``: ``camera`` (actions are rotations) or ``joints`` (the arm's 7
    joint positions); ``render_profile``: ``fast`` or ``quality``. ``settings``: the pipeline and env settings
    every rotation env takes (:mod:`rotenv.envs.settings`; ``docs/env.md``).
    """
    entry = ROTATION_PROTOCOLS.entry(rotation_mode)  # an unknown rotation_mode lists the known ones
    if control not in CONTROLS:
        raise UnknownNameError("control", control, CONTROLS)
    pipeline_config, env_settings = split_settings(settings, FRANKA_KWARGS)
    spec = load_scene_spec(scene, num_objects)
    render = RenderConfig(width=env_settings.width, height=env_settings.height, profile=render_profile)
    protocol = ROTATION_PROTOCOLS.make(rotation_mode, context={"render": render, "control": control},
                                       **dict(rotation_kwargs or {}))
    if getattr(protocol, "subject", "scene") != "scene":
        protocol.close()
        scene_modes = [n for n in ROTATION_PROTOCOLS.names() if n != rotation_mode]
        raise InvalidConfigError(f"rotation_mode={rotation_mode!r} rotates {protocol.subject}s, not simulated scenes "
                                 f"({entry.target}); the Franka env takes one of {scene_modes}")
    source = SimulatedScene(spec, render, protocol, control)
    try:
        return RotationEnv(source, Pipeline(pipeline_config), env_settings, source_settings={
            "source": "simulation", "rotation_mode": rotation_mode, "rotation_kwargs": dict(rotation_kwargs or {}),
            "render_profile": render_profile})
    except BaseException:
        source.close()
        raise


make_franka_env.metadata = RotationEnv.metadata


__all__ = ["FRANKA_KWARGS", "G_WORLD", "SimulatedScene", "check_joints", "make_franka_env"]
