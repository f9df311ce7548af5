"""Reconstructors and pose stages behind the plugin registry (:mod:`rotenv.registry`).

``make_reconstructor(name, **options)`` builds a registered reconstructor; unknown names list the known
ones. Add your own with :func:`register_reconstructor` (in-process) or an entry point in the group
``rotenv.reconstructors`` of your package (see ``docs/models.md``).
"""
from __future__ import annotations

from collections.abc import Callable

from rotenv.observation import ObjectTruth, Observation, PointMap, Privileged
from rotenv.recon.base import (BatchedReconstructor, ObjectRecon, PoseStage, ReconstructionFailed,
                               Reconstructor)
from rotenv.registry import POSE_STAGES, RECONSTRUCTORS


def register_reconstructor(name: str, factory: Callable[..., Reconstructor] | str, **meta) -> None:
    """Add a reconstructor factory (a class, a function, or ``"module:attr"``) under ``name``; ``meta`` as
    :meth:`rotenv.registry.Registry.register` (``summary``, ``requires``, ``install``, ``options``)."""
    RECONSTRUCTORS.register(name, factory, source=meta.pop("source", "user"), **meta)


def make_reconstructor(name: str, **kwargs) -> Reconstructor:
    return RECONSTRUCTORS.make(name, **kwargs)


def make_pose_stage(name: str, **kwargs) -> PoseStage:
    return POSE_STAGES.make(name, **kwargs)


__all__ = ["BatchedReconstructor", "ObjectRecon", "ObjectTruth", "Observation", "PointMap", "PoseStage",
           "Privileged", "ReconstructionFailed", "Reconstructor", "RECONSTRUCTORS", "POSE_STAGES",
           "make_pose_stage", "make_reconstructor", "register_reconstructor"]
