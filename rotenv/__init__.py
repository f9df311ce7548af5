"""rotenv: stress-test single-view 3D reconstruction under robot wrist-camera rotation.

Importing rotenv registers ``rotenv/FrankaWristRotation-v0`` with Gymnasium.
"""
from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"
ENV_ID = "rotenv/FrankaWristRotation-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="rotenv.env:FrankaWristRotationEnv", max_episode_steps=200)
