"""Helpers the test modules share: ``from helpers import make_env, axis_action, SMALL``.

A plain module, not ``conftest.py``: pytest imports conftest files itself, and under
``--import-mode=importlib`` by a name of its own, so ``from conftest import ...`` either fails there or runs
conftest.py a second time as another module. This module is found in every import mode through pyproject's
``pythonpath = ["tests"]``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

import rotenv  # registers the env id

if TYPE_CHECKING:
    from rotenv.envs.rotation_env import RotationEnv

#: a small test resolution (pixels)
SMALL = dict(width=320, height=240)


def make_env(**kw) -> RotationEnv:
    """An unwrapped env at the small test resolution (no TimeLimit wrapper in the way)."""
    return gym.make(rotenv.ENV_ID, **{**SMALL, **kw}).unwrapped


def axis_action(axis: str, angle_deg: float) -> np.ndarray:
    """The action (3,) rad that rotates the camera by ``angle_deg`` about one axis ("roll", "pitch", "yaw")."""
    a = np.zeros(3)
    a[("roll", "pitch", "yaw").index(axis)] = np.radians(angle_deg)
    return a
