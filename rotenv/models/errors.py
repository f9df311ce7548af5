"""Errors of the model adapters: weights that are not here, hardware that is not here."""
from __future__ import annotations

from rotenv.registry import MissingDependencyError


class MissingWeightsError(MissingDependencyError):
    """A model's weights (a hub id not in the local cache, a checkpoint path that does not exist); the message
    names the model id, the extra to install and the path or environment variable expected."""


class NeedsCudaError(MissingDependencyError):
    """A model that runs on CUDA only, asked for on a machine without it."""


__all__ = ["MissingWeightsError", "NeedsCudaError"]
