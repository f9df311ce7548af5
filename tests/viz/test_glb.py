"""rotenv.viz.glb (and the env's ``scene_dir``): the GLB a view writes, read back with trimesh.

Every check compares the file with what the env says independently of the writer: node names with the
object names of ``info``; node transforms with the layouts in ``info`` (``layout_R/t/s``, ``gar_R``), the
reference layouts of the reset info carried by ``last_camera_motion`` and the truth of ``last_truth``, for
every object; vertex counts with the meshes; the point map's points and colours with the depth and the image
of the observation (projected back with the intrinsics); the frustum with the image corners."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import make_env
from rotenv.errors import InvalidConfigError
from rotenv.viz import glb

#: node transforms round-trip through the file's float32 / JSON numbers: measured max error 0 (float64 JSON)
TOL = 1e-9


def _T(R, t, s) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = s * np.asarray(R)
    T[:3, 3] = t
    return T


def test_env_scene_dir_writes_one_glb_per_view(drifting_view):
    assert sorted(p.name for p in drifting_view["folder"].iterdir()) == ["episode0000_view000.glb", "episode0000_view001.glb"]


def test_node_names_and_transforms_match_info_for_every_object(drifting_view):
    info, info0, m = drifting_view["info"], drifting_view["info0"], drifting_view["motion"]
    names = [str(n) for n in info["object_names"]]
    assert info["valid"].all() and len(names) == 3
    scene = glb.read_glb(drifting_view["folder"] / "episode0000_view001.glb")
    expected = {glb.POINT_MAP, glb.FRUSTUM, glb.GRAVITY} | {f"{lay}/{n}" for n in names
                                                         for lay in ("recon", "gar", "reference", "truth")}
    assert set(scene.graph.nodes_geometry) == expected
    T_a = np.eye(4)
    T_a[:3, :3], T_a[:3, 3] = m.R_cur_ref, m.t_cur_ref
    for i, n in enumerate(names):
        want = {
            "recon": _T(info["layout_R"][i], info["layout_t"][i], info["layout_s"][i]),
            "gar": _T(info["gar_R"][i], info["layout_t"][i], info["layout_s"][i]),
            "reference": T_a @ _T(info0["layout_R"][i], info0["layout_t"][i], info0["layout_s"][i]),
            "truth": _T(drifting_view["truth"][i].R_cam_obj, drifting_view["truth"][i].t_cam_obj, drifting_view["truth"][i].scale_m),
        }
        for lay, T in want.items():
            err = np.abs(glb.node_transform(scene, f"{lay}/{n}") - T).max()
            assert err < TOL, (lay, n, err)
        # the recon layout drifts (prior_bias): it is not the truth, so the two checks are not the same
        assert np.abs(want["recon"] - want["truth"]).max() > 1e-3
        for lay in ("recon", "gar"):
            assert len(scene.geometry[f"{lay}/{n}"].vertices) == len(drifting_view["meshes"][i].vertices)
            assert len(scene.geometry[f"{lay}/{n}"].faces) == len(drifting_view["meshes"][i].faces)
        assert len(scene.geometry[f"truth/{n}"].vertices) == len(drifting_view["truth"][i].canonical_mesh.vertices)


def test_point_map_points_lie_on_the_observed_depth_with_its_colours(drifting_view):
    scene = glb.read_glb(drifting_view["folder"] / "episode0000_view001.glb")
    pc = scene.geometry[glb.POINT_MAP]
    depth, rgb, K = drifting_view["obs"]["depth"], drifting_view["obs"]["rgb"], drifting_view["K"]
    n_valid = int((depth > 0).sum())
    stride = int(np.ceil(n_valid / 60_000))
    assert len(pc.vertices) == int(np.ceil(n_valid / stride))
    X = np.asarray(pc.vertices, dtype=np.float64)
    u = K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2]
    v = K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]
    ui, vi = np.round(u).astype(int), np.round(v).astype(int)
    assert np.abs(u - ui).max() < 1e-3 and np.abs(v - vi).max() < 1e-3  # pixel centres
    assert np.abs(depth[vi, ui] - X[:, 2]).max() < 1e-5
    assert np.array_equal(np.asarray(pc.colors)[:, :3], rgb[vi, ui])


def test_frustum_reaches_the_image_corners_and_gravity_points_down(drifting_view):
    scene = glb.read_glb(drifting_view["folder"] / "episode0000_view001.glb")
    V = np.asarray(scene.geometry[glb.FRUSTUM].vertices, dtype=np.float64)
    K, (w, h) = drifting_view["K"], drifting_view["size"]
    far = V[np.linalg.norm(V, axis=1) > 1e-9]
    uv = np.stack([K[0, 0] * far[:, 0] / far[:, 2] + K[0, 2], K[1, 1] * far[:, 1] / far[:, 2] + K[1, 2]], 1)
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float) - 0.5  # outer pixel edges (centres at integers)
    err = max(np.linalg.norm(uv - c, axis=1).min() for c in corners)
    assert err < 2e-5, err  # float32 vertices in the file: measured 4e-6 px
    arrow = np.asarray(scene.geometry[glb.GRAVITY].vertices)
    g = drifting_view["obs"]["gravity"].astype(np.float64)
    along = (arrow - arrow.mean(axis=0)) @ (g / np.linalg.norm(g))
    assert 0.14 < along.max() - along.min() < 0.16  # the 0.15 m arrow lies along the gravity cue


def test_reference_view_has_no_reference_layer(drifting_view):
    scene = glb.read_glb(drifting_view["folder"] / "episode0000_view000.glb")
    assert not any(n.startswith("reference/") for n in scene.graph.nodes_geometry)
    assert any(n.startswith("recon/") for n in scene.graph.nodes_geometry)


def test_scene_dir_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "x.glb"
    f.write_text("")
    with pytest.raises(InvalidConfigError, match="scene_dir=.*is a file"):
        make_env(scene_dir=str(f))
