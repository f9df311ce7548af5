"""A recording of a sweep for the rerun viewer (``rerun-sdk``, the optional extra ``rotenv[rerun]``).

One timeline, ``view``, over the sweep's views in plan order. Per view, in the view's camera frame (entity
``world``, OpenCV axes: right, down, forward): the point map (``world/point_map``), each object's canonical
mesh under ``world/<layer>/<object>`` placed by that entity's ``Transform3D`` (``[[s R, t], [0, 1]]``; layers
``recon``, ``gar``, ``reference``, ``truth``: docs/conventions.md, Scene files), the camera frustum and the
gravity arrow, all read from the view's GLB (:mod:`rotenv.viz.glb`); the wrist image with the 2D overlay
(``wrist``); the view's label (``view_label``); and each metric as a time series, ``metrics/<name>`` the mean
over the view's valid objects and ``metrics/<name>/<object>`` each valid object's.
"""
from __future__ import annotations

import math
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rotenv.errors import MissingDependencyError
from rotenv.viz import glb

INSTALL = "pip install 'rotenv[rerun]'"
TIMELINE = "view"


def import_rerun(needed_by: str = "a rerun recording"):
    """``rerun`` (rerun-sdk), or a :class:`MissingDependencyError` saying how to install it."""
    try:
        import rerun
    except ImportError as e:
        raise MissingDependencyError(f"{needed_by} needs rerun-sdk: {INSTALL} ({e})") from e
    return rerun


@dataclass(frozen=True)
class RecordedView:
    """One view of the recording: ``index`` on the ``view`` timeline, its ``label``, its GLB scene and wrist
    overlay picture (None where not written), ``metrics`` (name -> value, the view's mean over valid objects)
    and ``object_metrics`` (object -> name -> value)."""

    index: int
    label: str
    glb_path: Path | None
    wrist_path: Path | None
    metrics: Mapping[str, float] = field(default_factory=dict)
    object_metrics: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


def _rgba(geom) -> list[int] | None:
    mat = getattr(getattr(geom, "visual", None), "material", None)
    f = getattr(mat, "baseColorFactor", None)
    return None if f is None else [int(c) for c in np.asarray(f).ravel()[:4]]


def _log_scene(rr, rec, path: Path) -> None:
    scene = glb.read_glb(path)
    for node in scene.graph.nodes_geometry:
        T, gname = scene.graph.get(node)
        geom = scene.geometry[gname]
        ent = f"world/{node}"
        if node == glb.POINT_MAP:
            rec.log(ent, rr.Points3D(np.asarray(geom.vertices, np.float32), colors=np.asarray(geom.colors)[:, :3],
                                     radii=0.001))
        elif node == glb.FRUSTUM:
            rec.log(ent, rr.LineStrips3D([np.asarray(geom.vertices)[e.points] for e in geom.entities],
                                         colors=[255, 210, 0]))
        else:
            T = np.asarray(T, dtype=np.float64)
            rec.log(ent, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            rgba = _rgba(geom)
            rec.log(ent, rr.Mesh3D(vertex_positions=np.asarray(geom.vertices, np.float32),
                                   triangle_indices=np.asarray(geom.faces, np.uint32),
                                   **({"albedo_factor": rgba} if rgba else {})))


def _log_image(rr, rec, path: Path) -> None:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is not None:
        rec.log("wrist", rr.Image(np.ascontiguousarray(bgr[..., ::-1])))


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float, np.floating, np.integer)) and math.isfinite(float(x))


def write_recording(views: Sequence[RecordedView], path: str | Path, application_id: str = "rotenv_sweep") -> Path:
    """Write ``views`` as an ``.rrd`` file at ``path`` (replaced if there); returns the path."""
    rr = import_rerun()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    rec = rr.RecordingStream(application_id, recording_id=str(uuid.uuid4()))
    rec.save(str(tmp))
    try:
        rec.log("world", rr.ViewCoordinates.RDF, static=True)  # OpenCV camera axes
        for v in views:
            rec.set_time(TIMELINE, sequence=int(v.index))
            rec.log("view_label", rr.TextDocument(v.label))
            if v.glb_path is not None and Path(v.glb_path).exists():
                rec.log("world", rr.Clear(recursive=True))  # objects of another episode do not linger
                _log_scene(rr, rec, Path(v.glb_path))
            if v.wrist_path is not None and Path(v.wrist_path).exists():
                _log_image(rr, rec, Path(v.wrist_path))
            for name, x in v.metrics.items():
                if _finite(x):
                    rec.log(f"metrics/{name}", rr.Scalars(float(x)))
            for obj, ms in v.object_metrics.items():
                for name, x in ms.items():
                    if _finite(x):
                        rec.log(f"metrics/{name}/{obj}", rr.Scalars(float(x)))
        rec.flush()
    finally:
        rec.disconnect()
    tmp.replace(path)
    return path


__all__ = ["INSTALL", "RecordedView", "TIMELINE", "import_rerun", "write_recording"]
