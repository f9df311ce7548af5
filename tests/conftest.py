import os

from rotenv import gl_backend

# The suite renders headless whatever the caller's MUJOCO_GL (glfw, unset, a stray PYOPENGL_PLATFORM):
# set before anything imports MuJoCo, and inherited by the subprocesses the tests start.
os.environ.update(gl_backend.headless_environ())

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import rotenv  # noqa: E402,F401  (registers the env id)

SMALL = dict(width=320, height=240)


def make_env(**kw):
    """An unwrapped env at a small test resolution (no TimeLimit wrapper in the way)."""
    return gym.make(rotenv.ENV_ID, **{**SMALL, **kw}).unwrapped


@pytest.fixture(scope="module")
def oracle_env():
    env = make_env(reconstructor="oracle", gar=False)
    env.reset(seed=3)
    yield env
    env.close()


def axis_action(axis: str, angle_deg: float) -> np.ndarray:
    a = np.zeros(3)
    a[("roll", "pitch", "yaw").index(axis)] = np.radians(angle_deg)
    return a
