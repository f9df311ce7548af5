"""Build, randomise and settle a tabletop scene around the Panda (MuJoCo model + ground truth).

A scene is data (``scenes/<name>/scene.json``): table, placement region, lights, the wrist camera's reach
pose and the object set (``objects.json``, see :mod:`rotenv.sim.objects`; schema: :mod:`rotenv.sim.object_spec`). :func:`build_scene` draws the
objects from the env's ``np_random`` only, places them without overlap (bounding circles in the table
plane), compiles one MuJoCo model, drives the arm to the reach pose and steps physics until every object
is at rest. Each object is one free body whose frame *is* its canonical frame (docs/conventions.md): origin at
the bounding-box centre, +Z upright, mesh vertices = ``scale_m * canonical``.

The arm's geoms do not collide with the scene: the arm is the camera carrier, and the reach pose keeps it
clear of the table and the objects.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from rotenv.sim import assets
from rotenv.errors import UnknownNameError, InvalidSceneError
from rotenv.sim import objects as objects_mod
from rotenv.sim import robot


@dataclass(frozen=True)
class SceneSpec:
    """A scene definition read from ``scene.json`` (metres, radians unless the name says otherwise)."""

    name: str
    folder: Path
    num_objects: tuple[int, int]
    object_spec: dict
    table_center_xy: tuple[float, float]
    table_size_xy: tuple[float, float]
    table_thickness_m: float
    table_rgba: tuple[float, float, float, float]
    placement_center_xy: tuple[float, float]
    placement_half_extent_xy: tuple[float, float]
    placement_margin_m: float
    camera_position: tuple[float, float, float]
    camera_look_at: tuple[float, float, float]
    camera_up_hint: tuple[float, float, float]
    lights: tuple[dict, ...]
    settle_timestep_s: float
    settle_min_time_s: float
    settle_max_time_s: float
    settle_lin_vel_tol: float
    settle_ang_vel_tol: float


def available_scenes() -> list[str]:
    return sorted(p.parent.name for p in assets.scenes_dir().glob("*/scene.json"))


def load_scene_spec(scene: str | Path, num_objects: int | tuple[int, int] | None = None) -> SceneSpec:
    """Read a scene by name (a folder of ``scenes/``) or by path to a folder / ``scene.json``."""
    path = Path(scene)
    if path.suffix == ".json" and path.is_file():
        file = path
    elif (path / "scene.json").is_file():
        file = path / "scene.json"
    elif (assets.scenes_dir() / str(scene) / "scene.json").is_file():
        file = assets.scenes_dir() / str(scene) / "scene.json"
    else:
        raise UnknownNameError("scene", str(scene), available_scenes(),
                               hint="or a path to a folder holding scene.json")
    try:
        raw = json.loads(file.read_text())
        t, p, c, s = raw["table"], raw["placement"], raw["camera"], raw["settle"]
        n = raw["num_objects"] if num_objects is None else num_objects
        n = (int(n), int(n)) if np.isscalar(n) else (int(n[0]), int(n[1]))
        obj_file = file.parent / raw.get("objects", "objects.json")
        spec = SceneSpec(
            name=raw.get("name", file.parent.name), folder=file.parent, num_objects=n,
            object_spec=objects_mod.load_object_spec(obj_file),
            table_center_xy=tuple(t["center_xy"]), table_size_xy=tuple(t["size_xy"]),
            table_thickness_m=float(t["thickness_m"]), table_rgba=tuple(t["rgba"]),
            placement_center_xy=tuple(p["center_xy"]), placement_half_extent_xy=tuple(p["half_extent_xy"]),
            placement_margin_m=float(p["margin_m"]),
            camera_position=tuple(c["position"]), camera_look_at=tuple(c["look_at"]),
            camera_up_hint=tuple(c["image_up_hint"]), lights=tuple(raw.get("lights", [])),
            settle_timestep_s=float(s["timestep_s"]), settle_min_time_s=float(s["min_time_s"]),
            settle_max_time_s=float(s["max_time_s"]), settle_lin_vel_tol=float(s["lin_vel_tol"]),
            settle_ang_vel_tol=float(s["ang_vel_tol"]),
        )
    except KeyError as e:
        raise InvalidSceneError(f"{file}: missing field {e}; see scenes/tabletop/scene.json for the schema") from e
    if not (1 <= spec.num_objects[0] <= spec.num_objects[1] <= 12):
        raise InvalidSceneError(f"num_objects must satisfy 1 <= min <= max <= 12, got {spec.num_objects}")
    return spec


@dataclass
class Scene:
    """A compiled, settled scene. ``objects[i]`` is instance id ``i + 1`` in segmentations."""

    spec: SceneSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    objects: list  # list[objects_mod.ObjectAsset]
    body_ids: np.ndarray  # (N,) MuJoCo body id of each object
    geom_instance: np.ndarray  # (ngeom,) instance id per geom, 0 for non-objects
    camera_id: int
    arm_qpos: np.ndarray  # (7,) reach pose
    settle_time_s: float
    settled: bool
    info: dict = field(default_factory=dict)
    #: the MjSpec the model was compiled from (a copy of it can be extended and recompiled, e.g. with the
    #: ghost meshes of :mod:`rotenv.viz.third_person`); not to be changed in place
    mjspec: mujoco.MjSpec | None = None

    def object_pose_world(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(R_world_obj (3,3), p_world_obj (3,)) of object i's canonical frame."""
        b = self.body_ids[i]
        return self.data.xmat[b].reshape(3, 3).copy(), self.data.xpos[b].copy()


def _place(spec: SceneSpec, assets_: list, rng: np.random.Generator) -> list[tuple[np.ndarray, float]]:
    """Non-overlapping (xy, yaw) per object: rejection sampling of bounding circles in the region."""
    cx, cy = spec.placement_center_xy
    hx, hy = spec.placement_half_extent_xy
    radii = [0.5 * float(np.hypot(*a.physical_mesh.extents[:2])) for a in assets_]
    for _attempt in range(30):  # restart the whole layout when one object finds no room
        placed: list[tuple[np.ndarray, float]] = []
        for r in radii:
            for _ in range(100):
                xy = np.array([cx + rng.uniform(-hx, hx), cy + rng.uniform(-hy, hy)])
                if all(np.linalg.norm(xy - q) >= r + rq + spec.placement_margin_m
                       for (q, _), rq in zip(placed, radii)):
                    placed.append((xy, float(rng.uniform(-np.pi, np.pi))))
                    break
            else:
                break
        if len(placed) == len(assets_):
            return placed
    raise InvalidSceneError(
        f"could not place {len(assets_)} objects (bounding radii {np.round(radii, 3).tolist()} m) without overlap "
        f"in the region +-{spec.placement_half_extent_xy} m; use fewer objects or a larger placement region")


def build_scene(spec: SceneSpec, rng: np.random.Generator) -> Scene:
    """Draw objects, compile the model, put the arm in the reach pose and settle. Uses only ``rng``."""
    n = int(rng.integers(spec.num_objects[0], spec.num_objects[1] + 1))
    for redraw in range(20):  # a set too large for the region is redrawn (deterministically, from rng)
        objs = objects_mod.sample_object_set(rng, n, spec.object_spec)
        try:
            poses = _place(spec, objs, rng)
            break
        except InvalidSceneError:
            if redraw == 19:
                raise

    mj = robot.panda_spec()
    mj.option.timestep = spec.settle_timestep_s
    for g in mj.geoms:  # the arm carries the camera; it does not touch the scene
        g.contype = 0
        g.conaffinity = 0
    wb = mj.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                pos=[0, 0, -0.75], rgba=[0.35, 0.36, 0.38, 1])
    tx, ty = spec.table_center_xy
    sx, sy = spec.table_size_xy
    th = spec.table_thickness_m
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[sx / 2, sy / 2, th / 2],
                pos=[tx, ty, -th / 2], rgba=list(spec.table_rgba), friction=[1.0, 0.01, 0.001])
    for k, light in enumerate(spec.lights):
        wb.add_light(name=f"light{k}", pos=light["pos"], dir=light["dir"],
                     diffuse=light.get("diffuse", [0.6, 0.6, 0.6]),
                     ambient=light.get("ambient", [0.1, 0.1, 0.1]),
                     specular=light.get("specular", [0.1, 0.1, 0.1]),
                     type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL if light.get("directional", True)
                     else mujoco.mjtLightType.mjLIGHT_SPOT)
    for a, (xy, yaw) in zip(objs, poses):
        mesh = a.physical_mesh
        mj.add_mesh(name=f"{a.name}_mesh", uservert=mesh.vertices.astype(np.float64).ravel().tolist(),
                    userface=mesh.faces.astype(np.int32).ravel().tolist())
        z0 = -mesh.bounds[0, 2] + 0.004  # drop from 4 mm above the table
        body = wb.add_body(name=a.name, pos=[xy[0], xy[1], z0], quat=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        body.add_freejoint(name=f"{a.name}_free")
        body.add_geom(name=f"{a.name}_geom", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{a.name}_mesh",
                      rgba=list(a.rgba), mass=a.mass_kg, friction=[1.0, 0.01, 0.001], condim=4)
    model = mj.compile()
    data = mujoco.MjData(model)

    body_ids = np.array([model.body(a.name).id for a in objs], dtype=np.int64)
    geom_instance = np.zeros(model.ngeom, dtype=np.int32)
    for i, b in enumerate(body_ids):
        geom_instance[model.geom_bodyid == b] = i + 1
    cam_id = model.camera(robot.CAMERA_NAME).id

    q_reach = robot.look_at_qpos(model, data, np.array(spec.camera_position), np.array(spec.camera_look_at),
                                 np.array(spec.camera_up_hint))
    arm_q_adr = np.array([model.joint(j).qposadr[0] for j in robot.ARM_JOINTS])
    arm_v_adr = np.array([model.joint(j).dofadr[0] for j in robot.ARM_JOINTS])
    data.qpos[arm_q_adr] = q_reach
    act_ids = [i for i in range(model.nu)]
    data.ctrl[act_ids] = q_reach[: model.nu]
    mujoco.mj_forward(model, data)

    settled, t = _settle(spec, model, data, body_ids, arm_q_adr, arm_v_adr, q_reach)
    return Scene(spec=spec, model=model, data=data, objects=objs, body_ids=body_ids,
                 geom_instance=geom_instance, camera_id=cam_id, arm_qpos=q_reach, settle_time_s=t,
                 settled=settled, mjspec=mj)


def _settle(spec, model, data, body_ids, arm_q_adr, arm_v_adr, q_arm) -> tuple[bool, float]:
    """Step physics until every object is at rest; the arm is pinned at its reach pose meanwhile."""
    steps_min = int(spec.settle_min_time_s / model.opt.timestep)
    steps_max = int(spec.settle_max_time_s / model.opt.timestep)
    dof = np.concatenate([np.arange(model.body_dofadr[b], model.body_dofadr[b] + 6) for b in body_ids])
    for k in range(1, steps_max + 1):
        mujoco.mj_step(model, data)
        data.qpos[arm_q_adr] = q_arm  # kinematic pin: camera pose exactly as requested
        data.qvel[arm_v_adr] = 0.0
        if k >= steps_min and k % 10 == 0:
            v = data.qvel[dof].reshape(-1, 6)
            if np.abs(v[:, :3]).max() < spec.settle_lin_vel_tol and np.abs(v[:, 3:]).max() < spec.settle_ang_vel_tol:
                mujoco.mj_forward(model, data)
                return True, k * model.opt.timestep
    mujoco.mj_forward(model, data)
    return False, steps_max * model.opt.timestep
