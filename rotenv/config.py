"""Checking what users pass: one system for every setting.

:func:`config_from_kwargs` builds a frozen config dataclass from a mapping of options (a component's
``*_kwargs``, an env's settings), checking each value against the field's annotation before the dataclass's
own ``__post_init__`` sees it; :func:`as_finite_vector` checks an array argument. Errors are
:class:`~rotenv.errors.InvalidConfigError` / :class:`~rotenv.errors.InvalidActionError` saying what was given,
what was expected and which keys exist.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import types
import typing
from collections.abc import Iterable, Mapping
from typing import TypeVar

import numpy as np

from rotenv.errors import InvalidActionError, InvalidConfigError, RotenvError

_C = TypeVar("_C")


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


def _type_name(hint) -> str:
    """``hint`` in words, for messages: ``float`` -> "a number (float)", ``int | None`` -> "an integer (int)
    or None", ``tuple[float, float, float]`` -> "a list of 3 numbers (float)"."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        parts = [_type_name(a) for a in args if a is not type(None)]
        return " or ".join(parts) + (" or None" if type(None) in args else "")
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (tuple, list) or hint in (tuple, list):
        if origin is tuple and args and args[-1] is not Ellipsis and len(set(args)) == 1:
            return f"a list of {len(args)} {_plural(args[0])}"
        if args:
            return f"a list of {_plural(args[0])}"
        return "a list"
    return _NAMES.get(hint, getattr(hint, "__name__", str(hint)))


_NAMES = {float: "a number (float)", int: "an integer (int)", bool: "true or false (bool)", str: "a string (str)",
          dict: "an object (dict)"}
_PLURALS = {float: "numbers (float)", int: "integers (int)", bool: "booleans (bool)", str: "strings (str)"}


def _plural(hint) -> str:
    return _PLURALS.get(hint, _type_name(hint))


def is_int(v) -> bool:
    """An integer (Python or NumPy), not a bool."""
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def is_finite_number(v) -> bool:
    """A finite real number (Python or NumPy int or float), not a bool."""
    return (is_int(v) or isinstance(v, (float, np.floating))) and math.isfinite(float(v))


def check_number(x, what: str) -> float:
    """``x`` as a float, else :class:`InvalidConfigError` naming ``what``."""
    if not is_finite_number(x):
        raise InvalidConfigError(f"{what}: expected a finite number, got {x!r}")
    return float(x)


def check_int(x, what: str) -> int:
    """``x`` as an int, else :class:`InvalidConfigError` naming ``what``."""
    if not is_int(x):
        raise InvalidConfigError(f"{what}: expected an integer, got {x!r}")
    return int(x)


def check_list(x, what: str) -> tuple:
    """``x`` (a list, tuple or array; not a string or a mapping) as a tuple, else :class:`InvalidConfigError`."""
    if isinstance(x, (str, bytes, Mapping)) or not hasattr(x, "__iter__"):
        raise InvalidConfigError(f"{what}: expected a list, got {x!r}")
    return tuple(x)


def _value_matches(value, hint, default=dataclasses.MISSING) -> bool | None:
    """Whether ``value`` fits the annotation ``hint``; None when the annotation is not one this checks
    (the dataclass's own validation then decides). ``default`` (the field's default) gives the length and
    element types of a bare ``tuple`` / ``list`` annotation."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is typing.Any:
        return None
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return type(None) in args
        results = [_value_matches(value, a) for a in args if a is not type(None)]
        if any(r is True for r in results):
            return True
        return False if all(r is False for r in results) else None
    if hint is type(None):
        return value is None
    if origin is typing.Literal:
        return value in args
    if hint is float:
        return is_int(value) or (isinstance(value, (float, np.floating)))
    if hint is int:
        return is_int(value)
    if hint is bool:
        return isinstance(value, (bool, np.bool_))
    if hint is str:
        return isinstance(value, str)
    if hint is dict or origin is dict:
        return isinstance(value, Mapping)
    if origin in (tuple, list) or hint in (tuple, list):
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (tuple, list, np.ndarray)):
            # a variadic sequence of strings also takes one string (one element), as its dataclasses do
            return isinstance(value, str) and origin is tuple and args[-1:] == (Ellipsis,) and args[0] is str
        items = list(value)
        if origin is tuple and args and args[-1] is not Ellipsis:  # fixed length: tuple[float, float, float]
            return len(items) == len(args) and all(_value_matches(x, a) is not False for x, a in zip(items, args))
        if args:  # tuple[X, ...] / list[X]: any length
            return all(_value_matches(x, args[0]) is not False for x in items)
        if isinstance(default, (tuple, list)):  # bare tuple: the default tells the length and element types
            return len(items) == len(default) and all(
                _value_matches(x, type(d)) is not False for x, d in zip(items, default))
        return True
    return None


def _hint_text(hint, default) -> str:
    text = _type_name(hint)
    if (hint in (tuple, list)) and isinstance(default, (tuple, list)):
        kinds = {type(d) for d in default}
        text = f"a list of {len(default)} " + (_plural(kinds.pop()) if len(kinds) == 1 else "values")
    return text


def _describe(value) -> str:
    return f"{value!r} ({type(value).__name__})"


def _annotation(hint) -> str:
    """``float``, ``int | None``, ``tuple[float, float, float]``: an annotation as it is written."""
    if isinstance(hint, type) and not typing.get_args(hint):
        return hint.__name__
    return str(hint).replace("typing.", "").replace("NoneType", "None")


def _field_default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _fields_text(cls, names: list[str], hints: Mapping) -> str:
    """``alpha (float, default 0.5), seed (int, default 0)``: the allowed keys with their types and defaults."""
    if not names:
        return "none (it takes no options)"
    fields = {f.name: f for f in dataclasses.fields(cls)}
    parts = []
    for n in names:
        default = _field_default(fields[n])
        bits = ([_annotation(hints[n])] if n in hints else []) + (
            [f"default {default!r}"] if default is not dataclasses.MISSING else [])
        parts.append(f"{n} ({', '.join(bits)})" if bits else n)
    return ", ".join(parts)


def config_from_kwargs(cls: type[_C], kwargs: Mapping, what: str, exclude: Iterable[str] = ()) -> _C:
    """``cls(**kwargs)`` for a config dataclass, else :class:`InvalidConfigError` naming ``what`` (e.g.
    "gar_kwargs"), what was given and the allowed keys: unknown keys, wrong types and values that the
    dataclass rejects all end up here. ``exclude``: fields that are not settings (e.g. ``name``).

    Each given value is checked against its field's annotation (``typing.get_type_hints``, so string
    annotations work) before the dataclass sees it: a ``float`` field takes an int or a float (not a str or
    a bool), an ``int`` field an int only, a ``bool`` field a bool, a ``str`` field a str, ``tuple[float,
    float, float]`` a list or tuple of 3 numbers, ``tuple[X, ...]`` one of any length, a bare ``tuple`` one
    as long as the field's default, ``X | None`` also None. Annotations it does not know are left to the
    dataclass's own validation."""
    allowed = sorted(f.name for f in dataclasses.fields(cls) if f.name not in set(exclude))
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001  (an annotation that does not resolve: check no types)
        hints = {}
    if not isinstance(kwargs, Mapping):
        raise InvalidConfigError(f"{what}: expected an object of settings like {{\"{allowed[0] if allowed else 'key'}\": "
                                 f"...}}, got {_describe(kwargs)}; allowed keys ({cls.__name__}): "
                                 f"{_fields_text(cls, allowed, hints)}")
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise InvalidConfigError(f"{what}: unknown keys {unknown}; allowed keys ({cls.__name__}): "
                                 f"{_fields_text(cls, allowed, hints)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name, value in kwargs.items():
        if name not in hints:
            continue
        default = _field_default(fields[name])
        if _value_matches(value, hints[name], default) is False:
            raise InvalidConfigError(f"{what}: {name}: expected {_hint_text(hints[name], default)}, got "
                                     f"{_describe(value)}; allowed keys ({cls.__name__}): "
                                     f"{_fields_text(cls, allowed, hints)}")
    try:
        return cls(**kwargs)
    except InvalidConfigError as e:
        raise prefixed(e, what) from None
    except (TypeError, ValueError) as e:
        raise InvalidConfigError(f"{what} {dict(kwargs)!r}: {e}; allowed keys ({cls.__name__}): "
                                 f"{_fields_text(cls, allowed, hints)}") from e




def prefixed(err: RotenvError, what: str) -> RotenvError:
    """A copy of ``err`` (same class, same attributes) whose message starts with ``what: ``."""
    out = copy.copy(err)
    out.args = (f"{what}: {err}",) + tuple(err.args[1:])
    return out


def options_config(cls: type[_C], config: _C | None, options: Mapping, what: str) -> _C:
    """A component's options: ``config`` (an instance of the options dataclass ``cls``) or the keyword
    ``options`` (its fields, checked by :func:`config_from_kwargs`), not both."""
    if config is not None and options:
        raise InvalidConfigError(f"{what}: give a {cls.__name__} or keyword options {sorted(options)}, not both")
    if config is None:
        return config_from_kwargs(cls, options, what)
    if not isinstance(config, cls):
        raise InvalidConfigError(f"{what}: expected a {cls.__name__}, got {type(config).__name__}")
    return config
