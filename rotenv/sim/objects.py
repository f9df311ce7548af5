"""Object assets for tabletop scenes: :class:`ObjectAsset`, reading an object set (``objects.json``) and
drawing objects from it.

An asset's mesh is in the canonical object frame (:mod:`rotenv.sim.canonical`: bbox-centred, +Z up, largest
extent 1); the physical mesh is ``scale_m * canonical`` in metres. An object set names procedural kinds
(:data:`rotenv.sim.shapes.OBJECT_KINDS`) and user meshes; its schema and validation are in
:mod:`rotenv.sim.object_spec`.

All randomness comes from the ``np.random.Generator`` passed in: the same seed gives identical objects.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from rotenv.errors import UnknownNameError
from rotenv.sim.canonical import SYMMETRIES, canonical_transform, canonicalize
from rotenv.sim.object_spec import ObjectSpecError, load_mesh_file, validate_object_spec
from rotenv.sim.shapes import OBJECT_KINDS


@dataclass(frozen=True, eq=False)
class ObjectAsset:
    """One object instance. Meshes are in the canonical frame; do not mutate them (copy first).

    ``convex_parts``: canonical-frame convex meshes whose union approximates the shape better than its
    hull (for collision); empty means "use the hull of ``canonical_mesh``".
    """

    name: str
    kind: str
    canonical_mesh: trimesh.Trimesh
    scale_m: float
    rgba: tuple[float, float, float, float]
    symmetry: str
    mass_kg: float
    convex_parts: tuple[trimesh.Trimesh, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.symmetry not in SYMMETRIES:
            raise UnknownNameError("symmetry", self.symmetry, SYMMETRIES)
        if not (np.isfinite(self.scale_m) and self.scale_m > 0 and np.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise ValueError(f"{self.name}: scale_m and mass_kg must be positive, got {self.scale_m}, {self.mass_kg}")
        if len(self.rgba) != 4 or not all(0.0 <= c <= 1.0 for c in self.rgba):
            raise ValueError(f"{self.name}: rgba must be 4 values in [0, 1], got {self.rgba}")

    @property
    def physical_mesh(self) -> trimesh.Trimesh:
        """The mesh in metres, still centred on the canonical origin (a fresh copy)."""
        return self.canonical_mesh.copy().apply_scale(self.scale_m)

    @property
    def physical_convex_parts(self) -> list[trimesh.Trimesh]:
        """Convex collision parts in metres, object frame (at least one)."""
        parts = self.convex_parts or (self.canonical_mesh.convex_hull,)
        return [p.copy().apply_scale(self.scale_m) for p in parts]


# --------------------------------------------------------------------------------------- spec file


def default_spec_path() -> Path:
    from rotenv.sim import assets
    return assets.scenes_dir() / "tabletop" / "objects.json"


def load_object_spec(path: str | Path | None = None) -> dict:
    """Read and validate an ``objects.json`` (default: the tabletop set); raises :class:`ObjectSpecError`."""
    file = Path(path) if path is not None else default_spec_path()
    if not file.is_file():
        raise ObjectSpecError(f"object-set file {str(path)!r} resolves to {file.resolve()}, which does not exist")
    try:
        raw = json.loads(file.read_text())
    except json.JSONDecodeError as err:
        raise ObjectSpecError(f"{file}: not valid JSON: {err}") from err
    return validate_object_spec(raw, file.parent, source=str(file))


def _as_spec(spec: dict | str | Path | None) -> dict:
    if spec is None or isinstance(spec, (str, Path)):
        return load_object_spec(spec)
    return spec if spec.get("_validated") else validate_object_spec(spec, Path.cwd())


# ---------------------------------------------------------------------------------------- sampling


def _find_entry(spec: dict, kind: str) -> dict:
    for key in ("name", "kind"):
        for e in spec["objects"]:
            if e[key] == kind:
                return e
    if kind in OBJECT_KINDS:
        k = OBJECT_KINDS[kind]
        return {"kind": kind, "name": kind, "weight": 1.0, "density_kg_m3": k.density_kg_m3, "params": k.params}
    raise UnknownNameError("object kind", kind, {*OBJECT_KINDS, *(e["name"] for e in spec["objects"])})


def _colour(rng: np.random.Generator, spec: dict, entry: dict, index: int) -> tuple[float, float, float, float]:
    if "rgba" in entry:
        return tuple(float(c) for c in entry["rgba"])
    base = np.asarray(spec["palette"][index % len(spec["palette"])], dtype=np.float64)
    j = spec["colour_jitter"]
    rgb = np.clip(base[:3] + rng.uniform(-j, j, 3), 0.02, 0.98)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), float(base[3]))


def _build(entry: dict, rng: np.random.Generator, spec: dict, name: str, colour_index: int) -> ObjectAsset:
    if entry["kind"] == "mesh":
        src = load_mesh_file(entry["path"], Path(entry["path"]).stat().st_mtime_ns)
        parts_m: list = []  # a user mesh collides as its convex hull
        T = np.eye(4)
        canonical, _ = canonicalize(src, entry["up_axis"])
        scale_m = float(rng.uniform(*entry["size_m"]))
        symmetry = entry["symmetry"]
    else:
        kind = OBJECT_KINDS[entry["kind"]]
        mesh_m = kind(rng, entry["params"])
        parts_m = mesh_m.metadata.pop("convex_parts", [])
        T, scale_m = canonical_transform(mesh_m)
        canonical, _ = canonicalize(mesh_m)
        symmetry = kind.symmetry
    parts = tuple(p.copy().apply_transform(T) for p in parts_m)
    physical = canonical.copy().apply_scale(scale_m)
    volume = physical.volume if physical.is_watertight and physical.volume > 0 else physical.convex_hull.volume
    rgba = _colour(rng, spec, entry, colour_index)
    return ObjectAsset(name=name, kind=entry["kind"], canonical_mesh=canonical, scale_m=float(scale_m), rgba=rgba,
                       symmetry=symmetry, mass_kg=float(entry["density_kg_m3"] * volume), convex_parts=parts)


def sample_object(kind: str, rng: np.random.Generator, spec: dict | str | Path | None = None,
                  name: str | None = None) -> ObjectAsset:
    """One object of ``kind`` (an entry name in the spec, a kind, or a built-in kind), drawn from ``rng``."""
    spec = _as_spec(spec)
    entry = _find_entry(spec, kind)
    colour_index = int(rng.integers(len(spec["palette"])))
    return _build(entry, rng, spec, name or f"{entry['name']}_0", colour_index)


def sample_object_set(rng: np.random.Generator, n: int, spec: dict | str | Path | None = None) -> list[ObjectAsset]:
    """n objects drawn from ``rng`` only: distinct entries (weighted, without replacement) while there are
    enough, then weighted with replacement; distinct palette colours while they last; names ``<entry>_<k>``."""
    spec = _as_spec(spec)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n = {n!r}: expected a positive number of objects")
    entries = [e for e in spec["objects"] if e["weight"] > 0]
    w = np.array([e["weight"] for e in entries], dtype=np.float64)
    first = rng.choice(len(entries), size=min(n, len(entries)), replace=False, p=w / w.sum())
    rest = rng.choice(len(entries), size=n - len(first), replace=True, p=w / w.sum())
    colours = rng.permutation(len(spec["palette"]))
    counts: dict[str, int] = {}
    out = []
    for i, idx in enumerate(np.concatenate([first, rest]).astype(int)):
        e = entries[idx]
        k = counts.get(e["name"], 0)
        counts[e["name"]] = k + 1
        out.append(_build(e, rng, spec, f"{e['name']}_{k}", int(colours[i % len(colours)])))
    return out
