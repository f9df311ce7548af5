"""Scenes: settled, upright, non-overlapping; rendered depth + intrinsics + camera pose are consistent."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from rotenv.camera import backproject
from rotenv.metrics.physics import pen_rate
from rotenv.metrics.pointcloud import sample_surface
from rotenv.rotation import camera_pose
from rotenv.sim.scene import load_scene_spec

from helpers import make_env


@pytest.fixture(scope="module", params=[0, 1, 2])
def env_and_obs(request):
    env = make_env(reconstructor="oracle", gar=False)
    obs, info = env.reset(seed=request.param)
    yield env, obs, info
    env.close()


def test_scene_is_settled_upright_and_in_range(env_and_obs):
    env, obs, info = env_and_obs
    sc = env.scene
    lo, hi = sc.spec.num_objects
    assert lo <= len(sc.objects) <= hi
    assert info["settled"]
    assert len({a.kind for a in sc.objects}) >= 3
    for i in range(len(sc.objects)):
        R, p = sc.object_pose_world(i)
        assert R[2, 2] > np.cos(np.radians(10)), sc.objects[i].name  # still upright
        assert p[2] > 0  # above the table top (z = 0)


def test_settled_ground_truth_meshes_do_not_penetrate(env_and_obs):
    env, _, _ = env_and_obs
    sc = env.scene
    meshes = []
    for i, a in enumerate(sc.objects):
        R, p = sc.object_pose_world(i)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        meshes.append(a.physical_mesh.copy().apply_transform(T))
    assert pen_rate(meshes) == 0.0


def test_depth_intrinsics_and_camera_pose_put_pixels_on_the_object_surfaces(env_and_obs):
    env, obs, _ = env_and_obs
    sc = env.scene
    pts = backproject(obs["depth"], obs["intrinsics"].astype(np.float64))
    R_wc, p_wc = camera_pose(sc)
    checked = 0
    for i, a in enumerate(sc.objects):
        m = obs["segmentation"] == i + 1
        if m.sum() < 50:
            continue
        world = pts[m] @ R_wc.T + p_wc
        R, p = sc.object_pose_world(i)
        surf = sample_surface(a.physical_mesh, 40000, seed=0) @ R.T + p
        d, _ = cKDTree(surf).query(world)
        assert np.median(d) < 0.002 and np.quantile(d, 0.95) < 0.006, a.name
        checked += 1
    assert checked >= 3


def test_most_objects_fully_visible_in_the_reference_view(env_and_obs):
    env, _, info = env_and_obs
    n = len(env.scene.objects)
    assert info["valid"][:n].sum() >= max(3, n - 2)


def test_unknown_scene_lists_known_ones():
    with pytest.raises(ValueError, match="tabletop"):
        load_scene_spec("kitchen")
