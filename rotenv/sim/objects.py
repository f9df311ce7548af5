"""Object assets for tabletop scenes: procedural kinds, user meshes and the canonical object frame.

Canonical frame (docs/conventions.md): origin at the centre of the axis-aligned bounding box, +Z = the
object's upright direction, mesh scaled so its largest extent is exactly 1 (inside [-0.5, 0.5]^3). The
physical mesh is ``scale_m * canonical``, so ``scale_m`` is the largest extent in metres: the ``s`` of a
layout ``(R, t, s)``. Every procedural kind rests stably on its flat canonical bottom, at
``z = -0.5 * extent_z`` of the canonical mesh.

Construction (no boolean engine is a dependency: trimesh's booleans need ``manifold3d``, which rotenv does
not install, and geometry must not change with what happens to be installed):

- every kind is one watertight, outward-wound solid, except ``mug`` (and the shipped example drill),
  which is a *union of overlapping watertight parts*, concatenated: the mug's hollow revolved body and a
  handle tube whose end caps are sunk into the body wall. The result is still watertight (each part is
  closed) and renders correctly; ``volume`` and ``center_mass`` count the tiny overlap twice, and
  ``sample_surface`` sees the hidden handle-end faces inside the wall (about 1 % of the area).
- ``bowl``, ``mug`` and ``cup`` have real cavities. MuJoCo collides with a mesh's convex hull, which
  fills them; ``ObjectAsset.convex_parts`` gives a better decomposition where one is cheap (mug: body +
  handle, l_block: two boxes).

Symmetry (:data:`SYMMETRIES`) says which rotations about canonical Z map the shape onto itself, so metrics
can tell what a point-based pose stage (ICP) cannot see. A box with distinct side lengths is ``"z2"``
(a half turn maps it onto itself), not ``"none"``.

All randomness comes from the ``np.random.Generator`` passed in: the same seed gives identical meshes.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

import numpy as np
import trimesh

from rotenv.errors import InvalidSceneError, UnknownNameError

SYMMETRIES: dict[str, str] = {
    "none": "no rotation about canonical Z maps the shape onto itself",
    "z2": "a half turn about canonical Z maps the shape onto itself (a box with distinct sides)",
    "axial_z": "every rotation about canonical Z maps the shape onto itself (solids of revolution)",
}
UP_AXES = ("z", "-z", "y", "-y", "x", "-x")
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
MAX_USER_MESH_FACES = 10_000  # rendered and collision-checked every step: decimate larger meshes first
MAX_FACES = 600  # budget for procedural kinds


class ObjectSpecError(InvalidSceneError):
    """An invalid object-set definition (``objects.json``); the message names the field, value and rule."""


def symmetric_yaw_angles_rad(symmetry: str) -> np.ndarray | None:
    """Rotations about canonical Z (rad) that leave the shape unchanged; None for a continuous family."""
    if symmetry not in SYMMETRIES:
        raise UnknownNameError("symmetry", symmetry, SYMMETRIES)
    return {"none": np.zeros(1), "z2": np.array([0.0, np.pi]), "axial_z": None}[symmetry]


# ---------------------------------------------------------------------------------------------- assets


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


_UP_ROTATIONS = {
    "z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),   # +90 deg about X: +Y -> +Z
    "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    "x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]),   # -90 deg about Y: +X -> +Z
    "-x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
}


def canonical_transform(mesh: trimesh.Trimesh, up_axis: str = "z") -> tuple[np.ndarray, float]:
    """(4x4 similarity taking mesh coordinates to the canonical frame, largest extent in mesh units)."""
    if up_axis not in _UP_ROTATIONS:
        raise UnknownNameError("up axis", up_axis, UP_AXES)
    R = _UP_ROTATIONS[up_axis]
    v = np.asarray(mesh.vertices, dtype=np.float64) @ R.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    scale = float((hi - lo).max())
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"mesh has no extent (bounds {lo}..{hi}); cannot canonicalise it")
    T = np.eye(4)
    T[:3, :3] = R / scale
    T[:3, 3] = -0.5 * (lo + hi) / scale
    return T, scale


def canonicalize(mesh: trimesh.Trimesh, up_axis: str = "z") -> tuple[trimesh.Trimesh, float]:
    """(canonical copy of mesh, scale) with ``mesh ~ scale * canonical`` after the up-axis rotation.

    up_axis: which mesh axis points up ("z", "y" for glTF-style files, or "x", with an optional "-").
    The scale is in the mesh's own units (metres for procedural kinds). Flips winding if inside-out.
    """
    T, scale = canonical_transform(mesh, up_axis)
    out = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) @ T[:3, :3].T + T[:3, 3],
                          np.array(mesh.faces, dtype=np.int64), process=False)
    # exact centring and unit extent, free of the rounding of the matrix product
    lo, hi = out.vertices.min(axis=0), out.vertices.max(axis=0)
    out.vertices = (out.vertices - 0.5 * (lo + hi)) / (hi - lo).max()
    if out.is_watertight and out.volume < 0:
        out.invert()
    return out, scale


# -------------------------------------------------------------------------------- geometry helpers


def _draw(rng: np.random.Generator, params: dict, key: str) -> float:
    v = params[key]
    return float(rng.uniform(v[0], v[1])) if isinstance(v, (list, tuple)) else float(v)


def _finish(mesh: trimesh.Trimesh, what: str) -> trimesh.Trimesh:
    """Merge, orient outward and check a closed part."""
    mesh.merge_vertices()
    if not mesh.is_watertight:
        raise ValueError(f"{what}: construction gave an open mesh (parameters out of range?)")
    mesh.fix_normals()
    if mesh.volume <= 0:
        raise ValueError(f"{what}: construction gave a mesh with volume {mesh.volume}")
    return mesh


def _segments_cross(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> bool:
    def orient(a, b, c):
        return np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    return orient(p, q, r) * orient(p, q, s) < 0 and orient(r, s, p) * orient(r, s, q) < 0


def _revolve(profile: list[tuple[float, float]], sections: int, what: str) -> trimesh.Trimesh:
    """Solid of revolution about Z of a closed (radius, z) profile that starts and ends on the axis."""
    pts = np.asarray(profile, dtype=np.float64)
    if pts[0, 0] != 0 or pts[-1, 0] != 0 or (pts[:, 0] < 0).any():
        raise ValueError(f"{what}: profile must start and end on the axis with radius >= 0")
    segs = [(pts[i], pts[i + 1]) for i in range(len(pts) - 1)] + [(pts[-1], pts[0])]
    for i in range(len(segs)):  # the profile must be a simple polygon or the solid self-intersects
        for j in range(i + 2, len(segs)):
            if not (i == 0 and j == len(segs) - 1) and _segments_cross(*segs[i], *segs[j]):
                raise ValueError(f"{what}: profile self-intersects (wall too thick for the size?)")
    return _finish(trimesh.creation.revolve(pts, sections=int(sections)), what)


def _prism_xz(poly: list[tuple[float, float]], tris: list[tuple[int, int, int]], width: float) -> trimesh.Trimesh:
    """Extrude an (x, z) polygon, triangulated by ``tris``, along Y over [-width/2, width/2]."""
    p = np.asarray(poly, dtype=np.float64)
    n = len(p)
    v = np.vstack([np.column_stack([p[:, 0], np.full(n, -width / 2), p[:, 1]]),
                   np.column_stack([p[:, 0], np.full(n, width / 2), p[:, 1]])])
    f = [t for t in tris] + [(a + n, c + n, b + n) for a, b, c in tris]
    for i in range(n):
        j = (i + 1) % n
        f += [(i, j, j + n), (i, j + n, i + n)]
    return _finish(trimesh.Trimesh(v, np.asarray(f), process=False), "prism")


def _arc_tube(center: np.ndarray, radius: float, tube: float, n_seg: int = 8, n_ring: int = 6) -> trimesh.Trimesh:
    """Closed tube of radius ``tube`` along a half circle in the XZ plane, from -Z through +X to +Z."""
    theta = np.linspace(-np.pi / 2, np.pi / 2, n_seg + 1)
    phi = np.arange(n_ring) * 2 * np.pi / n_ring
    verts = []
    for t in theta:
        normal = np.array([np.cos(t), 0.0, np.sin(t)])
        p = center + radius * normal
        verts += [p + tube * (np.cos(a) * normal + np.sin(a) * np.array([0.0, 1.0, 0.0])) for a in phi]
    faces = []
    for i in range(n_seg):
        for k in range(n_ring):
            a, b = i * n_ring + k, i * n_ring + (k + 1) % n_ring
            faces += [(a, b, b + n_ring), (a, b + n_ring, a + n_ring)]
    last = n_seg * n_ring
    faces += [(0, k + 1, k) for k in range(1, n_ring - 1)]
    faces += [(last, last + k, last + k + 1) for k in range(1, n_ring - 1)]
    return _finish(trimesh.Trimesh(np.asarray(verts), np.asarray(faces), process=False), "handle")


def _with_parts(mesh: trimesh.Trimesh, parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    mesh.metadata["convex_parts"] = [p.convex_hull for p in parts]
    return mesh


# ------------------------------------------------------------------------------- procedural kinds
# Each generator: fn(rng, params) -> Trimesh in metres, upright (+Z), resting on z = 0 or centred.


def _gen_box(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    a, b, h = _draw(rng, p, "length_m"), _draw(rng, p, "width_m"), _draw(rng, p, "height_m")
    length, width = max(a, b), min(a, b)
    width = min(width, p["max_width_ratio"] * length)  # distinct sides: 2-fold, never 4-fold, about Z
    return trimesh.creation.box(extents=(length, width, h))


def _gen_can(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    r, h = _draw(rng, p, "radius_m"), _draw(rng, p, "height_m")
    return _finish(trimesh.creation.cylinder(radius=r, height=h, sections=int(p["sections"])), "can")


def _cup_profile(r_bot: float, r_top: float, h: float, wall: float) -> list[tuple[float, float]]:
    wall = min(wall, 0.25 * r_bot, 0.25 * h)  # a wall this thick would leave no cavity: cap it
    r_in_bot = r_bot - wall + (r_top - r_bot) * wall / h  # inner wall parallel to the outer one
    return [(0, 0), (r_bot, 0), (r_top, h), (r_top - wall, h), (r_in_bot, wall), (0, wall)]


def _gen_mug(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    r, h, wall = _draw(rng, p, "radius_m"), _draw(rng, p, "height_m"), _draw(rng, p, "wall_m")
    wall = min(wall, 0.25 * r, 0.25 * h)
    body = _revolve(_cup_profile(r, r, h, wall), p["sections"], "mug body")
    sink = 0.6 * wall  # handle ends sit inside the wall, clear of the cavity (r - wall) and of the outside
    tube = min(_draw(rng, p, "handle_tube_m"), 0.9 * np.sqrt(2 * r * sink - sink**2))
    zc = 0.55 * h
    margin = 0.08 * h
    rh = min(_draw(rng, p, "handle_radius_m"), zc - wall - tube - margin, h - zc - tube - margin)
    handle = _arc_tube(np.array([r - sink, 0.0, zc]), rh, tube)
    mesh = trimesh.util.concatenate([body, handle])
    return _with_parts(mesh, [body, handle])


def _gen_bowl(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    r, h, wall = _draw(rng, p, "radius_m"), _draw(rng, p, "height_m"), _draw(rng, p, "wall_m")
    r_foot = _draw(rng, p, "foot_ratio") * r
    wall = min(wall, 0.25 * r_foot, 0.25 * h)  # a wall this thick would leave no cavity: cap it
    r_foot_in = max(r_foot - wall, 0.5 * r_foot)
    u = np.linspace(0, 1, int(p["curve_steps"]) + 1)[1:] * np.pi / 2
    outer = [(r_foot + (r - r_foot) * np.sin(t), h * (1 - np.cos(t))) for t in u]
    inner = [(r_foot_in + (r - wall - r_foot_in) * np.sin(t), wall + (h - wall) * (1 - np.cos(t))) for t in u[::-1]]
    profile = [(0, 0), (r_foot, 0)] + outer + inner + [(r_foot_in, wall), (0, wall)]
    return _revolve(profile, p["sections"], "bowl")


def _gen_bottle(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    r, h = _draw(rng, p, "radius_m"), _draw(rng, p, "height_m")
    rn = _draw(rng, p, "neck_radius_ratio") * r
    hb, hn = _draw(rng, p, "body_fraction") * h, _draw(rng, p, "neck_fraction") * h
    hs = h - hb - hn
    if hs < 0.05 * h:
        raise ValueError(f"bottle: body_fraction + neck_fraction = {(hb + hn) / h:.3f}; expected at most 0.95 "
                         "(the rest is the shoulder)")
    shoulder = [(rn + (r - rn) * np.cos(t), hb + hs * np.sin(t)) for t in np.linspace(0, np.pi / 2, 4)]
    profile = [(0, 0), (r, 0)] + shoulder + [(rn, h), (0, h)]
    return _revolve(profile, p["sections"], "bottle")


def _gen_cup(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    rb, h, wall = _draw(rng, p, "bottom_radius_m"), _draw(rng, p, "height_m"), _draw(rng, p, "wall_m")
    rt = _draw(rng, p, "top_ratio") * rb
    return _revolve(_cup_profile(rb, rt, h, wall), p["sections"], "cup")


def _gen_wedge(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    length, width, h = _draw(rng, p, "length_m"), _draw(rng, p, "width_m"), _draw(rng, p, "height_m")
    tip = _draw(rng, p, "tip_ratio") * h
    return _prism_xz([(0, 0), (length, 0), (length, tip), (0, h)], [(0, 1, 2), (0, 2, 3)], width)


def _gen_l_block(rng: np.random.Generator, p: dict) -> trimesh.Trimesh:
    length, h = _draw(rng, p, "length_m"), _draw(rng, p, "height_m")
    width, t = _draw(rng, p, "width_m"), _draw(rng, p, "thickness_m")
    t = min(t, 0.5 * length, 0.5 * h)
    poly = [(0, 0), (length, 0), (length, t), (t, t), (t, h), (0, h)]
    mesh = _prism_xz(poly, [(3, 4, 5), (3, 5, 0), (3, 0, 1), (3, 1, 2)], width)  # fan from the inner corner
    foot = trimesh.creation.box(extents=(length, width, t))
    foot.apply_translation((length / 2, 0, t / 2))
    post = trimesh.creation.box(extents=(t, width, h))
    post.apply_translation((t / 2, 0, h / 2))
    return _with_parts(mesh, [foot, post])


@dataclass(frozen=True)
class ObjectKind:
    """A procedural kind: ``kind(rng, params) -> Trimesh`` (metres) with defaults merged under params.

    params values are a number (fixed) or ``[min, max]`` (uniform draw from rng); names end in ``_m``
    for metres, ``_ratio``/``_fraction`` for dimensionless, ``sections`` is the revolution's facet count.
    """

    generate: Callable[[np.random.Generator, dict], trimesh.Trimesh]
    symmetry: str
    params: dict
    density_kg_m3: float
    description: str

    def __call__(self, rng: np.random.Generator, params: dict | None = None) -> trimesh.Trimesh:
        return self.generate(rng, {**self.params, **(params or {})})


OBJECT_KINDS: dict[str, ObjectKind] = {
    "box": ObjectKind(_gen_box, "z2", {"length_m": [0.06, 0.14], "width_m": [0.04, 0.1],
                                       "height_m": [0.03, 0.12], "max_width_ratio": 0.85},
                      350.0, "rectangular box with distinct side lengths"),
    "can": ObjectKind(_gen_can, "axial_z", {"radius_m": [0.028, 0.042], "height_m": [0.07, 0.16], "sections": 24},
                      800.0, "closed cylinder"),
    "mug": ObjectKind(_gen_mug, "none", {"radius_m": [0.035, 0.048], "height_m": [0.08, 0.115],
                                         "wall_m": [0.004, 0.006], "handle_radius_m": [0.022, 0.032],
                                         "handle_tube_m": [0.005, 0.008], "sections": 20},
                      2000.0, "hollow cylinder with a half-ring handle (two overlapping parts)"),
    "bowl": ObjectKind(_gen_bowl, "axial_z", {"radius_m": [0.055, 0.075], "height_m": [0.04, 0.07],
                                              "wall_m": [0.004, 0.007], "foot_ratio": [0.45, 0.6],
                                              "curve_steps": 4, "sections": 20},
                       2000.0, "revolved bowl with a cavity and a flat foot"),
    "bottle": ObjectKind(_gen_bottle, "axial_z", {"radius_m": [0.025, 0.04], "height_m": [0.14, 0.2],
                                                  "neck_radius_ratio": [0.3, 0.45], "body_fraction": [0.5, 0.65],
                                                  "neck_fraction": [0.15, 0.22], "sections": 20},
                         900.0, "solid revolved bottle: body, shoulder, neck"),
    "cup": ObjectKind(_gen_cup, "axial_z", {"bottom_radius_m": [0.022, 0.032], "top_ratio": [1.25, 1.5],
                                            "height_m": [0.07, 0.12], "wall_m": [0.003, 0.005], "sections": 24},
                      1000.0, "hollow frustum cup, wider at the top"),
    "wedge": ObjectKind(_gen_wedge, "none", {"length_m": [0.07, 0.14], "width_m": [0.04, 0.08],
                                             "height_m": [0.04, 0.1], "tip_ratio": [0.05, 0.25]},
                        600.0, "ramp: a trapezoid prism, tall at one end"),
    "l_block": ObjectKind(_gen_l_block, "none", {"length_m": [0.08, 0.15], "height_m": [0.06, 0.12],
                                                 "width_m": [0.03, 0.07], "thickness_m": [0.015, 0.03]},
                          600.0, "L-shaped bracket standing on its foot"),
}


# --------------------------------------------------------------------------------------- spec file

_TOP_KEYS = {"description", "palette", "colour_jitter", "objects"}
_PROC_KEYS = {"kind", "name", "weight", "density_kg_m3", "params", "rgba"}
_MESH_KEYS = {"kind", "name", "path", "up_axis", "size_m", "symmetry", "weight", "density_kg_m3", "rgba"}
_DEFAULT_PALETTE = [[0.85, 0.2, 0.2], [0.2, 0.55, 0.85], [0.95, 0.75, 0.15], [0.25, 0.7, 0.35]]


def default_spec_path() -> Path:
    from rotenv.sim import assets
    return assets.scenes_dir() / "tabletop" / "objects.json"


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
        mesh = _load_mesh_file(str(resolved), resolved.stat().st_mtime_ns)
    except Exception as err:  # trimesh raises many types for unreadable files
        raise ObjectSpecError(f"{where}.path = {path!r}: could not load {resolved}: {err}") from err
    if len(mesh.faces) == 0 or len(mesh.faces) > MAX_USER_MESH_FACES:
        raise ObjectSpecError(f"{where}.path = {path!r}: {resolved} has {len(mesh.faces)} faces; expected 1 to "
                              f"{MAX_USER_MESH_FACES} (it is rendered and collision-checked every step: decimate it)")
    return {"path": str(resolved), "up_axis": up, "symmetry": sym, "size_m": size}


@lru_cache(maxsize=64)
def _load_mesh_file(path: str, mtime_ns: int) -> trimesh.Trimesh:
    mesh = trimesh.load(path, force="mesh", process=True)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{path} holds no triangle mesh")
    return mesh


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
        src = _load_mesh_file(entry["path"], Path(entry["path"]).stat().st_mtime_ns)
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
