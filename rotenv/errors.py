"""User-facing errors: every one is a ``ValueError`` that says what was given, what was expected and
what exists."""
from __future__ import annotations

from collections.abc import Iterable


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
