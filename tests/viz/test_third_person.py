"""rotenv.viz.third_person: the ghosts MuJoCo draws are the layouts, in the world, and the picture shows them.

The ghost geoms' world vertices (MuJoCo's own mesh vertices placed by its geom poses after ``mj_forward``)
are compared with the layouts of ``info`` mapped to the world with the camera pose, computed here; with the
``oracle`` reconstructor they coincide with the true objects' MuJoCo geometry. The picture is compared with one
without ghosts: they differ where the ghosts are, towards the ghost colour."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial import cKDTree

from helpers import axis_action, make_env
from rotenv.errors import UsageError
from rotenv.viz import layers as L
from rotenv.viz.third_person import ThirdPersonCamera, ghost_name, ghost_spec, render_third_person
from rotenv.viz.view_scene import view_scene_from_env

#: world vertices of a ghost vs the layout computed here: MuJoCo keeps mesh vertices in float32, measured max 7e-9 m
TOL_M = 3e-8


def _ghost_world_vertices(model, data, name) -> np.ndarray:
    g = model.geom(ghost_name(L.CURRENT.name, name)).id
    mid = model.geom_dataid[g]
    a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    V = model.mesh_vert[a:a + n].astype(np.float64)
    return V @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]


def _compiled(env, vs, layers):
    sc = env.source.scene
    model = ghost_spec(sc.mjspec, vs, layers, ThirdPersonCamera(), np.zeros(3)).compile()
    data = mujoco.MjData(model)
    data.qpos[:] = sc.data.qpos
    mujoco.mj_forward(model, data)
    return model, data


def test_ghosts_are_the_layouts_in_the_world_for_every_object():
    env = make_env(num_objects=3, reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5})
    env.reset(seed=1)
    _, _, _, _, info = env.step(axis_action("pitch", 15.0))
    vs = view_scene_from_env(env, info, max_points=100)
    m = env.last_camera_motion
    model, data = _compiled(env, vs, (L.CURRENT.name,))
    placed = [i for i, o in enumerate(env.last_view.objects) if o.ok]
    assert len(vs.layer(L.CURRENT.name)) == len(placed) >= 2
    ngeom_before = env.source.scene.mjspec.compile().ngeom
    for i in placed:
        C = np.asarray(env.last_view.objects[i].recon.canonical_mesh.vertices, np.float64)
        X_cam = info["layout_s"][i] * C @ info["layout_R"][i].T + info["layout_t"][i]
        X_world = X_cam @ m.R_world_cam.T + m.p_world_cam
        got = _ghost_world_vertices(model, data, info["object_names"][i])
        d, _ = cKDTree(got).query(X_world)  # MuJoCo may drop duplicate vertices: compare as point sets
        assert d.max() < TOL_M, (i, d.max())
    assert model.ngeom > ngeom_before  # ghosts added to the copy ...
    assert env.source.scene.mjspec.compile().ngeom == ngeom_before  # ... not to the scene's own spec
    env.close()


@pytest.mark.slow
def test_oracle_ghosts_coincide_with_the_true_objects():
    env = make_env(num_objects=3, reconstructor="oracle")
    env.reset(seed=2)
    _, _, _, _, info = env.step(axis_action("yaw", 10.0))
    vs = view_scene_from_env(env, info, max_points=100)
    model, data = _compiled(env, vs, (L.CURRENT.name,))
    sc = env.source.scene
    placed = [a for a, o in zip(sc.objects, env.last_view.objects) if o.ok]
    assert len(placed) >= 2
    for a in placed:
        g = model.geom(f"{a.name}_geom").id
        mid = model.geom_dataid[g]
        V = model.mesh_vert[model.mesh_vertadr[mid]: model.mesh_vertadr[mid] + model.mesh_vertnum[mid]]
        true_world = V @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        d, _ = cKDTree(true_world).query(_ghost_world_vertices(model, data, a.name))
        assert d.max() < TOL_M, (a.name, d.max())  # float32 mesh vertices: measured max 5e-9 m
    env.close()


def test_picture_shows_the_ghosts_in_their_colour_and_a_legend():
    env = make_env(width=160, height=120, num_objects=2, reconstructor="prior_bias",
                   reconstructor_kwargs={"alpha": 0.5}, render_mode="rgb_array", render_view="both")
    env.reset(seed=0)
    _, _, _, _, info = env.step(axis_action("roll", 25.0))
    vs = view_scene_from_env(env, info, max_points=0)
    sc = env.source.scene
    plain = render_third_person(sc, vs, 160, 120, layers=(), profile="fast", legend=False)
    red = render_third_person(sc, vs, 160, 120, layers=(L.CURRENT.name,), profile="fast", legend=False)
    diff = np.abs(red.astype(int) - plain.astype(int)).sum(axis=2) > 30
    assert diff.mean() > 0.01  # the ghosts cover part of the picture
    shift = (red[diff].astype(float) - plain[diff].astype(float)).mean(axis=0)
    assert shift[0] > shift[1] and shift[0] > shift[2]  # towards red
    legend = render_third_person(sc, vs, 160, 120, layers=(L.CURRENT.name,), profile="fast")
    changed = np.abs(legend.astype(int) - red.astype(int)).sum(axis=2) > 0
    ys, xs = np.nonzero(changed)
    assert ys.max() < 60 and xs.min() == 0  # the legend box, top left
    assert np.all(legend[changed.any(axis=1)].reshape(-1, 3).max(axis=0) > 0)
    for rgb in (L.CURRENT.rgb, L.TRUTH.rgb):  # each entry's swatch, in its exact colour
        assert (legend == np.array(rgb, np.uint8)).all(axis=2).sum() >= 9, rgb
    frame = env.render()
    assert frame.shape == (120, 320, 3)
    env.close()


def test_frames_source_says_it_has_no_scene(sim_frames_small):
    import gymnasium as gym

    import rotenv

    env = gym.make(rotenv.FRAMES_ENV_ID, frames=str(sim_frames_small)).unwrapped
    env.reset(seed=0)
    with pytest.raises(UsageError, match="not a MuJoCo simulation"):
        env.third_person_picture()
    env.close()
