"""rotenv's objects <-> ``rotenv-http/1`` messages (:mod:`rotenv.remote.wire`); member names are listed in
``docs/http.md``.

Request of ``POST /reconstruct``: the :class:`~rotenv.observation.Observation` (``rgb``, ``instance``, ``K``,
``depth_m`` when set, the point map ``points_cam``, ``valid``, ``K_used``), ``meta.indices``, and, only when
the served component declares ``uses_privileged``, the :class:`~rotenv.observation.Privileged` view
(``R_cur_ref``, ``t_cur_ref``, ``gravity_cam``, ``depth_gt_m``, ``meta.truth`` and per object ``truth{i}_R``,
``truth{i}_t``, mesh ``truth{i}``). Response: ``meta.objects[str(i)]`` = ``{"s": s}`` with arrays
``obj{i}_R`` (3, 3), ``obj{i}_t`` (3,) and mesh ``obj{i}``, or ``{"error": "..."}``.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
import trimesh

from rotenv.remote.wire import Message, WireFormatError
from rotenv.observation import ObjectTruth, Observation, PointMap, Privileged
from rotenv.recon.base import ObjectRecon


class MeshCache:
    """Trimesh objects by content: the same mesh received twice is one object (the pipeline caches its
    surface samples by identity), and a mesh sent twice is converted once."""

    def __init__(self, size: int = 256) -> None:
        self._by_hash: OrderedDict[bytes, trimesh.Trimesh] = OrderedDict()
        self._size = size

    def mesh(self, vf: tuple[np.ndarray, np.ndarray]) -> trimesh.Trimesh:
        v, f = np.ascontiguousarray(vf[0], np.float64), np.ascontiguousarray(vf[1], np.int64)
        key = hashlib.sha1(v.tobytes() + b"|" + f.tobytes()).digest()
        m = self._by_hash.get(key)
        if m is None:
            m = trimesh.Trimesh(v, f, process=False)
            self._by_hash[key] = m
            if len(self._by_hash) > self._size:
                self._by_hash.popitem(last=False)
        return m


def mesh_arrays(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


# -- observation and privileged view
def put_observation(msg: Message, obs: Observation) -> None:
    msg.meta["n_objects"] = int(obs.n_objects)
    msg.arrays.update(rgb=obs.rgb, instance=obs.instance, K=np.asarray(obs.K, np.float64))
    if obs.depth_m is not None and obs.point_map is None:
        msg.arrays["depth_m"] = obs.depth_m
    if obs.point_map is not None:
        pm = obs.point_map
        msg.arrays.update(points_cam=pm.points_cam, valid=pm.valid, K_used=pm.K_used)
        msg.meta["is_metric"] = bool(pm.is_metric)


def get_observation(msg: Message) -> Observation:
    rgb = msg.array("rgb", (-1, -1, 3))
    h, w = rgb.shape[:2]
    n = msg.meta.get("n_objects")
    if not isinstance(n, int) or n < 0:
        raise WireFormatError(f"meta.n_objects must be an integer >= 0, got {n!r}")
    obs = Observation(rgb=rgb, instance=msg.array("instance", (h, w)).astype(np.int32, copy=False),
                      K=msg.array("K", (3, 3), np.float64), n_objects=n,
                      depth_m=msg.arrays["depth_m"] if "depth_m" in msg.arrays else None)
    if "points_cam" in msg.arrays:
        pm = PointMap(msg.array("points_cam", (h, w, 3)), msg.array("valid", (h, w)).astype(bool, copy=False),
                      msg.array("K_used", (3, 3), np.float64), bool(msg.meta.get("is_metric", True)))
        obs = obs.with_point_map(pm)
    return obs


def put_privileged(msg: Message, priv: Privileged) -> None:
    msg.arrays.update(R_cur_ref=priv.R_cur_ref, t_cur_ref=priv.t_cur_ref, gravity_cam=priv.gravity_cam)
    if priv.depth_gt_m is not None:
        msg.arrays["depth_gt_m"] = np.asarray(priv.depth_gt_m)
    msg.meta["truth"] = [{"name": o.name, "kind": o.kind, "symmetry": o.symmetry, "scale_m": float(o.scale_m)}
                         for o in priv.truth]
    for i, o in enumerate(priv.truth):
        msg.arrays[f"truth{i}_R"], msg.arrays[f"truth{i}_t"] = o.R_cam_obj, o.t_cam_obj
        msg.meshes[f"truth{i}"] = mesh_arrays(o.canonical_mesh)
    msg.meta["privileged"] = True


def get_privileged(msg: Message, meshes: MeshCache) -> Privileged | None:
    if not msg.meta.get("privileged"):
        return None
    truth = []
    for i, t in enumerate(msg.meta.get("truth") or []):
        if f"truth{i}" not in msg.meshes:
            raise WireFormatError(f"the privileged view names object {i} but has no mesh truth{i}.ply")
        truth.append(ObjectTruth(str(t["name"]), str(t["kind"]), str(t["symmetry"]), meshes.mesh(msg.meshes[f"truth{i}"]),
                                 float(t["scale_m"]), msg.array(f"truth{i}_R", (3, 3), np.float64),
                                 msg.array(f"truth{i}_t", (3,), np.float64)))
    depth = msg.arrays.get("depth_gt_m")
    return Privileged(tuple(truth), msg.array("R_cur_ref", (3, 3), np.float64),
                      msg.array("t_cur_ref", (3,), np.float64), msg.array("gravity_cam", (3,), np.float64),
                      None if depth is None else depth.astype(np.float32, copy=False))


# -- results
def put_recons(msg: Message, results: dict[int, object]) -> None:
    """``results``: index -> :class:`ObjectRecon` or the exception that stopped it."""
    objs = {}
    for i, r in results.items():
        if isinstance(r, ObjectRecon):
            objs[str(i)] = {"s": float(r.s)}
            msg.arrays[f"obj{i}_R"] = np.asarray(r.R, np.float64)
            msg.arrays[f"obj{i}_t"] = np.asarray(r.t, np.float64)
            msg.meshes[f"obj{i}"] = mesh_arrays(r.canonical_mesh)
        elif isinstance(r, BaseException):
            objs[str(i)] = {"error": f"{type(r).__name__}: {r}"}
        else:
            objs[str(i)] = {"error": f"the reconstructor returned {type(r).__name__}, expected an ObjectRecon"}
    msg.meta["objects"] = objs


def put_point_map(msg: Message, pm: PointMap) -> None:
    msg.arrays.update(points_cam=pm.points_cam, valid=pm.valid, K_used=pm.K_used)
    msg.meta["is_metric"] = bool(pm.is_metric)
    msg.meta["aligned_to_truth"] = str(pm.aligned_to_truth or "")


def get_point_map(msg: Message, shape: tuple[int, int]) -> PointMap:
    h, w = shape
    valid = msg.array("valid", (h, w))
    if valid.dtype != bool:
        raise WireFormatError(f"array 'valid' must be bool, got {valid.dtype}")
    return PointMap(msg.array("points_cam", (h, w, 3)).astype(np.float32, copy=False), valid,
                    msg.array("K_used", (3, 3), np.float64), bool(msg.meta.get("is_metric", True)),
                    aligned_to_truth=str(msg.meta.get("aligned_to_truth", "") or ""))


def rng_state(rng: np.random.Generator) -> dict:
    """The generator's state as JSON (its bit generator's name and integers): the server continues the very
    stream the in-process source would have drawn from."""
    return rng.bit_generator.state


def rng_from_state(state: dict) -> np.random.Generator:
    try:
        bg = getattr(np.random, state["bit_generator"])()
        bg.state = state
    except (AttributeError, KeyError, TypeError, ValueError) as e:
        raise WireFormatError(f"meta.rng_state is not a numpy bit-generator state ({e})") from None
    return np.random.Generator(bg)
