"""One registry for every plugin family: depth sources, reconstructors, pose stages, rotation protocols,
gravity cues and segmenters.

A family maps names to *lazy* factories (``"module:attr"`` strings, imported on first use, as trimesh's
engines). Every component, rotenv's own included, comes from one of two places: the entry points installed
packages declare, one group per family (:data:`ENTRY_POINT_GROUPS`; rotenv declares its built-ins in its own
``pyproject.toml`` the same way), or :meth:`Registry.register` in a running process::

    [project.entry-points."rotenv.reconstructors"]
    my_model = "my_package.rotenv_adapter:MyReconstructor"

What a component is, is read from its factory (a class or a function), one way for all:

* ``options``: a frozen dataclass whose fields are the component's options (a factory that is itself a
  dataclass is its own; otherwise they are the factory's keyword parameters);
* ``summary`` (default: the docstring's first sentence), ``requires`` (modules that must be importable,
  checked without importing them) and ``install`` (what brings them) for ``rotenv list``.

:meth:`Registry.make` is the one construction path: the user's options are checked against the options
dataclass (:func:`rotenv.config.config_from_kwargs`: names, types, values), then the factory is called as
``factory(**options, **context)``; ``context`` is what the caller supplies to every component of the family
(rotation protocols get ``render`` and ``control``). Unknown names raise
:class:`~rotenv.errors.UnknownNameError` listing the known ones; a component whose optional dependencies do not
import raises :class:`~rotenv.errors.MissingDependencyError` with the command that brings them.
"""
from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import importlib.util
import inspect
import textwrap
import typing
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from rotenv.config import config_from_kwargs, prefixed
from rotenv.errors import InvalidConfigError, MissingDependencyError, UnknownNameError, UsageError

#: entry-point group of each family
ENTRY_POINT_GROUPS = {
    "depth source": "rotenv.depth_sources",
    "reconstructor": "rotenv.reconstructors",
    "pose stage": "rotenv.pose_stages",
    "rotation protocol": "rotenv.rotation_protocols",
    "gravity cue": "rotenv.gravity_cues",
    "segmenter": "rotenv.segmenters",
}
#: the distribution whose entry points are rotenv's own built-ins
ROTENV_DIST = "rotenv"


@dataclass(frozen=True)
class Entry:
    """One registered component: the name users pass (``depth="sensor"``), the factory or ``"module:attr"``
    naming it (imported on first use), where it came from (``"rotenv"`` for the built-ins, else the
    distribution that declared it, or ``"user"`` for an in-process registration), and metadata given at
    registration that overrides the factory's own (``summary``, ``requires``, ``install``)."""

    name: str
    target: str | Callable[..., Any]
    source: str = ROTENV_DIST
    summary: str = ""
    requires: tuple[str, ...] = ()
    install: str = ""


def _resolve(target: str | Callable | type) -> Any:
    if not isinstance(target, str):
        return target
    module, _, attr = target.partition(":")
    obj = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


def _summary(factory) -> str:
    """The first sentence of a factory's own docstring ('' for none, or for a dataclass's generated one)."""
    doc = inspect.getdoc(factory) or ""
    if not doc or doc.startswith(f"{getattr(factory, '__name__', '')}("):
        return ""
    para = " ".join(doc.split("\n\n")[0].split())
    end = para.find(". ")
    return para if end < 0 else para[: end + 1]


def _signature_options(factory, context: tuple[str, ...]) -> tuple[type, bool]:
    """A frozen dataclass of ``factory``'s keyword parameters (its annotations and defaults; context parameters
    left out), and whether it also takes ``**kwargs`` (then options are passed on unchecked)."""
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return dataclasses.make_dataclass("Options", [], frozen=True), True
    target = factory.__init__ if inspect.isclass(factory) else factory
    try:
        hints = typing.get_type_hints(target)
    except Exception:  # noqa: BLE001 - an annotation that does not resolve: check no types
        hints = {}
    fields, var_kw = [], False
    for p in sig.parameters.values():
        if p.kind is p.VAR_KEYWORD:
            var_kw = True
        if p.kind not in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) or p.name in ("self",) + context:
            continue
        hint = hints.get(p.name, Any)
        fields.append((p.name, hint) if p.default is p.empty else (p.name, hint, dataclasses.field(default=p.default)))
    fields.sort(key=lambda f: len(f) == 3)  # parameters without a default first, as a dataclass needs
    name = f"{getattr(factory, '__name__', 'factory')}Options"
    return dataclasses.make_dataclass(name, fields, frozen=True), var_kw


class Registry:
    """Names -> lazy factories of one plugin family (``family`` e.g. ``"reconstructor"``): the components
    installed packages declare under the entry-point group ``group``, and in-process registrations.
    ``context``: the keyword arguments the caller of :meth:`make` supplies to every component of the family."""

    def __init__(self, family: str, group: str | None = None, context: tuple[str, ...] = ()) -> None:
        self.family = family
        self.group = group
        self.context = tuple(context)
        self._entries: dict[str, Entry] = {}
        self._scanned = group is None

    # -- registration
    def register(self, name: str, target: str | Callable[..., Any], *, summary: str = "",
                 requires: tuple[str, ...] = (), install: str = "", source: str = "user",
                 overwrite: bool = True) -> None:
        """Add (or, with ``overwrite``, replace) component ``name`` in this process. ``target`` is the factory or
        ``"module:attr"``; ``summary``, ``requires`` and ``install`` override the factory's own (:class:`Entry`).
        A sweep hands the registrations its env uses to its spawned workers by pickling them: a
        ``"module:attr"`` target, or a factory importable by name (defined at the top of a module or script);
        it refuses any other before it starts (:func:`rotenv.agents.sweep.check_registrations_reach_workers`)."""
        if not isinstance(name, str) or not name:
            raise InvalidConfigError(f"a {self.family} name must be a non-empty string, got {name!r}")
        self._scan_entry_points()
        if not overwrite and name in self._entries:
            raise InvalidConfigError(f"{self.family} {name!r} is registered already (by {self._entries[name].source})")
        self._entries[name] = Entry(name, target, source, summary, tuple(requires), install)

    def unregister(self, name: str) -> None:
        self._entries.pop(name, None)

    def _scan_entry_points(self) -> None:
        """Add the components installed packages declare (once; :meth:`rescan` looks again). rotenv's own keep
        their names; another package's entry of a name taken already is ignored with a warning."""
        if self._scanned:
            return
        self._scanned = True
        eps = sorted(importlib.metadata.entry_points(group=self.group),
                     key=lambda ep: getattr(getattr(ep, "dist", None), "name", "") != ROTENV_DIST)
        for ep in eps:
            dist = getattr(ep, "dist", None)
            source = getattr(dist, "name", None) or "an installed package"
            if ep.name in self._entries:
                if self._entries[ep.name].source != source:
                    warnings.warn(f"{source} declares {self.family} {ep.name!r} (entry point {ep.value!r}), but "
                                  f"{self._entries[ep.name].source} has that name already; keeping the latter",
                                  stacklevel=3)
                continue
            self._entries[ep.name] = Entry(ep.name, ep.value, source=source)

    def rescan(self) -> None:
        """Read the entry points again (after installing a package in a running process)."""
        if self.group is not None:
            self._scanned = False
            self._scan_entry_points()

    # -- lookup
    def names(self) -> list[str]:
        self._scan_entry_points()
        return sorted(self._entries)

    def __contains__(self, name: object) -> bool:
        self._scan_entry_points()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def entry(self, name: str) -> Entry:
        """The :class:`Entry` of ``name``; :class:`UnknownNameError` listing the known names otherwise."""
        self._scan_entry_points()
        if not isinstance(name, str) or name not in self._entries:
            hint = f"third-party {self.family}s register under the entry-point group {self.group!r}" if self.group else ""
            if self.group and not self._entries:
                hint = (f"no {self.family} is registered at all: rotenv declares its built-ins as entry points of "
                        "its installed distribution, so install it (pip install -e .) instead of importing it from a "
                        "folder")
            raise UnknownNameError(self.family, str(name), self._entries, hint)
        return self._entries[name]

    def _import(self, name: str):
        e = self.entry(name)
        try:
            return _resolve(e.target)
        except ImportError as err:
            how = e.install or (f"pip install the package that provides {e.target!r}" if e.source != ROTENV_DIST else "")
            raise MissingDependencyError(f"{self.family} {name!r} could not be imported from {e.target!r} ({err})"
                                         + (f": {how}" if how else "")) from err
        except AttributeError as err:
            raise MissingDependencyError(f"{self.family} {name!r}: {e.target!r} does not exist ({err})") from err

    def info(self, name: str) -> dict:
        """``{summary, requires, install, options}`` of ``name``: the registration's, else the factory's."""
        e = self.entry(name)
        factory = self._import(name)
        return {"summary": e.summary or getattr(factory, "summary", "") or _summary(factory),
                "requires": e.requires or tuple(getattr(factory, "requires", ()) or ()),
                "install": e.install or str(getattr(factory, "install", "") or ""),
                "options": self.options(name)}

    @staticmethod
    def _absent(modules) -> list[str]:
        out = []
        for mod in modules:
            try:
                found = importlib.util.find_spec(mod) is not None
            except (ImportError, ValueError):
                found = False
            if not found:
                out.append(mod)
        return out

    def missing(self, name: str) -> list[str]:
        """The required modules of ``name`` that are not importable here (found without importing them; the
        factory's own ``requires`` are read from its module, which must import without them)."""
        e = self.entry(name)
        if e.requires:
            return self._absent(e.requires)
        return self._absent(getattr(self._import(name), "requires", ()) or ())

    def load(self, name: str) -> Callable[..., Any]:
        """The factory of ``name``, imported now. Raises :class:`MissingDependencyError` naming the pip
        command when its optional dependencies are missing or its module fails to import."""
        e = self.entry(name)
        missing = self._absent(e.requires)
        factory = None
        if not missing:
            factory = self._import(name)
            missing = self._absent(getattr(factory, "requires", ()) or ())
        if missing:
            how = e.install or str(getattr(factory, "install", "") or "")
            raise MissingDependencyError(f"{self.family} {name!r} needs {', '.join(missing)}, which "
                                         f"{'is' if len(missing) == 1 else 'are'} not installed"
                                         + (f": {how}" if how else ""))
        return factory

    def options(self, name: str) -> type:
        """The options dataclass of ``name`` (the factory's ``options``, the factory itself when it is a
        dataclass, or one made from its keyword parameters)."""
        factory = self._import(name)
        declared = getattr(factory, "options", None)
        if dataclasses.is_dataclass(declared) and isinstance(declared, type):
            return declared
        if dataclasses.is_dataclass(factory) and isinstance(factory, type):
            return factory
        return _signature_options(factory, self.context)[0]

    def make(self, name: str, /, context: Mapping[str, Any] | None = None, **options) -> Any:
        """Build component ``name`` with its keyword ``options`` (what the user chose): checked against its
        options dataclass, then ``factory(**options, **context)``. Bad options raise
        :class:`~rotenv.errors.InvalidConfigError` naming the allowed ones."""
        factory = self.load(name)
        ctx = dict(context or {})
        if set(ctx) != set(self.context):
            raise UsageError(f"{self.family}s are built with the context {list(self.context)}, got {sorted(ctx)}")
        what = f"{self.family} {name!r} options"
        schema = self.options(name)
        open_ended = (schema is not getattr(factory, "options", None) and not dataclasses.is_dataclass(factory)
                      and _signature_options(factory, self.context)[1])
        known = {f.name for f in dataclasses.fields(schema)}
        checked = {k: v for k, v in options.items() if k in known} if open_ended else options
        config = config_from_kwargs(schema, checked, what, exclude=("name",))
        kwargs = {k: getattr(config, k) for k in checked}
        if open_ended:
            kwargs.update({k: v for k, v in options.items() if k not in known})
        try:
            return factory(**kwargs, **ctx)
        except InvalidConfigError as err:
            raise prefixed(err, what) from None
        except MissingDependencyError:
            raise
        except ValueError as err:  # a factory's own check of an option's value
            raise InvalidConfigError(f"{what} {options}: {err}") from err

    # -- listing
    def describe(self, name: str) -> dict:
        """``{name, family, summary, options, available, reason, source}`` for ``rotenv list``; loads the
        factory (imports its module) only when its requirements are present."""
        e = self.entry(name)
        row = {"name": name, "family": self.family, "summary": e.summary, "options": [], "available": True,
               "reason": "", "source": e.source}
        try:
            self.load(name)
            meta = self.info(name)
        except MissingDependencyError as err:
            row.update(available=False, reason=str(err))
            if not row["summary"]:
                try:
                    row["summary"] = self.info(name)["summary"]
                except Exception:  # noqa: BLE001 - a module that does not import has no summary to show
                    pass
            return row
        except Exception as err:  # a broken third-party module must not break the listing
            row.update(available=False, reason=f"{type(err).__name__}: {err}")
            return row
        row["options"] = _option_rows(meta["options"])
        row["summary"] = meta["summary"]
        return row


def _option_rows(schema: type) -> list[tuple[str, str]]:
    """(name, default) of an options dataclass's fields (``"required"`` for a field without a default; a
    field's ``metadata["default_text"]`` where its default value, e.g. None, stands for something else)."""
    rows = []
    for f in dataclasses.fields(schema):
        if f.name == "name" or not f.init:
            continue
        if "default_text" in f.metadata:
            rows.append((f.name, str(f.metadata["default_text"])))
        elif f.default is not dataclasses.MISSING:
            rows.append((f.name, repr(f.default)))
        elif f.default_factory is not dataclasses.MISSING:
            rows.append((f.name, repr(f.default_factory())))
        else:
            rows.append((f.name, "required"))
    return rows


DEPTH_SOURCES = Registry("depth source", ENTRY_POINT_GROUPS["depth source"])
RECONSTRUCTORS = Registry("reconstructor", ENTRY_POINT_GROUPS["reconstructor"])
POSE_STAGES = Registry("pose stage", ENTRY_POINT_GROUPS["pose stage"])
ROTATION_PROTOCOLS = Registry("rotation protocol", ENTRY_POINT_GROUPS["rotation protocol"], context=("render", "control"))
GRAVITY_CUES = Registry("gravity cue", ENTRY_POINT_GROUPS["gravity cue"])
SEGMENTERS = Registry("segmenter", ENTRY_POINT_GROUPS["segmenter"])
FAMILIES = {r.family: r for r in (DEPTH_SOURCES, RECONSTRUCTORS, POSE_STAGES, ROTATION_PROTOCOLS, GRAVITY_CUES,
                                  SEGMENTERS)}


def describe_all() -> list[dict]:
    """:meth:`Registry.describe` of every component of every family, family by family."""
    return [r.describe(n) for r in FAMILIES.values() for n in r.names()]


def format_listing(rows: list[dict]) -> str:
    """The text ``rotenv list`` prints: per family, each component, whether it runs here, its options."""
    lines: list[str] = []
    family = None
    for r in rows:
        if r["family"] != family:
            family = r["family"]
            group = ENTRY_POINT_GROUPS.get(family, "")
            lines += ["" if lines else "", f"{family}s (entry-point group {group}):"]
        status = "ok" if r["available"] else "not available"
        src = "" if r["source"] == ROTENV_DIST else f" [from {r['source']}]"
        lines.append(f"  {r['name']:<14s} {status}{src}  {r['summary']}")
        if not r["available"]:
            lines.append(f"  {'':<14s} {r['reason']}")
        if r["options"]:
            opts = ", ".join(f"{k}={v}" for k, v in r["options"])
            lines += textwrap.wrap(f"options: {opts}", width=110, initial_indent=" " * 17,
                                   subsequent_indent=" " * 26, break_on_hyphens=False)
    return "\n".join(lines).lstrip("\n")


__all__ = ["DEPTH_SOURCES", "ENTRY_POINT_GROUPS", "Entry", "FAMILIES", "GRAVITY_CUES", "POSE_STAGES",
           "RECONSTRUCTORS", "ROTATION_PROTOCOLS", "ROTENV_DIST", "Registry", "SEGMENTERS", "describe_all",
           "format_listing"]
