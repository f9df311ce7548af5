import os
import sys
from pathlib import Path

from rotenv import gl_backend

# The suite renders headless whatever the caller's MUJOCO_GL (glfw, unset, a stray PYOPENGL_PLATFORM):
# set before anything imports MuJoCo, and inherited by the subprocesses the tests start.
os.environ.update(gl_backend.headless_environ())

# The shared helpers live in tests/helpers.py. The default import mode ("prepend") puts this folder on
# sys.path when it imports this file; --import-mode=importlib does not, so do what pytest's
# `pythonpath = ["tests"]` setting would: conftest.py is imported before any test module in every mode.
_TESTS_DIR = str(Path(__file__).resolve().parent)
if _TESTS_DIR not in sys.path:
    sys.path.insert(0, _TESTS_DIR)

import pytest  # noqa: E402

from helpers import SMALL, axis_action, make_env  # noqa: E402,F401  (`from conftest import make_env` still works)


@pytest.fixture(scope="module")
def oracle_env():
    env = make_env(reconstructor="oracle", gar=False)
    env.reset(seed=3)
    yield env
    env.close()
