"""rotenv.io.bop_frames: BOP images as frames. A rendered frame re-expressed as a BOP image comes back as
the same frame, and a rotenv BOP export imports to the env's own views."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv.io.frames import FrameFolderError, read_frame_folder


def test_bop_image_arrays_give_the_same_frame(sim_frames_small, tmp_path):
    """The frames side of a BOP import: a rendered frame re-expressed as a BOP image (model frames offset from
    the canonical one, world -> camera pose, visible masks) comes back as the same frame."""
    import trimesh

    from rotenv.io.bop_frames import BopImageObject, frame_from_bop_image
    from rotenv.io.frame_import import import_frame_data

    F = read_frame_folder(sim_frames_small)
    fr = F.load(2)
    objs = []
    for k, o in enumerate(fr.objects):
        C = np.asarray(trimesh.load(o.mesh_path, force="mesh", process=False).vertices)
        offset = np.array([0.01, -0.02, 0.005]) * (k + 1)  # the model's origin is not the box centre
        V = o.scale_m * C + offset
        objs.append(BopImageObject(k + 1, fr.instance == k + 1, o.R_cam_obj, o.t_cam_obj_m - o.R_cam_obj @ offset, V))
    T_cw = np.linalg.inv(fr.T_world_cam)
    bop = frame_from_bop_image(fr.rgb, fr.depth_m, fr.K, objs, T_cw[:3, :3], T_cw[:3, 3], frame_id="000002")
    import_frame_data([bop], tmp_path / "bop", gravity_world=[0, 0, -1], depth_format="npy")
    back = read_frame_folder(tmp_path / "bop")
    b = back.load(0)
    assert (b.rgb == fr.rgb).all() and (b.instance == fr.instance).all() and (b.depth_m == fr.depth_m).all()
    assert np.allclose(b.K, fr.K) and np.allclose(back.true_gravity_cam(0), F.true_gravity_cam(2), atol=1e-12)
    for o, p in zip(b.objects, fr.objects):
        # the canonical frame: box centre of the model, largest extent (the sim meshes are canonical: extent 1)
        assert np.allclose(o.t_cam_obj_m, p.t_cam_obj_m, atol=1e-7) and np.allclose(o.R_cam_obj, p.R_cam_obj)
        assert o.scale_m == pytest.approx(p.scale_m, rel=1e-6)
    with pytest.raises(FrameFolderError, match="obj_id 1\\): mask_visib is 10x10 px"):
        frame_from_bop_image(fr.rgb, fr.depth_m, fr.K, [BopImageObject(1, np.zeros((10, 10), bool), np.eye(3),
                                                                       np.zeros(3))], frame_id="x")


@pytest.mark.slow
def test_bop_scene_from_rotenv_export_imports_to_the_env_views(tmp_path):
    """``rotenv export``'s BOP scene (rotenv.agents.bop_export) read back through rotenv.io.bop and imported: each
    image is a frame with the env's own RGB, masks, depth (BOP's 0.1 mm), object poses and gravity."""
    pytest.importorskip("rotenv.io.bop")
    from helpers import make_env

    from rotenv.agents.sweep import SweepConfig
    from rotenv.agents.bop_export import export_bop
    from rotenv.io.frame_import import detect_kind, import_frames

    cfg = SweepConfig(axes=("roll",), step_deg=30, seeds=(0,), env_kwargs={"width": 320, "height": 240})
    export_bop(cfg, tmp_path / "views", progress=False)
    scene = tmp_path / "views" / "test" / "000000"
    assert detect_kind(scene) == "bop"
    _, kind, n = import_frames(scene, tmp_path / "fr")
    F = read_frame_folder(tmp_path / "fr")
    assert kind == "bop" and n == len(F) == 1 + len(cfg.views()) and np.allclose(F.gravity_world, [0, 0, -1])
    env = make_env()
    obs, _ = env.reset(seed=0)
    for i, view in enumerate([None] + cfg.views()):
        if view is not None:
            obs, *_ = env.step(np.radians(view.rpy_deg))
        fr = F.load(i)
        assert (fr.rgb == obs["rgb"]).all() and (fr.instance == obs["segmentation"]).all()
        assert np.allclose(fr.K, obs["intrinsics"], atol=1e-4)
        assert np.abs(fr.depth_m - obs["depth"]).max() <= 0.5e-4 + 1e-6  # BOP depth: 0.1 mm counts
        assert np.allclose(F.true_gravity_cam(i), obs["gravity"], atol=1e-6)
        for o, t in zip(fr.objects, env.last_truth):
            assert np.allclose(o.R_cam_obj, t.R_cam_obj, atol=1e-6)
            assert np.allclose(o.t_cam_obj_m, t.t_cam_obj, atol=1e-6)  # t in BOP's mm: 1e-6 m after rounding
            assert o.scale_m == pytest.approx(t.scale_m, rel=1e-6)
    env.close()
