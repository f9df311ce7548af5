"""PLY meshes as BOP ships its models: ASCII, vertex positions and vertex normals, triangles.

BOP's format document (github thodan/bop_toolkit ``docs/bop_datasets_format.md``, "3D object models"): models
are PLY (ascii) files and "all models include vertex normals", computed (with MeshLab) as the angle-weighted
sum of the normals of the faces incident to a vertex (Thurrner and Wuthrich 1998). The header is the one the
toolkit's ``inout.save_ply2`` writes (``property float x..nz``, ``property list uchar int vertex_indices``),
which its ``inout.load_ply`` and its renderers read.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) unit vertex normals: per vertex the sum of its faces' unit normals, each weighted by the face's
    angle at that vertex (outward for an outward-wound mesh). A vertex of no face gets (0, 0, 0)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    out = np.zeros_like(v)
    tri = v[f]  # (F, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    for k in range(3):
        a = tri[:, (k + 1) % 3] - tri[:, k]
        b = tri[:, (k + 2) % 3] - tri[:, k]
        cos = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        np.add.at(out, f[:, k], n * np.arccos(np.clip(cos, -1.0, 1.0))[:, None])
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray | None = None) -> None:
    """An ASCII PLY: ``vertices`` (V, 3), ``faces`` (F, 3) and vertex ``normals`` (V, 3; default
    :func:`vertex_normals`). Coordinates with 10 significant digits (the file's unit is the caller's: BOP mm)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    nrm = vertex_normals(v, f) if normals is None else np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    head = ["ply", "format ascii 1.0", f"element vertex {len(v)}", "property float x", "property float y",
            "property float z", "property float nx", "property float ny", "property float nz",
            f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    rows = [" ".join(f"{x:.10g}" for x in (*p, *q)) for p, q in zip(v, nrm)]
    rows += [f"3 {a} {b} {c}" for a, b, c in f]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text("\n".join(head + rows) + "\n")


__all__ = ["vertex_normals", "write_ply"]
