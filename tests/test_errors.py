"""rotenv's errors: one root, and every exception class rotenv defines pickles (sweep workers send them to the
parent process) whatever its constructor takes."""
from __future__ import annotations

import importlib
import inspect
import pickle
import pkgutil

import pytest

import rotenv
import rotenv.agents
from rotenv import errors
from rotenv.errors import RotenvError


def _exception_classes() -> list[type]:
    found = {}
    for pkg in (rotenv, rotenv.agents):
        for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            mod = importlib.import_module(m.name)
            for _, obj in inspect.getmembers(mod, inspect.isclass):
                if issubclass(obj, BaseException) and obj.__module__.startswith("rotenv"):
                    found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return [found[k] for k in sorted(found)]


CLASSES = _exception_classes()


def _instance(cls: type) -> BaseException:
    """An instance built from the constructor's own parameters (strings, a list for ``known``)."""
    init = next(c.__init__ for c in cls.__mro__ if "__init__" in vars(c))
    if init in (Exception.__init__, BaseException.__init__):
        return cls("what went wrong")
    params = [p for p in list(inspect.signature(init).parameters.values())[1:]
              if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty]
    return cls(*[["a", "b"] if p.name == "known" else f"<{p.name}>" for p in params])


def test_every_rotenv_exception_has_the_one_root():
    assert len(CLASSES) >= 20  # the walk found the package's errors (not an empty list that passes anything)
    stray = [c.__qualname__ for c in CLASSES if not issubclass(c, RotenvError)]
    assert not stray, f"exception classes outside rotenv.errors.RotenvError: {stray}"


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__qualname__)
def test_every_rotenv_exception_pickles(cls):
    err = _instance(cls)
    err.note = "extra state"
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls and str(back) == str(err) and back.args == err.args
    assert back.__dict__ == err.__dict__


def test_unknown_name_error_keeps_what_it_names_across_a_pickle():
    err = errors.UnknownNameError("reconstructor", "sam4d", ["oracle", "geometric"], "a hint")
    back = pickle.loads(pickle.dumps(err))
    assert (back.family, back.given, back.known) == ("reconstructor", "sam4d", ["geometric", "oracle"])
    assert "known reconstructors: geometric, oracle (a hint)" in str(back)


def test_the_families_a_user_catches():
    assert issubclass(errors.RotenvInputError, ValueError) and issubclass(errors.InvalidConfigError, errors.RotenvInputError)
    assert issubclass(errors.UnknownNameError, errors.InvalidConfigError)
    assert issubclass(errors.MissingDependencyError, ImportError) and issubclass(errors.MissingWeightsError,
                                                                                   errors.MissingDependencyError)
    assert issubclass(errors.TransportError, RotenvError) and not issubclass(errors.TransportError, errors.ModelError)
    assert issubclass(errors.ReconstructionFailed, errors.ModelError) and issubclass(errors.ModelError, RuntimeError)
    assert issubclass(errors.ResetNeeded, errors.UsageError)
