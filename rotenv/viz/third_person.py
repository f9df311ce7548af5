"""A third-person picture of a simulated view: an outside camera over the table, drawn by MuJoCo itself.

The reconstructed meshes go into a *copy* of the episode's scene (``Scene.mjspec``) as translucent ghosts
(no collision, no mass) at each layout's pose in the world, ``X_world = R_world_cam (s R C + t) + p_world_cam``,
next to the true objects the scene already holds (drawn grey in the copy, so the ghosts' colours stand out);
the wrist camera's frustum is drawn as thin yellow lines (in the picture where the camera is in frame).
The copy is compiled, posed with the scene's ``qpos`` and rendered headless with rotenv's own renderer
(:class:`rotenv.sim.render.SceneRenderer`, which picks EGL or OSMesa itself). A legend names every colour.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from rotenv.errors import InvalidConfigError, UsageError
from rotenv.sim.render import RenderConfig, SceneRenderer
from rotenv.viz import layers as L
from rotenv.viz.legend import draw_legend
from rotenv.viz.view_scene import ViewScene

CAMERA_NAME = "rotenv_third_person"
GHOST_ALPHA = 0.4
FRUSTUM_RGBA = (1.0, 0.82, 0.0, 1.0)
#: the frustum's depth in the picture, metres (short: it marks where the wrist camera is and where it looks)
FRUSTUM_DEPTH_M = 0.06


@dataclass(frozen=True)
class ThirdPersonCamera:
    """Where the outside camera is: on a sphere about the objects' centroid (world frame, z up), at
    ``azimuth_deg`` about +z from the world +x axis and ``elevation_deg`` above the table; ``fovy_deg`` its
    vertical field of view; ``distance_m`` None: far enough that every object fits the picture."""

    azimuth_deg: float = 150.0
    elevation_deg: float = 40.0
    distance_m: float | None = None
    fovy_deg: float = 45.0

    def __post_init__(self) -> None:
        if not ((self.distance_m is None or 0.05 <= self.distance_m <= 20) and -89 <= self.elevation_deg <= 89 and 5 <= self.fovy_deg <= 150):
            raise InvalidConfigError(f"third-person camera: distance_m in [0.05, 20], elevation_deg in [-89, 89], "
                                     f"fovy_deg in [5, 150]; got {self}")

    def pose(self, look_at: np.ndarray, radius_m: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), MuJoCo quaternion (4,)) of the camera looking at ``look_at`` (MuJoCo cameras look
        along their -z with +y up); ``radius_m``: the radius about ``look_at`` to fit when ``distance_m`` is None."""
        az, el = np.radians(self.azimuth_deg), np.radians(self.elevation_deg)
        dist = self.distance_m or 1.1 * radius_m / np.sin(np.radians(self.fovy_deg) / 2)
        offset = dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        pos = np.asarray(look_at, dtype=np.float64) + offset
        back = offset / np.linalg.norm(offset)  # camera +z
        x = np.cross([0.0, 0.0, 1.0], back)
        x /= np.linalg.norm(x)
        y = np.cross(back, x)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.column_stack([x, y, back]).ravel())
        return pos, quat


def _split_scale(T: np.ndarray) -> tuple[np.ndarray, float]:
    """(R, s) of ``T[:3, :3] = s R`` (R projected onto SO(3))."""
    M = np.asarray(T[:3, :3], dtype=np.float64)
    s = float(np.cbrt(np.linalg.det(M)))
    U, _, Vt = np.linalg.svd(M / s)
    return U @ Vt, s


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


def ghost_name(layer: str, object_name: str) -> str:
    """The MuJoCo name of the ghost geom of ``object_name`` placed by ``layer``."""
    return f"rotenv_ghost_{layer}_{object_name}"


def ghost_spec(spec: mujoco.MjSpec, vs: ViewScene, layers: Sequence[str], camera: ThirdPersonCamera,
               look_at: np.ndarray, radius_m: float = 0.2) -> mujoco.MjSpec:
    """A copy of ``spec`` with the ``layers`` of ``vs`` as translucent ghost geoms in the world, the wrist
    frustum and the outside camera :data:`CAMERA_NAME`; ``spec`` itself is not changed."""
    ghost = spec.copy()
    for g in ghost.geoms:  # the true objects in neutral grey, so that the ghosts' colours stand out
        if g.name.endswith("_geom") and g.type == mujoco.mjtGeom.mjGEOM_MESH and g.parent.name + "_geom" == g.name:
            g.rgba = [c / 255 for c in L.TRUTH.rgb] + [1.0]
    wb = ghost.worldbody
    R_wc, p_wc = vs.R_world_cam, vs.p_world_cam
    rgb_of = {lay.name: lay.rgb for lay in L.LAYOUT_LAYERS}
    for m in (x for x in vs.meshes if x.layer in layers):
        R, s = _split_scale(m.T_cam_obj)
        mesh_name = f"{ghost_name(m.layer, m.object_name)}_mesh"
        me = ghost.add_mesh(name=mesh_name, uservert=(s * np.asarray(m.mesh.vertices, np.float64)).ravel().tolist(),
                            userface=np.asarray(m.mesh.faces, np.int32).ravel().tolist())
        me.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # open or flat meshes compile too
        rgb = rgb_of[m.layer] if m.valid else L.INVALID.rgb
        wb.add_geom(name=ghost_name(m.layer, m.object_name), type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh_name,
                    pos=(R_wc @ m.T_cam_obj[:3, 3] + p_wc).tolist(), quat=_quat(R_wc @ R).tolist(),
                    rgba=[c / 255 for c in rgb] + [GHOST_ALPHA], contype=0, conaffinity=0, mass=0.0, density=0.0)
    corners = vs.frustum_corners_cam(FRUSTUM_DEPTH_M) @ R_wc.T + p_wc
    for j, (a, b) in enumerate([(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (2, 3), (3, 4), (4, 1)]):
        wb.add_geom(name=f"rotenv_frustum{j}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.001, 0, 0],
                    fromto=np.concatenate([corners[a], corners[b]]).tolist(), rgba=list(FRUSTUM_RGBA),
                    contype=0, conaffinity=0, mass=0.0, density=0.0)
    pos, quat = camera.pose(look_at, radius_m)
    wb.add_camera(name=CAMERA_NAME, pos=pos.tolist(), quat=quat.tolist(), fovy=camera.fovy_deg)
    return ghost


def legend_entries(layers: Sequence[str], any_invalid: bool) -> list[tuple[str, tuple[int, int, int]]]:
    """The legend of a third-person picture that shows ``layers``."""
    entries = [("true objects (solid grey)", L.TRUTH.rgb)]
    entries += [(f"ghost: {lay.label}", lay.rgb) for lay in L.LAYOUT_LAYERS if lay.name in layers]
    if any_invalid:
        entries.append((f"ghost: {L.INVALID.label}", L.INVALID.rgb))
    entries.append(("wrist camera frustum", tuple(int(255 * c) for c in FRUSTUM_RGBA[:3])))
    return entries


def render_third_person(scene, vs: ViewScene, width: int = 640, height: int = 480,
                        layers: Sequence[str] = (L.REFERENCE.name, L.CURRENT.name),
                        camera: ThirdPersonCamera = ThirdPersonCamera(), profile: str = "quality",
                        legend: bool = True) -> np.ndarray:
    """(height, width, 3) uint8: ``scene`` (a :class:`rotenv.sim.scene.Scene` in its current state) seen from
    ``camera``, with the ``layers`` of ``vs`` (the same view, :func:`~rotenv.viz.view_scene.view_scene_from_env`)
    as ghosts and a legend."""
    if getattr(scene, "mjspec", None) is None:
        raise UsageError("the third-person picture needs a simulated scene built by rotenv (Scene.mjspec); this view "
                         "source has none (recorded frames have no MuJoCo scene)")
    unknown = sorted(set(layers) - {lay.name for lay in L.LAYOUT_LAYERS})
    if unknown:
        raise InvalidConfigError(f"unknown ghost layer(s) {unknown}; known: {[lay.name for lay in L.LAYOUT_LAYERS]}")
    if len(scene.body_ids):
        centres = scene.data.xpos[scene.body_ids]
        look_at = centres.mean(axis=0)
        sizes = [0.5 * float(a.scale_m) for a in scene.objects]
        radius = float(np.max(np.linalg.norm(centres - look_at, axis=1) + np.asarray(sizes)))
    else:
        look_at, radius = np.array([*scene.spec.placement_center_xy, 0.0]), 0.2
    model = ghost_spec(scene.mjspec, vs, layers, camera, look_at, max(radius, 0.08)).compile()
    data = mujoco.MjData(model)
    data.qpos[:] = scene.data.qpos  # the ghosts are world geoms: the joints are the scene's
    mujoco.mj_forward(model, data)
    renderer = SceneRenderer(model, RenderConfig(width, height, profile), np.zeros(model.ngeom, np.int32))
    try:
        rgb = renderer.render(data, model.camera(CAMERA_NAME).id).rgb
    finally:
        renderer.close()
    if legend:
        shown = [m for m in vs.meshes if m.layer in layers]
        draw_legend(rgb, legend_entries(layers, any(not m.valid for m in shown)))
    return rgb


__all__ = ["CAMERA_NAME", "ThirdPersonCamera", "ghost_name", "ghost_spec", "legend_entries", "render_third_person"]
