"""rotenv's errors: one root, :class:`RotenvError`, and the families a user catches.

* :class:`RotenvInputError` (also a ``ValueError``): bad input from the user, which says what was given, what
  was expected and what exists; the CLI prints it as one line and exits with status 2. Its subclasses name the
  kind of input: :class:`InvalidConfigError` (a setting or option; :class:`UnknownNameError` for a name that is
  not registered), :class:`InvalidActionError`, :class:`InvalidSceneError`, :class:`InvalidOutputError`, and
  the file-format errors of :mod:`rotenv.io`.
* :class:`MissingDependencyError` (also an ``ImportError``): an optional dependency, a model's weights
  (:class:`MissingWeightsError`) or hardware (:class:`NeedsCudaError`) that is not here; says what to install.
* :class:`TransportError`: a served component could not be reached or did not answer in the wire format.
* :class:`ModelError` (also a ``RuntimeError``): a component failed on its input (the object, or the view's
  gravity cue, becomes invalid; the episode goes on): :class:`ReconstructionFailed`, :class:`RemoteError`.
* :class:`UsageError`: rotenv used in an order it does not support (:class:`ResetNeeded`: an env before
  ``reset()``).

Every rotenv exception pickles, whatever its constructor takes (sweep workers send them to the parent).
"""
from __future__ import annotations

from collections.abc import Iterable


def _rebuild(cls: type, args: tuple, state: dict) -> BaseException:
    err = cls.__new__(cls)
    err.args = args
    err.__dict__.update(state)
    return err


class RotenvError(Exception):
    """The root of every error rotenv raises."""

    def __reduce__(self):
        # BaseException pickles as cls(*args), which fails for subclasses whose __init__ takes other arguments
        return _rebuild, (type(self), self.args, dict(self.__dict__))


class RotenvInputError(RotenvError, ValueError):
    """Bad input from the user (a ValueError subclass, so ``except ValueError`` catches it)."""


class InvalidConfigError(RotenvInputError):
    """A setting or a component's option that cannot be used."""


class UnknownNameError(InvalidConfigError):
    """A name that is not registered (a component, a scene, a reward, ...); lists the known ones."""

    def __init__(self, family: str, given: str, known: Iterable[str], hint: str = "", plural: str = "") -> None:
        known = sorted(known)
        plural = plural or (family if family.endswith("s") else f"{family}s")
        msg = f"unknown {family} {given!r}; known {plural}: {', '.join(known) if known else '(none)'}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)
        self.family, self.given, self.known = family, given, known


class InvalidActionError(RotenvInputError):
    """An action (or a joint vector) that is not finite, has the wrong shape or lies outside the bounds."""


class InvalidSceneError(RotenvInputError):
    """A scene or object-set definition that cannot be built."""


class InvalidOutputError(RotenvInputError):
    """An output path that cannot be used (a file where a folder is expected, an input folder, ...)."""


class MissingDependencyError(RotenvInputError, ImportError):
    """A registered component whose optional dependencies are not installed; says what to pip install (an
    ImportError, and a user-input error: the CLI prints it as one line)."""


class MissingWeightsError(MissingDependencyError):
    """A model's weights (a hub id not in the local cache, a checkpoint path that does not exist); the message
    names the model id, the extra to install and the path or environment variable expected."""


class NeedsCudaError(MissingDependencyError):
    """A model that runs on CUDA only, asked for on a machine without it."""


class TransportError(RotenvError, RuntimeError):
    """A served component could not be reached or did not answer with a valid ``rotenv-http/1`` message (a
    resumed sweep runs such views again)."""


class ModelError(RotenvError, RuntimeError):
    """A component failed on its input; the object (or the view's gravity cue) becomes invalid with the reason."""


class ReconstructionFailed(ModelError):
    """A reconstructor could not produce a usable result for one object (the object becomes invalid)."""


class RemoteError(ModelError):
    """The served component itself failed (its exception, as the server reports it)."""


class NothingMeasuredError(RotenvError, RuntimeError):
    """A run that measured nothing: no (object, view) pair of it is valid. The message gives the reasons (a
    server out of reach, failed reconstructions, the visibility filter); ``paths`` holds what it wrote (its
    records and summary), so a resumed run can pick up where it stands."""

    def __init__(self, message: str, paths: dict | None = None) -> None:
        super().__init__(message)
        self.paths = dict(paths or {})


class UsageError(RotenvError, RuntimeError):
    """rotenv used in an order it does not support: a component after ``close()``, a renderer in a forked
    process, a sweep worker whose script does not guard its entry point."""


class ResetNeeded(UsageError):
    """An env was used before ``reset()``."""


def import_open3d(needed_by: str):
    """open3d, imported where it is used (so the rest of rotenv works without it), else an ImportError
    saying who needs it and how to install it (open3d's wheel also needs the system library libusb)."""
    try:
        import open3d
    except (ImportError, OSError) as e:  # OSError: libusb-1.0.so.0 missing
        raise MissingDependencyError(f"{needed_by} needs open3d: pip install open3d; on Debian it also needs the system "
                          f"library libusb-1.0-0 (apt-get install libusb-1.0-0). ({e})") from e
    return open3d
