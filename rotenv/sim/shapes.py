"""Procedural object kinds (:data:`OBJECT_KINDS`): seeded mesh generators in metres, upright (+Z).

Every kind rests stably on its flat bottom (after canonicalisation, at ``z = -0.5 * extent_z`` of the
canonical mesh, :mod:`rotenv.sim.canonical`) and has at most :data:`MAX_FACES` faces.

Construction (no boolean engine is a dependency: trimesh's booleans need ``manifold3d``, which rotenv does
not install, and geometry must not change with what happens to be installed):

- every kind is one watertight, outward-wound solid, except ``mug`` (and the shipped example drill),
  which is a *union of overlapping watertight parts*, concatenated: the mug's hollow revolved body and a
  handle tube whose end caps are sunk into the body wall. The result is still watertight (each part is
  closed) and renders correctly; ``volume`` and ``center_mass`` count the tiny overlap twice, and
  ``sample_surface`` sees the hidden handle-end faces inside the wall (about 1 % of the area).
- ``bowl``, ``mug`` and ``cup`` have real cavities. MuJoCo collides with a mesh's convex hull, which
  fills them; a generator leaves a better decomposition, where one is cheap (mug: body + handle, l_block:
  two boxes), as convex hulls in the mesh's ``metadata["convex_parts"]`` (they become
  ``ObjectAsset.convex_parts``).

All randomness comes from the ``np.random.Generator`` passed in: the same seed gives identical meshes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import trimesh

MAX_FACES = 600  # budget for procedural kinds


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
