"""rotenv's two-pass renderer against mujoco.Renderer's three passes: the same images."""
import mujoco
import numpy as np

from helpers import make_env


def test_two_pass_render_matches_mujoco_renderer():
    env = make_env(num_objects=5)
    env.reset(seed=0)
    env.step(np.radians([10.0, 5.0, -5.0]))
    model, data, cam = env.model, env.data, env.source.scene.camera_id
    frame = env.protocol.renderer.render(data, cam)
    r = mujoco.Renderer(model, height=240, width=320)
    r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
    r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
    r.update_scene(data, camera=cam)
    rgb = r.render()
    r.enable_depth_rendering()
    depth = r.render()
    r.disable_depth_rendering()
    r.enable_segmentation_rendering()
    seg = r.render()
    r.close()
    env.close()
    np.testing.assert_array_equal(frame.rgb, rgb)
    hit = seg[..., 0] >= 0
    inst = np.where(hit & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)),
                    env.source.scene.geom_instance[np.clip(seg[..., 0], 0, None)], 0)
    np.testing.assert_array_equal(frame.instance, inst)
    assert (frame.depth_m[~hit] == 0).all()
    np.testing.assert_allclose(frame.depth_m[hit], depth[hit], rtol=1e-6, atol=1e-6)
    assert (frame.instance > 0).sum() > 1000


def _render_in_child(q):
    try:
        env = make_env(num_objects=3, width=160, height=120)
        env.reset(seed=0)
        q.put("rendered")
    except RuntimeError as e:
        q.put(str(e))


def test_forked_child_gets_a_clear_error_instead_of_a_hang():
    import multiprocessing as mp

    env = make_env(num_objects=3, width=160, height=120)
    env.reset(seed=0)  # this process has rendered
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_render_in_child, args=(q,))
    p.start()
    p.join(60)
    alive = p.is_alive()
    if alive:
        p.kill()
    assert not alive, "the forked child hung"
    assert "spawn" in q.get(timeout=5)
    env.close()


def test_segmentation_ids_beyond_one_byte_match_mujoco_renderer():
    """A scene with more than 255 geoms: ids are decoded from all three colour bytes (the one-byte fast
    path does not apply), and every geom keeps its own instance id, as mujoco.Renderer sees it."""
    from rotenv.sim.render import RenderConfig, SceneRenderer

    n = 20  # a 20 x 20 grid of tiles: 400 geoms
    tiles = "".join(f'<geom type="box" size="0.024 0.024 0.01" pos="{0.05 * (i - n / 2):.3f} {0.05 * (j - n / 2):.3f} 0"/>'
                    for i in range(n) for j in range(n))
    model = mujoco.MjModel.from_xml_string(
        f'<mujoco><visual><global offwidth="320" offheight="240"/></visual><worldbody>{tiles}'
        '<camera name="top" pos="0 0 1.2" xyaxes="1 0 0 0 1 0" fovy="60"/></worldbody></mujoco>')
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom_instance = np.arange(1, model.ngeom + 1, dtype=np.int32)  # instance = geom id + 1
    ours = SceneRenderer(model, RenderConfig(width=320, height=240), geom_instance)
    frame = ours.render(data, 0)
    ours.close()
    r = mujoco.Renderer(model, height=240, width=320)
    r.enable_segmentation_rendering()
    r.update_scene(data, camera=0)
    seg = r.render()
    r.close()
    assert model.ngeom > 255
    expected = np.where(seg[..., 0] >= 0, seg[..., 0] + 1, 0)
    np.testing.assert_array_equal(frame.instance, expected)
    assert len(np.unique(frame.instance)) > 300  # ids above 255 are really there
