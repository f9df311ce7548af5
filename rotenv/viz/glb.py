"""One view as a GLB scene file (glTF 2.0 binary, written and read with trimesh).

The scene's root node is the view's camera frame (OpenCV: x right, y down, z forward, metres); every node
below it is named: ``point_map`` (coloured points), ``<layer>/<object>`` for each object's canonical mesh
placed by a layout (``recon``: this view's, ``gar``: GAR-refined, ``reference``: the reference view's carried
by the known camera motion, ``truth``: the true pose and scale), its node transform ``[[s R, t], [0, 1]]``
(camera <- canonical), ``camera_frustum`` (lines) and ``gravity`` (an arrow along GAR's gravity cue). glTF
viewers look along -z with y up, so the view appears upside down until turned (docs/conventions.md).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from rotenv.viz import layers as L
from rotenv.viz.view_scene import ViewScene

ROOT = "camera"
POINT_MAP, FRUSTUM, GRAVITY = "point_map", "camera_frustum", "gravity"
_ALPHA = {L.TRUTH.name: 255}  # the layouts are translucent, the truth opaque
_LAYER_RGB = {lay.name: lay.rgb for lay in (*L.LAYOUT_LAYERS, L.TRUTH)}


def _material(rgb, alpha: int) -> trimesh.visual.material.PBRMaterial:
    return trimesh.visual.material.PBRMaterial(
        baseColorFactor=[*(int(c) for c in rgb), int(alpha)], alphaMode="BLEND" if alpha < 255 else "OPAQUE",
        metallicFactor=0.0, roughnessFactor=0.8, doubleSided=True)


def _coloured(mesh: trimesh.Trimesh, rgb, alpha: int) -> trimesh.Trimesh:
    m = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    m.visual = trimesh.visual.TextureVisuals(material=_material(rgb, alpha))
    return m


def arrow_mesh(start: np.ndarray, end: np.ndarray, radius_m: float = 0.004) -> trimesh.Trimesh:
    """A shaft and a cone from ``start`` to ``end`` (metres)."""
    d = np.asarray(end, float) - np.asarray(start, float)
    length = float(np.linalg.norm(d))
    head = min(0.3 * length, 0.04)
    shaft = trimesh.creation.cylinder(radius=radius_m, height=length - head, sections=12)
    shaft.apply_translation([0, 0, (length - head) / 2])
    cone = trimesh.creation.cone(radius=3 * radius_m, height=head, sections=12)
    cone.apply_translation([0, 0, length - head])
    arrow = trimesh.util.concatenate([shaft, cone])
    T = trimesh.geometry.align_vectors([0, 0, 1], d / length)
    T[:3, 3] = start
    arrow.apply_transform(T)
    return arrow


def frustum_path(corners: np.ndarray) -> trimesh.path.Path3D:
    """Lines from the optical centre to the four image corners and around them (``corners`` (5, 3))."""
    segs = [(0, k) for k in range(1, 5)] + [(1, 2), (2, 3), (3, 4), (4, 1)]
    return trimesh.load_path(np.array([[corners[a], corners[b]] for a, b in segs]))


def to_trimesh_scene(vs: ViewScene) -> trimesh.Scene:
    """The :class:`ViewScene` as a trimesh scene with the node names of the module docstring."""
    scene = trimesh.Scene(base_frame=ROOT)
    if len(vs.points_cam):
        rgba = np.hstack([vs.colors, np.full((len(vs.colors), 1), 255, np.uint8)])
        scene.add_geometry(trimesh.PointCloud(vs.points_cam, colors=rgba), node_name=POINT_MAP, geom_name=POINT_MAP)
    for m in vs.meshes:
        rgb = _LAYER_RGB[m.layer] if m.valid or m.layer == L.TRUTH.name else L.INVALID.rgb
        scene.add_geometry(_coloured(m.mesh, rgb, _ALPHA.get(m.layer, 120)), node_name=m.node_name,
                           geom_name=m.node_name, transform=m.T_cam_obj)
    path = frustum_path(vs.frustum_corners_cam())
    path.colors = np.tile([255, 210, 0, 255], (len(path.entities), 1))
    scene.add_geometry(path, node_name=FRUSTUM, geom_name=FRUSTUM)
    arrow = vs.gravity_arrow_cam()
    if arrow is not None:
        scene.add_geometry(_coloured(arrow_mesh(*arrow), (255, 0, 255), 255), node_name=GRAVITY, geom_name=GRAVITY)
    return scene


def write_glb(vs: ViewScene, path: str | Path) -> Path:
    """Write the view as a GLB file; returns its path (parent folders are made)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = to_trimesh_scene(vs).export(file_type="glb")
    tmp = path.with_name(path.name + ".part")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def read_glb(path: str | Path) -> trimesh.Scene:
    """A GLB file written by :func:`write_glb`, as a trimesh scene (vertices as written)."""
    return trimesh.load(Path(path), file_type="glb", force="scene", process=False)


def node_transform(scene: trimesh.Scene, node: str) -> np.ndarray:
    """(4, 4) root (camera) <- node of a loaded scene."""
    T, _ = scene.graph.get(node)
    return np.asarray(T, dtype=np.float64)


__all__ = ["FRUSTUM", "GRAVITY", "POINT_MAP", "ROOT", "arrow_mesh", "frustum_path", "node_transform", "read_glb",
           "to_trimesh_scene", "write_glb"]
