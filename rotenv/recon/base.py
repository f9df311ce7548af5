"""Reconstructor and pose-stage protocols and the result they exchange.

A reconstructor sees one view as an :class:`~rotenv.observation.Observation` (RGB, instance masks, point map,
intrinsics) and returns, per object, a canonical mesh (canonical frame: bbox-centred, +Z upright, inside
[-0.5, 0.5]^3) and a camera-space layout ``(R, t, s)`` with ``X = s * R @ C + t`` (OpenCV camera frame,
metres). See ``docs/models.md`` for how to plug in a model of your own.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import trimesh

from rotenv import so3
from rotenv.errors import ReconstructionFailed
from rotenv.observation import Observation


@dataclass(frozen=True)
class ObjectRecon:
    canonical_mesh: trimesh.Trimesh
    R: np.ndarray  # (3, 3) camera <- canonical
    t: np.ndarray  # (3,) metres
    s: float       # metres (largest extent)

    def check(self) -> "ObjectRecon":
        """Raise :class:`ReconstructionFailed` on NaN, non-rotation R, non-positive scale or empty mesh."""
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64)
        if R.shape != (3, 3) or t.shape != (3,):
            raise ReconstructionFailed(f"layout shapes R {R.shape}, t {t.shape}; expected (3, 3) and (3,)")
        if not (np.isfinite(R).all() and np.isfinite(t).all() and np.isfinite(self.s)):
            raise ReconstructionFailed("layout contains NaN or inf")
        if not self.s > 0:
            raise ReconstructionFailed(f"scale {self.s} is not positive")
        if not so3.is_rotation(R):
            raise ReconstructionFailed("layout R is not a rotation matrix")
        mesh = self.canonical_mesh
        if mesh is None or len(mesh.faces) == 0 or not np.isfinite(mesh.vertices).all():
            raise ReconstructionFailed("canonical mesh is empty or not finite")
        return self

    def mesh_in_camera(self, R: np.ndarray | None = None) -> trimesh.Trimesh:
        """The mesh placed in the camera frame (with an optional replacement rotation, e.g. GAR's)."""
        R = self.R if R is None else R
        T = np.eye(4)
        T[:3, :3] = self.s * R
        T[:3, 3] = self.t
        return self.canonical_mesh.copy().apply_transform(T)


class Reconstructor(Protocol):
    """Per object: ``reconstruct(observation, i) -> ObjectRecon`` for object index ``i`` (instance id
    ``i + 1``), raising :class:`ReconstructionFailed` (or any exception: the pipeline marks only that object
    invalid) when it cannot.

    Optional, found by the pipeline when present:

    * ``reconstruct_view(observation, indices) -> Mapping[int, ObjectRecon | Exception]``: all requested
      objects of a view in one call (GPU models batch them); an index missing from the result, or mapped to
      an exception, marks that object invalid. Used instead of ``reconstruct`` when defined.
    * ``close()``: release models, processes, GPU memory; the env's ``close()`` calls it.
    * ``uses_privileged = True``: the component reads the simulator's truth; it is then called with the
      keyword ``privileged=`` (:class:`~rotenv.observation.Privileged`). Components without it get none.
    """

    name: str

    def reconstruct(self, observation: Observation, i: int) -> ObjectRecon:
        ...


@runtime_checkable
class BatchedReconstructor(Protocol):
    def reconstruct_view(self, observation: Observation,
                         indices: Sequence[int]) -> Mapping[int, "ObjectRecon | Exception"]:
        ...


class PoseStage(Protocol):
    """Second stage: ``refine(observation, i, stage1) -> ObjectRecon`` re-estimates the camera-space pose of
    object ``i`` from the view (RGB, depth, mask, point map), keeping ``stage1``'s canonical mesh and scale.
    ``close()`` and ``uses_privileged`` as for :class:`Reconstructor`."""

    name: str

    def refine(self, observation: Observation, i: int, stage1: ObjectRecon) -> ObjectRecon:
        ...


__all__ = ["BatchedReconstructor", "ObjectRecon", "PoseStage", "Reconstructor"]
