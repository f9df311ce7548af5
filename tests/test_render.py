"""rotenv's two-pass renderer against mujoco.Renderer's three passes: the same images."""
import mujoco
import numpy as np

from conftest import make_env


def test_two_pass_render_matches_mujoco_renderer():
    env = make_env(num_objects=5)
    env.reset(seed=0)
    env.step(np.radians([10.0, 5.0, -5.0]))
    model, data, cam = env.model, env.data, env.scene.camera_id
    frame = env._renderer.render(data, cam)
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
                    env.scene.geom_instance[np.clip(seg[..., 0], 0, None)], 0)
    np.testing.assert_array_equal(frame.instance, inst)
    assert (frame.depth_m[~hit] == 0).all()
    np.testing.assert_allclose(frame.depth_m[hit], depth[hit], rtol=1e-6, atol=1e-6)
    assert (frame.instance > 0).sum() > 1000
