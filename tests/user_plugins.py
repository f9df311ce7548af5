"""Components a user registers in-process (``RECONSTRUCTORS.register(name, Class)``), for sweeps whose spawned
workers must get the registration. A plain module (``from user_plugins import ...``), found through pyproject's
``pythonpath``."""
from __future__ import annotations


class GeometricCopy:
    """The geometric baseline under another name: a sweep of it equals the geometric one."""

    def __init__(self) -> None:
        from rotenv.registry import RECONSTRUCTORS

        self.inner = RECONSTRUCTORS.make("geometric")

    def reconstruct(self, observation, i):
        return self.inner.reconstruct(observation, i)
