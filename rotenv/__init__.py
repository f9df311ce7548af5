"""rotenv: stress-test single-view 3D reconstruction under robot wrist-camera rotation.

Importing rotenv registers ``rotenv/FrankaWristRotation-v0`` with Gymnasium, and, where ``MUJOCO_GL`` is
unset and there is no display, picks a headless OpenGL backend for MuJoCo (EGL, else OSMesa) before any
rotenv module imports MuJoCo: see :mod:`rotenv.gl_backend`.
"""
from rotenv import gl_backend as _gl_backend

_gl_backend.configure()  # first: MuJoCo reads MUJOCO_GL once, when it is imported

from gymnasium.envs.registration import register, registry  # noqa: E402

__version__ = "0.1.0"
ENV_ID = "rotenv/FrankaWristRotation-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="rotenv.env:FrankaWristRotationEnv", max_episode_steps=200)
