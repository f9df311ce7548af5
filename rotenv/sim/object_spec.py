"""The object-set schema (``objects.json``) and its validation into the normalised spec dict.

A set has ``objects`` (a list of entries; each a procedural ``kind`` from
:data:`rotenv.sim.shapes.OBJECT_KINDS` with ``params`` ranges, or ``"mesh"`` with a file ``path``,
``up_axis``, ``size_m`` [min, max] largest extent in metres and ``symmetry``), and optionally ``palette``
([r, g, b] in [0, 1]), ``colour_jitter`` and ``description``. Fields whose name starts with ``_`` are
comments. Validation fills in defaults, resolves mesh paths against the json's folder and builds every
procedural entry at a few seeds, so a bad set fails on loading rather than mid-episode.
"""
from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from rotenv.errors import InvalidSceneError, UnknownNameError
from rotenv.sim.canonical import SYMMETRIES, UP_AXES
from rotenv.sim.shapes import OBJECT_KINDS

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
MAX_USER_MESH_FACES = 10_000  # rendered and collision-checked every step: decimate larger meshes first


class ObjectSpecError(InvalidSceneError):
    """An invalid object-set definition (``objects.json``); the message names the field, value and rule."""


_TOP_KEYS = {"description", "palette", "colour_jitter", "objects"}
_PROC_KEYS = {"kind", "name", "weight", "density_kg_m3", "params", "rgba"}
_MESH_KEYS = {"kind", "name", "path", "up_axis", "size_m", "symmetry", "weight", "density_kg_m3", "rgba"}
_DEFAULT_PALETTE = [[0.85, 0.2, 0.2], [0.2, 0.55, 0.85], [0.95, 0.75, 0.15], [0.25, 0.7, 0.35]]


def _number(where: str, v: Any, lo: float = -np.inf, hi: float = np.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not lo <= v <= hi:
        raise ObjectSpecError(f"{where} = {v!r}: expected a number in [{lo}, {hi}]")
    return float(v)


def _range(where: str, v: Any, lo: float = 0.0, hi: float = np.inf) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise ObjectSpecError(f"{where} = {v!r}: expected [min, max] with {lo} <= min <= max <= {hi}")
    a, b = _number(f"{where}[0]", v[0], lo, hi), _number(f"{where}[1]", v[1], lo, hi)
    if a > b:
        raise ObjectSpecError(f"{where} = {v!r}: expected [min, max] with min <= max")
    return [a, b]


def _rgba(where: str, v: Any) -> list[float]:
    if not isinstance(v, (list, tuple)) or len(v) not in (3, 4):
        raise ObjectSpecError(f"{where} = {v!r}: expected [r, g, b] or [r, g, b, a] in [0, 1]")
    return [_number(where, c, 0.0, 1.0) for c in v] + ([1.0] if len(v) == 3 else [])


def _check_keys(where: str, entry: dict, allowed: set[str]) -> None:
    for k in entry:
        if k not in allowed and not k.startswith("_"):
            raise ObjectSpecError(f"{where}: unknown field {k!r}; allowed: {', '.join(sorted(allowed))} "
                                  "(or any name starting with '_' for comments)")


def _check_params(where: str, kind: str, params: Any) -> dict:
    if not isinstance(params, dict):
        raise ObjectSpecError(f"{where}.params = {params!r}: expected an object of parameter ranges")
    known = OBJECT_KINDS[kind].params
    out = {}
    for k, v in params.items():
        if k.startswith("_"):
            continue
        if k not in known:
            raise UnknownNameError(f"{kind} parameter", k, known, hint=f"{where}.params")
        if k in ("sections", "curve_steps"):
            if isinstance(v, bool) or not isinstance(v, int) or not (8 <= v <= 48 and v % 4 == 0 if k == "sections"
                                                                     else 1 <= v <= 8):
                allowed = "a multiple of 4 in [8, 48]" if k == "sections" else "an integer in [1, 8]"
                raise ObjectSpecError(f"{where}.params.{k} = {v!r}: expected {allowed}")
            out[k] = v
        elif isinstance(v, (list, tuple)):
            out[k] = _range(f"{where}.params.{k}", v, 1e-4, 1.0 if k.endswith("_m") else 10.0)
        else:
            out[k] = _number(f"{where}.params.{k}", v, 1e-4, 1.0 if k.endswith("_m") else 10.0)
    return out


def validate_object_spec(raw: Any, base_dir: str | Path, source: str = "<dict>") -> dict:
    """Check a raw object-set definition and return it normalised (defaults filled, paths absolute)."""
    if not isinstance(raw, dict):
        raise ObjectSpecError(f"{source}: expected a JSON object at the top level, got {type(raw).__name__}")
    _check_keys(source, raw, _TOP_KEYS)
    palette = raw.get("palette", _DEFAULT_PALETTE)
    if not isinstance(palette, list) or not palette:
        raise ObjectSpecError(f"{source}: palette = {palette!r}: expected a non-empty list of [r, g, b]")
    palette = [_rgba(f"{source}: palette[{i}]", c) for i, c in enumerate(palette)]
    jitter = _number(f"{source}: colour_jitter", raw.get("colour_jitter", 0.05), 0.0, 0.5)
    objs = raw.get("objects")
    if not isinstance(objs, list) or not objs:
        raise ObjectSpecError(f"{source}: objects = {objs!r}: expected a non-empty list of object entries")
    entries, names = [], set()
    for i, e in enumerate(objs):
        where = f"{source}: objects[{i}]"
        if not isinstance(e, dict):
            raise ObjectSpecError(f"{where} = {e!r}: expected an object with a 'kind'")
        kind = e.get("kind")
        if kind != "mesh" and kind not in OBJECT_KINDS:
            raise UnknownNameError("object kind", str(kind), [*OBJECT_KINDS, "mesh"], hint=f"{where}.kind")
        _check_keys(where, e, _MESH_KEYS if kind == "mesh" else _PROC_KEYS)
        name = e.get("name", kind if kind != "mesh" else None)
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            raise ObjectSpecError(f"{where}.name = {name!r}: expected an identifier (letters, digits, '_'), "
                                  "required for kind 'mesh'")
        if name in names:
            raise ObjectSpecError(f"{where}.name = {name!r}: names must be unique in an object set")
        names.add(name)
        out = {"kind": kind, "name": name, "weight": _number(f"{where}.weight", e.get("weight", 1.0), 0.0, 1e6)}
        if "rgba" in e:
            out["rgba"] = _rgba(f"{where}.rgba", e["rgba"])
        default_density = 600.0 if kind == "mesh" else OBJECT_KINDS[kind].density_kg_m3
        out["density_kg_m3"] = _number(f"{where}.density_kg_m3", e.get("density_kg_m3", default_density), 10.0, 25000.0)
        if kind == "mesh":
            out.update(_check_mesh_entry(where, e, Path(base_dir)))
        else:
            out["params"] = {**OBJECT_KINDS[kind].params, **_check_params(where, kind, e.get("params", {}))}
            try:  # catch parameter combinations no generator can build, here rather than mid-episode
                for seed in range(8):
                    OBJECT_KINDS[kind](np.random.default_rng(seed), out["params"])
            except ValueError as err:
                raise ObjectSpecError(f"{where} ({kind}): its params give no valid mesh: {err}") from err
        entries.append(out)
    if sum(e["weight"] for e in entries) <= 0:
        raise ObjectSpecError(f"{source}: every object weight is 0; at least one must be positive")
    return {"source": source, "palette": palette, "colour_jitter": jitter, "objects": entries, "_validated": True}


def _check_mesh_entry(where: str, e: dict, base_dir: Path) -> dict:
    path = e.get("path")
    if not isinstance(path, str) or not path:
        raise ObjectSpecError(f"{where}.path = {path!r}: expected a mesh file path ({', '.join(MESH_SUFFIXES)}), "
                              "relative to the json's folder or absolute")
    resolved = (base_dir / path).resolve()
    if resolved.suffix.lower() not in MESH_SUFFIXES:
        raise ObjectSpecError(f"{where}.path = {path!r}: unsupported file type {resolved.suffix!r}; "
                              f"allowed: {', '.join(MESH_SUFFIXES)}")
    if not resolved.is_file():
        raise ObjectSpecError(f"{where}.path = {path!r} resolves to {resolved}, which does not exist")
    up = e.get("up_axis", "z")
    if up not in UP_AXES:
        raise ObjectSpecError(f"{where}.up_axis = {up!r}: expected one of {', '.join(UP_AXES)}")
    sym = e.get("symmetry", "none")
    if sym not in SYMMETRIES:
        raise ObjectSpecError(f"{where}.symmetry = {sym!r}: expected one of {', '.join(SYMMETRIES)}")
    if "size_m" not in e:
        raise ObjectSpecError(f"{where}: missing size_m: expected [min, max] largest extent in metres")
    size = _range(f"{where}.size_m", e["size_m"], 0.01, 1.0)
    try:
        mesh = load_mesh_file(str(resolved), resolved.stat().st_mtime_ns)
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ObjectSpecError(f"{where}.path = {path!r}: could not load {resolved}: {err}") from err
    if len(mesh.faces) == 0 or len(mesh.faces) > MAX_USER_MESH_FACES:
        raise ObjectSpecError(f"{where}.path = {path!r}: {resolved} has {len(mesh.faces)} faces; expected 1 to "
                              f"{MAX_USER_MESH_FACES} (it is rendered and collision-checked every step: decimate it)")
    return {"path": str(resolved), "up_axis": up, "symmetry": sym, "size_m": size}


@lru_cache(maxsize=64)
def load_mesh_file(path: str, mtime_ns: int) -> trimesh.Trimesh:
    """The triangle mesh in the file ``path``, cached per path and modification time ``mtime_ns``."""
    mesh = trimesh.load(path, force="mesh", process=True)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{path} holds no triangle mesh")
    return mesh
