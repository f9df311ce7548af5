"""rotenv's own renders as a frame folder: the env's ``homography``-mode reference views of seeded scenes.

For each seed the env (``rotation_mode="homography"``) builds and settles the scene and renders its wide-FOV
source view (the one every rotated crop is cut from); that view is written with its intrinsics, the camera
pose (MuJoCo world, ``gravity_world = (0, 0, -1)``), each object's pose, scale and canonical mesh. Sweeping the
folder (``rotenv/RecordedFrames-v0``) with the same target crop repeats the env's homography
mode on the same scenes. Depth is written as float32 NPY by default (exact); ``depth_format="png"`` writes
1 mm counts, as a RealSense does.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rotenv.io.frames import FrameData, FrameObject, write_frame_folder

G_WORLD_SIM = (0.0, 0.0, -1.0)


def write_sim_frames(out_dir: str | Path, seeds: Sequence[int], scene: str = "tabletop",
                     num_objects: int | list[int] | None = None, width: int = 640, height: int = 480,
                     render_profile: str = "fast", rotation_kwargs: dict | None = None,
                     depth_format: str = "npy") -> Path:
    """Write the reference source view of each seeded episode of ``scene`` into ``out_dir``; returns the index."""
    import gymnasium as gym

    import rotenv

    out = Path(out_dir)
    env = gym.make(rotenv.ENV_ID, scene=scene, num_objects=num_objects, rotation_mode="homography", width=width,
                   height=height, render_profile=render_profile, rotation_kwargs=dict(rotation_kwargs or {}),
                   gar=False).unwrapped
    frames = []
    try:
        for seed in seeds:
            env.reset(seed=int(seed))
            proto, sc = env.protocol, env.source.scene
            src = proto.source.frame
            K_s = proto.homography_config.source
            R_wc, p_wc = proto.mover.R_world_cam_ref, proto.mover.p_world_cam_ref
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R_wc, p_wc
            objs = []
            fid = f"seed{int(seed):06d}"
            # the truth in the reference camera (the source render's camera: the crops only change intrinsics)
            for i, (a, tr) in enumerate(zip(sc.objects, env.last_truth)):
                rel = f"meshes/{fid}_{i}_{a.name}.obj"
                (out / "meshes").mkdir(parents=True, exist_ok=True)
                a.canonical_mesh.export(out / rel)
                objs.append(FrameObject(a.name, a.kind, a.symmetry, tr.R_cam_obj, tr.t_cam_obj, float(a.scale_m), rel))
            frames.append(FrameData(rgb=src.rgb.copy(), depth_m=src.depth_m.copy(), instance=src.instance.copy(),
                                    K=K_s.K, objects=tuple(objs), T_world_cam=T, frame_id=fid,
                                    extra={"seed": int(seed)}))
    finally:
        env.close()
    return write_frame_folder(out, frames, depth_format=depth_format, gravity_world=G_WORLD_SIM, source={
        "kind": "rotenv-sim", "scene": scene, "seeds": [int(s) for s in seeds], "width": int(width),
        "height": int(height), "render_profile": render_profile, "rotation_kwargs": dict(rotation_kwargs or {}),
        "view": "homography source (reference) render"})


__all__ = ["G_WORLD_SIM", "write_sim_frames"]
