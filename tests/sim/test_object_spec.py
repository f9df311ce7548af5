"""rotenv.sim.object_spec: bad object specs and mesh entries raise errors that say what is wrong."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from rotenv.sim.object_spec import ObjectSpecError
from rotenv.sim.objects import load_object_spec, sample_object


SPEC_FILE = Path(__file__).resolve().parents[2] / "scenes" / "tabletop" / "objects.json"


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
