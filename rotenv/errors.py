"""User-facing errors: every one is a ``ValueError`` that says what was given, what was expected and
what exists."""
from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import TypeVar

import numpy as np

_C = TypeVar("_C")


class RotenvInputError(ValueError):
    """Bad input from the user (a ValueError subclass, so ``except ValueError`` catches it)."""


class UnknownNameError(RotenvInputError):
    def __init__(self, family: str, given: str, known: Iterable[str], hint: str = "") -> None:
        known = sorted(known)
        msg = f"unknown {family} {given!r}; known {family}s: {', '.join(known) if known else '(none)'}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)
        self.family, self.given, self.known = family, given, known


class InvalidActionError(RotenvInputError):
    pass


class InvalidSceneError(RotenvInputError):
    pass


class InvalidConfigError(RotenvInputError):
    pass


def as_finite_vector(x, n: int, what: str, expected: str) -> np.ndarray:
    """``x`` as a finite float64 (n,) array, else :class:`InvalidActionError` saying what was given and what
    was expected (``expected`` e.g. "(roll, pitch, yaw) in radians")."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InvalidActionError(f"{what} {x!r} is not numeric; expected {n} floats: {expected}") from e
    if a.shape != (n,):
        raise InvalidActionError(f"{what} has shape {a.shape}; expected ({n},) = {expected}")
    if not np.isfinite(a).all():
        raise InvalidActionError(f"{what} {a.tolist()} contains NaN or inf; expected finite values: {expected}")
    return a


def config_from_kwargs(cls: type[_C], kwargs: Mapping, what: str, exclude: Iterable[str] = ()) -> _C:
    """``cls(**kwargs)`` for a config dataclass, else :class:`InvalidConfigError` naming ``what`` (e.g.
    "gar_kwargs"), what was given and the allowed keys: unknown keys, wrong types and values that the
    dataclass rejects all end up here. ``exclude``: fields that are not settings (e.g. ``name``)."""
    allowed = sorted(f.name for f in dataclasses.fields(cls) if f.name not in set(exclude))
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise InvalidConfigError(f"{what}: unknown keys {unknown}; allowed keys ({cls.__name__}): {allowed}")
    try:
        return cls(**kwargs)
    except InvalidConfigError as e:
        raise InvalidConfigError(f"{what}: {e}") from None
    except (TypeError, ValueError) as e:
        raise InvalidConfigError(f"{what} {dict(kwargs)!r}: {e}; allowed keys ({cls.__name__}): {allowed}") from e


def import_open3d(needed_by: str):
    """open3d, imported where it is used (so the rest of rotenv works without it), else an ImportError
    saying who needs it and how to install it (open3d's wheel also needs the system library libusb)."""
    try:
        import open3d
    except (ImportError, OSError) as e:  # OSError: libusb-1.0.so.0 missing
        raise ImportError(f"{needed_by} needs open3d: pip install open3d; on Debian it also needs the system "
                          f"library libusb-1.0-0 (apt-get install libusb-1.0-0). ({e})") from e
    return open3d
