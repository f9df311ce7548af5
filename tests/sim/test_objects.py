"""Object assets (rotenv.sim.objects): canonical-frame invariants per entry, symmetry flags, convex parts,
determinism, object sets, user meshes, MuJoCo compilation, the default spec."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from rotenv.metrics.pointcloud import chamfer_distance, sample_surface
from rotenv.sim.canonical import symmetric_yaw_angles_rad
from rotenv.sim.objects import load_object_spec, sample_object, sample_object_set
from rotenv.sim.shapes import MAX_FACES, OBJECT_KINDS


SPEC_FILE = Path(__file__).resolve().parents[2] / "scenes" / "tabletop" / "objects.json"


@pytest.fixture(scope="module")
def spec() -> dict:
    return load_object_spec(SPEC_FILE)


def _support_margin(mesh: trimesh.Trimesh) -> float:
    """Distance (canonical units) from the centre of mass, projected down, to the edge of the support
    polygon (convex hull of the bottom vertices); positive = inside, i.e. it stands."""
    z0 = mesh.vertices[:, 2].min()
    bottom = mesh.vertices[np.abs(mesh.vertices[:, 2] - z0) < 1e-9, :2]
    hull = ConvexHull(bottom)
    return float(-(hull.equations[:, :2] @ mesh.center_mass[:2] + hull.equations[:, 2]).max())


def _entries(spec: dict) -> list[str]:
    return [e["name"] for e in spec["objects"]]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_entry_satisfies_canonical_invariants(spec, seed):
    for name in _entries(spec):
        a = sample_object(name, np.random.default_rng(seed), spec)
        m = a.canonical_mesh
        lo, hi = m.bounds
        assert np.abs(0.5 * (lo + hi)).max() < 1e-9, name
        assert abs(m.extents.max() - 1.0) < 1e-12, name
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0, name
        assert len(m.faces) <= MAX_FACES, (name, len(m.faces))
        assert m.area_faces.min() > 1e-8, name  # no degenerate triangles (MuJoCo and the renderer)
        assert abs(lo[2] + 0.5 * m.extents[2]) < 1e-12
        assert _support_margin(m) > 0.05, name  # stands upright on its canonical bottom
        p = a.physical_mesh
        assert abs(p.extents.max() - a.scale_m) < 1e-12 and np.abs(p.bounds.mean(axis=0)).max() < 1e-9
        assert 0.05 <= a.scale_m <= 0.2, (name, a.scale_m)  # tabletop sizes
        assert 0.01 < a.mass_kg < 1.5, (name, a.mass_kg)
        assert len(a.rgba) == 4 and all(0 <= c <= 1 for c in a.rgba)


def _chamfer_ratio(mesh: trimesh.Trimesh, angle_deg: float) -> float:
    """CD(rotated samples, fresh samples) / CD(samples, fresh samples): ~1 when the rotation about
    canonical Z maps the shape onto itself, clearly above 1 when it does not."""
    p, q = sample_surface(mesh, 4000, seed=0), sample_surface(mesh, 4000, seed=1)
    R = Rotation.from_euler("z", angle_deg, degrees=True).as_matrix()
    return chamfer_distance(p @ R.T, q) / chamfer_distance(p, q)


@pytest.mark.parametrize("kind", sorted(OBJECT_KINDS))
def test_symmetry_flag_matches_the_shape(spec, kind):
    a = sample_object(kind, np.random.default_rng(7), spec)
    r37, r180 = _chamfer_ratio(a.canonical_mesh, 37.0), _chamfer_ratio(a.canonical_mesh, 180.0)
    if a.symmetry == "axial_z":
        assert r37 < 1.15 and r180 < 1.15, (kind, r37, r180)
    elif a.symmetry == "z2":
        assert r37 > 1.5 and r180 < 1.15, (kind, r37, r180)
    else:
        assert r37 > 1.5 and r180 > 1.5, (kind, r37, r180)
    yaw = symmetric_yaw_angles_rad(a.symmetry)
    assert (yaw is None) == (a.symmetry == "axial_z")


def test_convex_parts_cover_the_shape(spec):
    for kind in ("mug", "l_block"):
        a = sample_object(kind, np.random.default_rng(4), spec)
        assert len(a.convex_parts) == 2
        hulls = [ConvexHull(p.vertices) for p in a.convex_parts]
        pts = sample_surface(a.canonical_mesh, 2000, seed=0)
        inside = np.zeros(len(pts), bool)
        for h in hulls:
            inside |= (pts @ h.equations[:, :3].T + h.equations[:, 3]).max(axis=1) < 1e-6
        assert inside.all(), kind
        assert all(p.is_convex for p in a.physical_convex_parts)
    box = sample_object("box", np.random.default_rng(4), spec)
    assert box.convex_parts == () and len(box.physical_convex_parts) == 1


def _fingerprint(objs):
    return [(o.name, o.kind, o.canonical_mesh.vertices.tobytes(), o.canonical_mesh.faces.tobytes(), o.scale_m,
             o.rgba, o.mass_kg) for o in objs]


def test_seeded_determinism_and_no_global_rng(spec):
    np.random.seed(5)
    state = np.random.get_state()[1].copy()
    a = sample_object_set(np.random.default_rng(42), 6, spec)
    b = sample_object_set(np.random.default_rng(42), 6, spec)
    c = sample_object_set(np.random.default_rng(43), 6, spec)
    assert _fingerprint(a) == _fingerprint(b)
    assert _fingerprint(a) != _fingerprint(c)
    assert np.array_equal(np.random.get_state()[1], state)  # only the passed rng is used


def test_object_sets_mix_kinds_and_have_unique_names(spec):
    for seed in range(10):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(4, 7))
        objs = sample_object_set(rng, n, spec)
        names = [o.name for o in objs]
        assert len(objs) == n and len(set(names)) == n
        assert len({o.name.rsplit("_", 1)[0] for o in objs}) == n  # distinct entries while there are enough
        assert len({o.rgba for o in objs}) == n
    many = sample_object_set(np.random.default_rng(0), 14, spec)
    assert len({o.name for o in many}) == 14 and any(o.name.endswith("_1") for o in many)
    seen = {o.kind for s in range(12) for o in sample_object_set(np.random.default_rng(s), 5, spec)}
    assert "mesh" in seen  # the example user mesh has a weight and turns up


def test_shipped_user_mesh_loads_canonicalised(spec):
    entry = next(e for e in spec["objects"] if e["kind"] == "mesh")
    raw = trimesh.load(entry["path"], force="mesh")
    a = sample_object(entry["name"], np.random.default_rng(0), spec)
    assert a.kind == "mesh" and a.symmetry == entry["symmetry"]
    assert entry["size_m"][0] <= a.scale_m <= entry["size_m"][1]
    # the file is Y-up: its Y extent becomes canonical Z, and the drill stands on its battery pack
    assert a.canonical_mesh.extents[2] == pytest.approx(raw.extents[1] / raw.extents.max())
    assert _support_margin(a.canonical_mesh) > 0.05


def test_user_mesh_from_own_folder(tmp_path):
    (tmp_path / "meshes").mkdir()
    cone = trimesh.creation.cone(radius=30.0, height=80.0, sections=16)  # millimetres, Z-up
    cone.export(tmp_path / "meshes" / "cone.stl")
    shutil.copy(SPEC_FILE.parent / "meshes" / "example_drill.obj", tmp_path / "drill.obj")
    (tmp_path / "objects.json").write_text(json.dumps({"objects": [
        {"kind": "mesh", "name": "cone", "path": "meshes/cone.stl", "size_m": [0.1, 0.1], "symmetry": "axial_z"},
        {"kind": "mesh", "name": "drill", "path": str(tmp_path / "drill.obj"), "up_axis": "y", "size_m": [0.12, 0.14]},
        {"kind": "can", "weight": 0.0},
    ]}))
    spec = load_object_spec(tmp_path / "objects.json")
    a = sample_object("cone", np.random.default_rng(0), spec)
    assert a.scale_m == pytest.approx(0.1) and a.symmetry == "axial_z"
    assert np.allclose(a.canonical_mesh.extents, (0.75, 0.75, 1.0), atol=1e-6)
    assert a.mass_kg == pytest.approx(600 * a.physical_mesh.volume)
    objs = sample_object_set(np.random.default_rng(0), 2, spec)
    assert sorted(o.name for o in objs) == ["cone_0", "drill_0"]  # weight 0 is never drawn


def test_meshes_compile_in_mujoco(spec):
    mujoco = pytest.importorskip("mujoco")
    ms = mujoco.MjSpec()
    for i, name in enumerate(_entries(spec)):
        a = sample_object(name, np.random.default_rng(0), spec)
        p = a.physical_mesh
        ms.add_mesh(name=f"m{i}", uservert=p.vertices.ravel().tolist(), userface=p.faces.ravel().tolist())
        body = ms.worldbody.add_body(name=a.name, pos=[0.3 * i, 0, 0.1])
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"m{i}", mass=a.mass_kg)
    model = ms.compile()
    assert model.nmesh == len(spec["objects"])


def test_default_spec_is_the_tabletop_set(spec):
    default = load_object_spec()
    assert [e["name"] for e in default["objects"]] == _entries(spec)
    a = sample_object("can", np.random.default_rng(0))  # spec=None -> the default set
    assert a.kind == "can" and a.symmetry == "axial_z"
