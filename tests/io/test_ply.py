"""rotenv.io.ply: BOP's PLY models -- angle-weighted vertex normals (a box's corners point along its
diagonals whatever the triangulation), ASCII files that trimesh reads back."""
from __future__ import annotations

import numpy as np
import trimesh

from rotenv.io.ply import vertex_normals, write_ply


def test_box_corner_normals_are_the_diagonals(tmp_path):
    box = trimesh.creation.box(extents=(2.0, 3.0, 5.0))
    n = vertex_normals(box.vertices, box.faces)
    # each corner touches 3 faces with 90 degrees each (split into triangles or not): the diagonal
    np.testing.assert_allclose(n, np.sign(box.vertices) / np.sqrt(3), atol=1e-12)
    write_ply(tmp_path / "b.ply", box.vertices * 10, box.faces)
    text = (tmp_path / "b.ply").read_text()
    assert text.startswith("ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\n")
    m = trimesh.load(tmp_path / "b.ply", process=False)
    np.testing.assert_allclose(m.vertices, box.vertices * 10, atol=1e-9)
    np.testing.assert_array_equal(m.faces, box.faces)
    rows = np.array([[float(x) for x in ln.split()] for ln in text.split("end_header\n")[1].splitlines()[:8]])
    np.testing.assert_allclose(rows[:, 3:], n, atol=1e-9)
