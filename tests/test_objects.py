"""Object assets: canonical-frame invariants per kind, symmetry flags, determinism, user meshes, spec errors."""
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
from rotenv.sim.canonical import SYMMETRIES, canonicalize, symmetric_yaw_angles_rad
from rotenv.sim.object_spec import ObjectSpecError
from rotenv.sim.objects import load_object_spec, sample_object, sample_object_set
from rotenv.sim.shapes import MAX_FACES, OBJECT_KINDS

SPEC_FILE = Path(__file__).resolve().parents[1] / "scenes" / "tabletop" / "objects.json"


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


def test_registry_has_the_required_kinds():
    assert {"box", "can", "mug", "bowl", "bottle", "cup", "wedge", "l_block"} <= set(OBJECT_KINDS)
    asym = [k for k, v in OBJECT_KINDS.items() if v.symmetry == "none"]
    assert {"mug", "wedge", "l_block"} <= set(asym)
    for kind in OBJECT_KINDS.values():
        assert kind.symmetry in SYMMETRIES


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


def test_random_parameter_draws_stay_valid_and_stable():
    rng = np.random.default_rng(123)
    for kind_name, kind in OBJECT_KINDS.items():
        for _ in range(15):
            m, _ = canonicalize(kind(rng))
            assert m.is_watertight and m.volume > 0 and len(m.faces) <= MAX_FACES, kind_name
            assert _support_margin(m) > 0.05, kind_name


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


def test_canonicalize_analytic_box_with_y_up():
    m = trimesh.creation.box(extents=(2.0, 4.0, 1.0))
    m.apply_translation((5.0, -3.0, 7.0))
    c, s = canonicalize(m, up_axis="y")
    assert s == pytest.approx(4.0)
    assert np.allclose(c.extents, (0.5, 0.25, 1.0)) and np.allclose(c.bounds.mean(axis=0), 0)
    assert c.volume == pytest.approx(2 * 4 * 1 / 64)
    with pytest.raises(ValueError, match="known up axis"):
        canonicalize(m, up_axis="w")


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


def _write(tmp_path: Path, objects: list, **top) -> Path:
    f = tmp_path / "objects.json"
    f.write_text(json.dumps({"objects": objects, **top}))
    return f


@pytest.mark.parametrize("objects,top,match", [
    ([{"kind": "mugg"}], {}, r"unknown object kind 'mugg'.*bottle, bowl, box, can, cup.*objects\[0\]\.kind"),
    ([{"kind": "mesh", "name": "x", "path": "nope/x.obj", "size_m": [0.1, 0.2]}], {},
     r"objects\[0\]\.path = 'nope/x.obj' resolves to .*nope/x\.obj, which does not exist"),
    ([{"kind": "mesh", "name": "x", "path": "x.fbx", "size_m": [0.1, 0.2]}], {}, r"unsupported file type '\.fbx'"),
    ([{"kind": "box", "params": {"length_m": [0.2, 0.1]}}], {}, r"params\.length_m = \[0\.2, 0\.1\].*min <= max"),
    ([{"kind": "box", "params": {"lenght_m": 0.1}}], {}, r"unknown box parameter 'lenght_m'.*height_m, length_m"),
    ([{"kind": "can", "params": {"sections": 10}}], {}, r"params\.sections = 10: expected a multiple of 4"),
    ([{"kind": "can", "colour": [1, 0, 0]}], {}, r"unknown field 'colour'; allowed: density_kg_m3"),
    ([{"kind": "can"}, {"kind": "can"}], {}, r"name = 'can': names must be unique"),
    ([{"kind": "mesh", "path": "x.obj"}], {}, r"objects\[0\]\.name = None: expected an identifier"),
    ([{"kind": "can", "weight": 0}], {}, r"every object weight is 0"),
    ([{"kind": "can", "rgba": [2, 0, 0]}], {}, r"objects\[0\]\.rgba = 2"),
    ([], {}, r"objects = \[\]: expected a non-empty list"),
    ([{"kind": "can"}], {"palette": [[0.1, 0.2]]}, r"palette\[0\] = \[0\.1, 0\.2\]"),
    ([{"kind": "bottle", "params": {"body_fraction": 0.7, "neck_fraction": 0.3}}], {},
     r"objects\[0\] \(bottle\): its params give no valid mesh: .*body_fraction \+ neck_fraction = 1\.000"),
    ([{"kind": "can", "params": {"radius_m": [0.02, 5]}}], {}, r"params\.radius_m\[1\] = 5: expected a number in"),
])
def test_bad_specs_raise_clear_errors(tmp_path, objects, top, match):
    with pytest.raises(ValueError, match=match):
        load_object_spec(_write(tmp_path, objects, **top))


def test_bad_mesh_entry_fields(tmp_path):
    trimesh.creation.box().export(tmp_path / "b.obj")
    base = {"kind": "mesh", "name": "b", "path": "b.obj", "size_m": [0.1, 0.2]}
    for patch, match in [({"up_axis": "w"}, r"up_axis = 'w': expected one of z, -z, y"),
                         ({"symmetry": "radial"}, r"symmetry = 'radial': expected one of none, z2, axial_z"),
                         ({"size_m": [0.1]}, r"size_m = \[0\.1\]: expected \[min, max\]")]:
        with pytest.raises(ObjectSpecError, match=match):
            load_object_spec(_write(tmp_path, [{**base, **patch}]))
    with pytest.raises(ObjectSpecError, match="missing size_m"):
        load_object_spec(_write(tmp_path, [{k: v for k, v in base.items() if k != "size_m"}]))
    with pytest.raises(ObjectSpecError, match="which does not exist"):
        load_object_spec(tmp_path / "absent.json")
    with pytest.raises(ValueError, match="unknown object kind 'teapot'"):
        sample_object("teapot", np.random.default_rng(0), load_object_spec(SPEC_FILE))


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
