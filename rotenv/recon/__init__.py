"""Reconstructors behind a registry: ``make_reconstructor(name, **kwargs)``; unknown names list the known."""
from __future__ import annotations

import dataclasses
from collections.abc import Callable

from rotenv.errors import InvalidConfigError, UnknownNameError, config_from_kwargs
from rotenv.recon.base import ObjectRecon, ObjectTruth, ReconInput, Reconstructor, ReconstructionFailed
from rotenv.recon.geometric import Geometric
from rotenv.recon.reference import Oracle, PriorBias

RECONSTRUCTORS: dict[str, Callable[..., Reconstructor]] = {
    "oracle": Oracle,
    "prior_bias": PriorBias,
    "geometric": Geometric,
}


def register_reconstructor(name: str, factory: Callable[..., Reconstructor]) -> None:
    """Add a reconstructor factory (e.g. an adapter for your own model) under ``name``."""
    RECONSTRUCTORS[name] = factory


def make_reconstructor(name: str, **kwargs) -> Reconstructor:
    if name not in RECONSTRUCTORS:
        raise UnknownNameError("reconstructor", name, RECONSTRUCTORS)
    factory = RECONSTRUCTORS[name]
    if dataclasses.is_dataclass(factory):
        return config_from_kwargs(factory, kwargs, f"reconstructor {name!r} reconstructor_kwargs", exclude=("name",))
    try:  # a plain factory function: its own checks
        return factory(**kwargs)
    except (TypeError, ValueError) as e:
        raise InvalidConfigError(f"reconstructor {name!r} with {kwargs}: {e}") from e


__all__ = ["ObjectRecon", "ObjectTruth", "ReconInput", "Reconstructor", "ReconstructionFailed",
           "RECONSTRUCTORS", "make_reconstructor", "register_reconstructor"]
