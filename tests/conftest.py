"""Suite-wide set-up. The shared helpers (make_env, axis_action, SMALL) are in tests/helpers.py, importable in
every import mode through pyproject's ``pythonpath = ["tests"]``."""
import os

from rotenv.sim import gl_backend

# The suite renders headless whatever the caller's MUJOCO_GL (glfw, unset, a stray PYOPENGL_PLATFORM):
# set before anything imports MuJoCo, and inherited by the subprocesses the tests start.
os.environ.update(gl_backend.headless_environ())
