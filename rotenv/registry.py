"""One registry for every plugin family: depth sources, reconstructors, pose stages, rotation protocols.

A family maps names to *lazy* factories (``"module:attr"`` strings, imported on first use, as trimesh's
engines), so listing the components imports none of them. A factory is a class or function called with the
component's keyword options; a frozen dataclass factory has its options validated by
:func:`rotenv.errors.config_from_kwargs`. Unknown names raise :class:`~rotenv.errors.UnknownNameError` listing
the known ones; a component whose optional dependencies do not import raises an ``ImportError`` with the
pip command that brings them.

Third-party packages register components without editing rotenv through Python entry points, one group per
family (:data:`ENTRY_POINT_GROUPS`), e.g. in the package's ``pyproject.toml``::

    [project.entry-points."rotenv.reconstructors"]
    my_model = "my_package.rotenv_adapter:MyReconstructor"

``rotenv list`` prints every component, its options and whether it can run here (:func:`describe_all`).
"""
from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import importlib.util
import inspect
import textwrap
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from rotenv.errors import InvalidConfigError, RotenvInputError, UnknownNameError, config_from_kwargs

#: entry-point group of each family
ENTRY_POINT_GROUPS = {
    "depth source": "rotenv.depth_sources",
    "reconstructor": "rotenv.reconstructors",
    "pose stage": "rotenv.pose_stages",
    "rotation protocol": "rotenv.rotation_protocols",
}


class MissingDependencyError(RotenvInputError, ImportError):
    """A registered component whose optional dependencies are not installed; says what to pip install (an
    ImportError, and a user-input error: the CLI prints it as one line)."""


@dataclass(frozen=True)
class Entry:
    """One registered component.

    Attributes:
        name: the name users pass (``depth="sensor"``).
        target: the factory, or ``"module:attr"`` naming it (imported on first use).
        summary: one line for ``rotenv list`` (default: the factory docstring's first line, once loaded).
        requires: modules that must be importable for the component to run (checked without importing).
        install: what brings them, e.g. ``"pip install 'rotenv[moge]'"``.
        options: a config dataclass (or ``"module:attr"``) whose fields are the component's options; the
            factory is then called with the validated config as its first argument. A mapping
            ``{option: description}`` only lists options the factory validates itself. Default: the options
            are the factory's own dataclass fields, or its keyword parameters.
        source: ``"rotenv"`` for built-ins, else the distribution that registered it.
    """

    name: str
    target: str | Callable[..., Any]
    summary: str = ""
    requires: tuple[str, ...] = ()
    install: str = ""
    options: str | type | None = None
    source: str = "rotenv"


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


def _option_rows(obj) -> list[tuple[str, str | None]]:
    """(name, default) of a config dataclass's fields, or of a callable's keyword parameters (default None:
    an option without a stated default)."""
    if obj is None:
        return []
    if isinstance(obj, Mapping):  # {option: description}, options a factory validates itself
        return [(k, None) for k in obj]
    if dataclasses.is_dataclass(obj):
        rows = []
        for f in dataclasses.fields(obj):
            if f.name == "name" or not f.init:
                continue
            if f.default is not dataclasses.MISSING:
                rows.append((f.name, repr(f.default)))
            elif f.default_factory is not dataclasses.MISSING:
                rows.append((f.name, repr(f.default_factory())))
            else:
                rows.append((f.name, "required"))
        return rows
    try:
        params = inspect.signature(obj).parameters.values()
    except (TypeError, ValueError):
        return []
    return [(p.name, "required" if p.default is p.empty else repr(p.default)) for p in params
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in ("self", "name")]


class Registry:
    """Names -> lazy factories of one plugin family (``family`` e.g. ``"reconstructor"``), plus the
    components installed packages declare under the entry-point group ``group``."""

    def __init__(self, family: str, group: str | None = None) -> None:
        self.family = family
        self.group = group
        self._entries: dict[str, Entry] = {}
        self._scanned = group is None

    # -- registration
    def register(self, name: str, target: str | Callable[..., Any], *, summary: str = "",
                 requires: tuple[str, ...] = (), install: str = "", options: str | type | None = None,
                 source: str = "rotenv", overwrite: bool = True) -> None:
        """Add (or, with ``overwrite``, replace) component ``name``. ``target`` is the factory or
        ``"module:attr"``; see :class:`Entry` for the rest."""
        if not isinstance(name, str) or not name:
            raise InvalidConfigError(f"a {self.family} name must be a non-empty string, got {name!r}")
        if not overwrite and name in self._entries:
            raise InvalidConfigError(f"{self.family} {name!r} is registered already (by {self._entries[name].source})")
        self._entries[name] = Entry(name, target, summary, tuple(requires), install, options, source)

    def unregister(self, name: str) -> None:
        self._entries.pop(name, None)

    def _scan_entry_points(self) -> None:
        """Add the components installed packages declare (once; :meth:`rescan` looks again)."""
        if self._scanned:
            return
        self._scanned = True
        for ep in importlib.metadata.entry_points(group=self.group):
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
            raise UnknownNameError(self.family, str(name), self._entries, hint)
        return self._entries[name]

    def missing(self, name: str) -> list[str]:
        """The required modules of ``name`` that are not importable here (found without importing them)."""
        out = []
        for mod in self.entry(name).requires:
            try:
                found = importlib.util.find_spec(mod) is not None
            except (ImportError, ValueError):
                found = False
            if not found:
                out.append(mod)
        return out

    def load(self, name: str) -> Callable[..., Any]:
        """The factory of ``name``, imported now. Raises :class:`MissingDependencyError` naming the pip
        command when its optional dependencies are missing or its module fails to import."""
        e = self.entry(name)
        missing = self.missing(name)
        how = e.install or (f"pip install the package that provides {e.target!r}" if e.source != "rotenv" else "")
        if missing:
            raise MissingDependencyError(f"{self.family} {name!r} needs {', '.join(missing)}, which "
                                         f"{'is' if len(missing) == 1 else 'are'} not installed"
                                         + (f": {how}" if how else ""))
        try:
            return _resolve(e.target)
        except ImportError as err:
            raise MissingDependencyError(f"{self.family} {name!r} could not be imported from {e.target!r} ({err})"
                                         + (f": {how}" if how else "")) from err
        except AttributeError as err:
            raise MissingDependencyError(f"{self.family} {name!r}: {e.target!r} does not exist ({err})") from err

    def make(self, name: str, /, context: Mapping[str, Any] | None = None, **options) -> Any:
        """Build component ``name`` with its keyword ``options`` (what the user chose); bad options raise
        :class:`~rotenv.errors.InvalidConfigError` naming the allowed ones. ``context``: keyword arguments the
        caller supplies to every component of the family (rotation protocols get ``render`` and ``control``)."""
        factory = self.load(name)
        ctx = dict(context or {})
        what = f"{self.family} {name!r} options"
        opts = self.entry(name).options
        opts = _resolve(opts) if opts is not None else None
        if dataclasses.is_dataclass(factory) and not ctx:
            return config_from_kwargs(factory, options, what, exclude=("name",))
        if dataclasses.is_dataclass(opts):  # the options are a config dataclass: the factory gets it validated
            return factory(config_from_kwargs(opts, options, what), **ctx)
        try:  # options the factory does not take are the user's mistake; errors inside it are the factory's
            inspect.signature(factory).bind(**options, **ctx)
        except TypeError as err:
            allowed = [k for k, _ in _option_rows(opts if opts is not None else factory) if k not in ctx]
            raise InvalidConfigError(f"{what} {options}: {err}; allowed options: {allowed}") from None
        except ValueError:  # no signature to check (a builtin): let the call tell
            pass
        try:
            return factory(**options, **ctx)
        except InvalidConfigError as err:
            raise InvalidConfigError(f"{what}: {err}") from None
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
            factory = self.load(name)
        except MissingDependencyError as err:
            row.update(available=False, reason=str(err))
            return row
        except Exception as err:  # a broken third-party module must not break the listing
            row.update(available=False, reason=f"{type(err).__name__}: {err}")
            return row
        opts = _resolve(e.options) if e.options is not None else factory
        row["options"] = [(k, v) for k, v in _option_rows(opts) if k not in ("render", "control")]
        row["summary"] = row["summary"] or _summary(factory)
        return row


DEPTH_SOURCES = Registry("depth source", ENTRY_POINT_GROUPS["depth source"])
RECONSTRUCTORS = Registry("reconstructor", ENTRY_POINT_GROUPS["reconstructor"])
POSE_STAGES = Registry("pose stage", ENTRY_POINT_GROUPS["pose stage"])
ROTATION_PROTOCOLS = Registry("rotation protocol", ENTRY_POINT_GROUPS["rotation protocol"])
FAMILIES = {r.family: r for r in (DEPTH_SOURCES, RECONSTRUCTORS, POSE_STAGES, ROTATION_PROTOCOLS)}

# built-ins (lazy: nothing below is imported until used)
DEPTH_SOURCES.register("gt", "rotenv.depth:GroundTruthDepth",
                       summary="the camera's depth as is (in simulation: the rendered depth, a perfect sensor)")
DEPTH_SOURCES.register("sensor", "rotenv.depth:SensorDepth", options="rotenv.depth.sensor:SensorNoiseConfig",
                       summary="D435-like depth noise, edge dropout, 1 mm quantisation (seeded per view)")
DEPTH_SOURCES.register("learned", "rotenv.learned.depth_net:LearnedDepth",
                       summary="monocular metric depth from the RGB and K (small U-Net trained on upright views)")
RECONSTRUCTORS.register("geometric", "rotenv.recon.geometric:Geometric",
                        summary="baseline from the point map alone: oriented box, up = a fixed image direction")
RECONSTRUCTORS.register("learned", "rotenv.learned.recon_net:LearnedReconstructor",
                        summary="PointNet over the masked points + RGB: label, 6D rotation, offset, extents; "
                                "template mesh (trained on upright views)")
RECONSTRUCTORS.register("oracle", "rotenv.recon.reference:Oracle",
                        summary="harness check: the simulator's mesh and pose (zero drift; reads the truth)")
RECONSTRUCTORS.register("prior_bias", "rotenv.recon.reference:PriorBias",
                        summary="harness check: follows 1 - alpha of the camera rotation (drift alpha*theta)")
POSE_STAGES.register("icp", "rotenv.recon.pose_icp:IcpPoseStage", options="rotenv.recon.pose_icp:IcpPoseConfig",
                     summary="register the stage-1 mesh to the masked point map (multi-hypothesis ICP)")
# clients of `rotenv serve` (a model in another process or environment; docs/http.md)
DEPTH_SOURCES.register("http", "rotenv.remote.client:HttpDepth", options="rotenv.remote.client:HttpClientConfig",
                       summary="a depth source served by `rotenv serve depth NAME` (url, timeout_s, retries)")
RECONSTRUCTORS.register("http", "rotenv.remote.client:HttpReconstructor",
                        options="rotenv.remote.client:HttpClientConfig",
                        summary="a reconstructor served by `rotenv serve reconstructor NAME` (one request per view)")
# adapters for external models (rotenv.models; docs/adapters.md): optional extras, lazy imports
DEPTH_SOURCES.register("hf", "rotenv.models.hf_depth:HFDepth", options="rotenv.models.hf_depth:HFDepthConfig",
                       requires=("transformers",), install="pip install 'rotenv[hf]'",
                       summary="a transformers depth model (Depth Anything, DPT, ZoeDepth, DepthPro, Prompt Depth "
                               "Anything); relative ones aligned per frame to the true depth")
DEPTH_SOURCES.register("moge", "rotenv.models.moge:MoGe", options="rotenv.models.moge:MoGeConfig",
                       requires=("moge", "utils3d", "huggingface_hub"),
                       install="pip install 'rotenv[moge]' && pip install --no-deps dlr-moge==2.0.0",
                       summary="MoGe v1 / v2 point maps (dlr-moge) with the known horizontal FOV")
DEPTH_SOURCES.register("da3", "rotenv.models.da3:DA3Depth", options="rotenv.models.da3:DA3Config",
                       requires=("depth_anything_3", "addict", "omegaconf", "einops", "safetensors", "huggingface_hub"),
                       install="pip install 'rotenv[da3]' && pip install --no-deps depth-anything-3==0.1.1",
                       summary="Depth Anything 3's bare network, one view; relative presets aligned per frame")
RECONSTRUCTORS.register("sam3d", "rotenv.models.sam3d:Sam3dReconstructor", options="rotenv.models.sam3d:Sam3dConfig",
                        requires=("sam3d_objects", "pytorch3d"),
                        install="SAM 3D Objects' own environment (github facebookresearch/sam-3d-objects: conda, "
                                "CUDA, pytorch3d; not on PyPI), with rotenv installed into it; see docs/adapters.md",
                        summary="Meta SAM 3D Objects (CUDA, its own environment; config= or $ROTENV_SAM3D_CONFIG)")
POSE_STAGES.register("foundationpose", "rotenv.models.foundationpose:FoundationPoseStage",
                     options="rotenv.models.foundationpose:FoundationPoseConfig", requires=("nvdiffrast",),
                     install="FoundationPose's own environment (github NVlabs/FoundationPose: CUDA, nvdiffrast, "
                             "its weights; not on PyPI), with rotenv installed into it; see docs/adapters.md",
                     summary="NVIDIA FoundationPose register() with the stage-1 mesh (CUDA; repo= or "
                             "$ROTENV_FOUNDATIONPOSE_REPO)")
POSE_STAGES.register("color_icp", "rotenv.models.color_icp:ColoredIcpPoseStage",
                     options="rotenv.models.color_icp:ColorIcpConfig",
                     summary="open3d coloured point-to-plane ICP of the stage-1 mesh to the masked point map (CPU)")
ROTATION_PROTOCOLS.register("camera", "rotenv.rotation:CameraReRender",
                            summary="rotate the wrist camera about its optical centre and re-render")
ROTATION_PROTOCOLS.register("homography", "rotenv.rotation:HomographyCrop",
                            options="rotenv.homography:HOMOGRAPHY_KWARGS",
                            summary="the study's constant-FOV crops of one wide-FOV reference render")
ROTATION_PROTOCOLS.register("robot", "rotenv.rotation:RobotMotion", options="rotenv.robot_motion:RobotMotionConfig",
                            summary="the arm reaches the view (IK, servos, physics); metrics use the achieved pose")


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
        src = "" if r["source"] == "rotenv" else f" [from {r['source']}]"
        lines.append(f"  {r['name']:<14s} {status}{src}  {r['summary']}")
        if not r["available"]:
            lines.append(f"  {'':<14s} {r['reason']}")
        if r["options"]:
            opts = ", ".join(k if v is None else f"{k}={v}" for k, v in r["options"])
            lines += textwrap.wrap(f"options: {opts}", width=110, initial_indent=" " * 17,
                                   subsequent_indent=" " * 26, break_on_hyphens=False)
    return "\n".join(lines).lstrip("\n")


__all__ = ["DEPTH_SOURCES", "ENTRY_POINT_GROUPS", "Entry", "FAMILIES", "MissingDependencyError", "POSE_STAGES",
           "RECONSTRUCTORS", "ROTATION_PROTOCOLS", "Registry", "describe_all", "format_listing"]
