"""Scenes: settled, upright, non-overlapping; rendered depth + intrinsics + camera pose are consistent."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from rotenv.camera import backproject
from rotenv.metrics.physics import pen_rate
from rotenv.metrics.pointcloud import sample_surface
from rotenv.sim.robot import camera_pose_world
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
    sc = env.source.scene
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
    sc = env.source.scene
    meshes = []
    for i, a in enumerate(sc.objects):
        R, p = sc.object_pose_world(i)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        meshes.append(a.physical_mesh.copy().apply_transform(T))
    assert pen_rate(meshes) == 0.0


def test_depth_intrinsics_and_camera_pose_put_pixels_on_the_object_surfaces(env_and_obs):
    env, obs, _ = env_and_obs
    sc = env.source.scene
    pts = backproject(obs["depth"], obs["intrinsics"].astype(np.float64))
    R_wc, p_wc = camera_pose_world(sc.model, sc.data)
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


def test_table_pixels_back_project_onto_the_table_top(env_and_obs):
    """Intrinsics, planar depth and the camera pose as MuJoCo has it (``cam_xmat`` and the OpenCV flip
    diag(1, -1, -1)) put every background pixel over the table on its top, world z = 0 (scene.json: a box of
    the given size whose top is at z = 0). Float32 depth at <= 1 m rounds to <= 6e-8 m (measured <= 1.6e-7 m
    at 640x480); a 0.5 % focal-length error moves these points by up to 0.75 mm, half a pixel of principal
    point by 0.3 mm."""
    env, obs, _ = env_and_obs
    sc = env.source.scene
    R_world_cam = env.data.cam_xmat[sc.camera_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    p_world_cam = env.data.cam_xpos[sc.camera_id]
    pts = backproject(obs["depth"], obs["intrinsics"].astype(np.float64))
    bg = (obs["segmentation"] == 0) & (obs["depth"] > 0)
    world = pts[bg].astype(np.float64) @ R_world_cam.T + p_world_cam
    (cx, cy), (sx, sy) = sc.spec.table_center_xy, sc.spec.table_size_xy
    over = (np.abs(world[:, 0] - cx) < sx / 2 - 0.01) & (np.abs(world[:, 1] - cy) < sy / 2 - 0.01)
    assert over.mean() > 0.9  # the camera looks at the table
    assert np.abs(world[over, 2]).max() < 2e-6


def test_most_objects_fully_visible_in_the_reference_view(env_and_obs):
    env, _, info = env_and_obs
    n = len(env.source.scene.objects)
    assert info["valid"][:n].sum() >= max(3, n - 2)


def test_unknown_scene_lists_known_ones():
    with pytest.raises(ValueError, match="tabletop"):
        load_scene_spec("kitchen")
