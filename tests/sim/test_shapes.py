"""rotenv.sim.shapes: the required object kinds exist, and random parameter draws stay valid."""
from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from rotenv.sim.canonical import SYMMETRIES, canonicalize
from rotenv.sim.shapes import MAX_FACES, OBJECT_KINDS


def _support_margin(mesh: trimesh.Trimesh) -> float:
    """Distance (canonical units) from the centre of mass, projected down, to the edge of the support
    polygon (convex hull of the bottom vertices); positive = inside, i.e. it stands."""
    z0 = mesh.vertices[:, 2].min()
    bottom = mesh.vertices[np.abs(mesh.vertices[:, 2] - z0) < 1e-9, :2]
    hull = ConvexHull(bottom)
    return float(-(hull.equations[:, :2] @ mesh.center_mass[:2] + hull.equations[:, 2]).max())


def test_registry_has_the_required_kinds():
    assert {"box", "can", "mug", "bowl", "bottle", "cup", "wedge", "l_block"} <= set(OBJECT_KINDS)
    asym = [k for k, v in OBJECT_KINDS.items() if v.symmetry == "none"]
    assert {"mug", "wedge", "l_block"} <= set(asym)
    for kind in OBJECT_KINDS.values():
        assert kind.symmetry in SYMMETRIES


def test_random_parameter_draws_stay_valid_and_stable():
    rng = np.random.default_rng(123)
    for kind_name, kind in OBJECT_KINDS.items():
        for _ in range(15):
            m, _ = canonicalize(kind(rng))
            assert m.is_watertight and m.volume > 0 and len(m.faces) <= MAX_FACES, kind_name
            assert _support_margin(m) > 0.05, kind_name
