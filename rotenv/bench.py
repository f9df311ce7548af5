"""Step-time benchmark: everything measured in one run, on the same machine state, reported as ratios.

Two raw-render baselines for the same views (RGB + depth + segmentation, the images an observation needs):
``mujoco.Renderer`` with its three passes (what a user would write, and what DESIGN section 8 timed), and
rotenv's own two-pass renderer (the stricter one: it is what the step itself pays). env step = rotate the
camera, render, geometric reconstruction, GAR, all metrics, info. Targets (issue 2): step / raw render
<= 2.0, GAR <= 20 ms per object.
"""
from __future__ import annotations

import time

import gymnasium as gym
import mujoco
import numpy as np

import rotenv


def _mujoco_renderer_frame(r: mujoco.Renderer, data, cam) -> None:
    r.update_scene(data, camera=cam)
    r.render()
    r.enable_depth_rendering()
    r.render()
    r.disable_depth_rendering()
    r.enable_segmentation_rendering()
    r.render()
    r.disable_segmentation_rendering()


def run_step_benchmark(steps: int = 20, num_objects: int = 5, width: int = 640, height: int = 480,
                       seed: int = 0, verbose: bool = True) -> dict:
    env = gym.make(rotenv.ENV_ID, num_objects=num_objects, width=width, height=height,
                   reconstructor="geometric", gar=True, record_timings=True).unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, size=(steps, 3))
    ours, data, cam = env._renderer, env.data, env.scene.camera_id
    plain = mujoco.Renderer(env.model, height=height, width=width)
    for f in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
        plain.scene.flags[f] = False  # the fast profile's settings
    for a in actions[:3]:  # warm-up
        env.step(a)
        ours.render(data, cam)
        _mujoco_renderer_frame(plain, data, cam)
    rows = []
    for a in actions:
        t0 = time.perf_counter()
        _, _, _, _, info = env.step(a)
        t1 = time.perf_counter()
        ours.render(data, cam)  # the same view again: raw render only
        t2 = time.perf_counter()
        _mujoco_renderer_frame(plain, data, cam)
        t3 = time.perf_counter()
        n_ok = max(1, sum(o.ok for o in env._last_overlay["cur"].objects))  # objects GAR ran on
        rows.append((1e3 * (t1 - t0), 1e3 * (t2 - t1), 1e3 * (t3 - t2), info["timings_ms"]["gar"] / n_ok,
                     info["timings_ms"]["penetration"], int(info["valid"].sum())))
    plain.close()
    env.close()
    step, ours_ms, plain_ms, gar, pen, nv = (np.median(c) for c in zip(*rows))
    res = {
        "step_ms": float(step), "raw_render_mujoco_renderer_ms": float(plain_ms),
        "raw_render_rotenv_ms": float(ours_ms), "step_over_render_mujoco_renderer": float(step / plain_ms),
        "step_over_render_rotenv": float(step / ours_ms), "gar_ms_per_object": float(gar),
        "penetration_ms_per_scene": float(pen), "steps": steps, "num_objects": num_objects,
        "size": f"{width}x{height}", "profile": "fast", "median_valid_objects": float(nv),
    }
    if verbose:
        print(f"rotenv bench: {steps} random views, {num_objects} objects, {width}x{height}, fast profile (medians)")
        print(f"  raw render, mujoco.Renderer (3 passes)    {res['raw_render_mujoco_renderer_ms']:8.1f} ms")
        print(f"  raw render, rotenv renderer (2 passes)    {res['raw_render_rotenv_ms']:8.1f} ms")
        print(f"  env step (geometric + GAR + all metrics)  {res['step_ms']:8.1f} ms")
        print(f"  step / raw render (mujoco.Renderer)       {res['step_over_render_mujoco_renderer']:8.2f}   (target <= 2.0)")
        print(f"  step / raw render (rotenv renderer)       {res['step_over_render_rotenv']:8.2f}")
        print(f"  GAR per object                            {res['gar_ms_per_object']:8.2f} ms (target <= 20)")
        print(f"  penetration per scene                     {res['penetration_ms_per_scene']:8.2f} ms")
        print(f"  valid objects per view (median)           {res['median_valid_objects']:8.1f}")
    return res
