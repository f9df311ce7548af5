"""rotenv: stress-test single-view 3D reconstruction under robot wrist-camera rotation.

Importing rotenv registers two Gymnasium ids, both a :class:`~rotenv.envs.rotation_env.RotationEnv`:
``rotenv/FrankaWristRotation-v0`` (a simulated Franka scene, :func:`rotenv.envs.franka.make_franka_env`) and
``rotenv/RecordedFrames-v0`` (a folder of recorded RGB-D frames, ``frames=DIR``,
:func:`rotenv.envs.frames.make_frames_env`). Where ``MUJOCO_GL`` is unset and there is no display, it first picks
a headless OpenGL backend for MuJoCo (EGL, else OSMesa) before any rotenv module imports MuJoCo: see
:mod:`rotenv.sim.gl_backend`. The layers and where a new component goes: ``docs/architecture.md``.
"""
# rotenv.agents, rotenv.robots and rotenv.scenes live in the repository's agents/, robots/ and scenes/ folders;
# the editable install links them into a package tree on sys.path. Extending __path__ with every rotenv/ portion
# on sys.path (the link tree's, and the source folder where Python started in the repository root) lets those
# subpackages import from the link tree wherever Python started. The link tree holds links to the files that
# existed at install time; a module added since (a `git pull` without reinstalling) exists only in the source
# folder. Searched first, the source folder (where this file's link points) serves every module of rotenv/ as it
# is now; the link tree still serves agents/, robots/ and scenes/.
import os as _os
import pkgutil as _pkgutil

__path__ = _pkgutil.extend_path(__path__, __name__)
_source = _os.path.dirname(_os.path.realpath(__file__))
__path__ = [_source] + [p for p in __path__ if p != _source]
del _os, _pkgutil, _source

from rotenv.sim import gl_backend as _gl_backend  # noqa: E402

_gl_backend.configure()  # first: MuJoCo reads MUJOCO_GL once, when it is imported

from gymnasium.envs.registration import register, registry  # noqa: E402

__version__ = "0.1.0"
ENV_ID = "rotenv/FrankaWristRotation-v0"
FRAMES_ENV_ID = "rotenv/RecordedFrames-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="rotenv.envs.franka:make_franka_env", max_episode_steps=200)
if FRAMES_ENV_ID not in registry:
    register(id=FRAMES_ENV_ID, entry_point="rotenv.envs.frames:make_frames_env", max_episode_steps=200)
