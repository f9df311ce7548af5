"""Step-time benchmark: everything measured in one run, on the same machine state, reported as ratios.

raw render = RGB + depth + segmentation of the wrist view (the three passes an observation needs);
env step = rotate camera, render, geometric reconstruction, GAR, all metrics, info. Targets (issue):
step / raw render <= 2.0, GAR <= 20 ms per object.
"""
from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

import rotenv


def run_step_benchmark(steps: int = 20, num_objects: int = 5, width: int = 640, height: int = 480,
                       seed: int = 0, verbose: bool = True) -> dict:
    env = gym.make(rotenv.ENV_ID, num_objects=num_objects, width=width, height=height,
                   reconstructor="geometric", gar=True, record_timings=True).unwrapped
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, size=(steps, 3))
    renderer, data, cam = env._renderer, env.data, env.scene.camera_id
    for a in actions[:3]:  # warm-up
        env.step(a)
        renderer.render(data, cam)
    step_ms, render_ms, gar_ms, pen_ms, n_valid = [], [], [], [], []
    for a in actions:
        t0 = time.perf_counter()
        _, _, _, _, info = env.step(a)
        t1 = time.perf_counter()
        renderer.render(data, cam)  # the same view again: raw render only
        t2 = time.perf_counter()
        step_ms.append(1e3 * (t1 - t0))
        render_ms.append(1e3 * (t2 - t1))
        gar_ms.append(info["timings_ms"]["gar"] / max(1, sum(o.ok for o in env._ref_view.objects)))
        pen_ms.append(info["timings_ms"]["penetration"])
        n_valid.append(int(info["valid"].sum()))
    env.close()
    res = {
        "raw_render_ms": float(np.median(render_ms)), "step_ms": float(np.median(step_ms)),
        "step_over_render": float(np.median(step_ms) / np.median(render_ms)),
        "gar_ms_per_object": float(np.median(gar_ms)), "penetration_ms_per_scene": float(np.median(pen_ms)),
        "steps": steps, "num_objects": num_objects, "size": f"{width}x{height}", "profile": "fast",
        "median_valid_objects": float(np.median(n_valid)),
    }
    if verbose:
        print(f"rotenv bench: {steps} steps, {num_objects} objects, {width}x{height} fast profile (medians)")
        print(f"  raw render (RGB+depth+seg)     {res['raw_render_ms']:8.1f} ms")
        print(f"  env step (geometric+GAR+all)   {res['step_ms']:8.1f} ms")
        print(f"  step / raw render              {res['step_over_render']:8.2f}   (target <= 2.0)")
        print(f"  GAR per object                 {res['gar_ms_per_object']:8.2f} ms (target <= 20)")
        print(f"  penetration per scene          {res['penetration_ms_per_scene']:8.2f} ms")
    return res
