"""Step-time benchmark: everything measured in one run, on the same machine state, reported as ratios.

Two raw-render baselines for the same views (RGB + depth + segmentation, the images an observation needs):
``mujoco.Renderer`` with its three passes (what a user would write), and
rotenv's own two-pass renderer (the stricter one: it is what the step itself pays). env step = rotate the
camera, render, geometric reconstruction, GAR, all metrics, info. Targets (issue 2): step / raw render
<= 2.0, GAR <= 20 ms per object.

The step's cost grows with the number of objects that pass the visibility filter (only those are
reconstructed, refined and compared), so the views are chosen on purpose and the count is printed:

* ``sweep``: the demo's views, each axis over its action bounds in 5 deg steps (roll +-30, pitch and
  yaw +-20); at the larger angles objects leave the shared field of view.
* ``all-visible``: small random rotations (within +-5 deg on each axis), where every object stays
  valid: the most work a step does.
"""
from __future__ import annotations

import time

import gymnasium as gym
import mujoco
import numpy as np

import rotenv
from rotenv.errors import InvalidConfigError

VIEW_SETS = ("sweep", "all-visible")


def _mujoco_renderer_frame(r: mujoco.Renderer, data, cam) -> None:
    r.update_scene(data, camera=cam)
    r.render()
    r.enable_depth_rendering()
    r.render()
    r.disable_depth_rendering()
    r.enable_segmentation_rendering()
    r.render()
    r.disable_segmentation_rendering()


def bench_views(view_set: str, steps: int, max_rotation_deg, seed: int) -> np.ndarray:
    """(steps, 3) actions in radians for one of VIEW_SETS (the sweep's views thinned evenly to ``steps``)."""
    if view_set == "sweep":
        views = [np.radians(np.eye(3)[k] * a) for k, lim in enumerate(max_rotation_deg)
                 for a in np.arange(-lim, lim + 1e-9, 5.0) if a != 0]
        pick = np.unique(np.linspace(0, len(views) - 1, min(steps, len(views))).round().astype(int))
        return np.array([views[i] for i in pick])
    if view_set == "all-visible":
        return np.radians(np.random.default_rng(seed).uniform(-5.0, 5.0, size=(steps, 3)))
    raise ValueError(f"unknown view set {view_set!r}; known: {', '.join(VIEW_SETS)}")


def _measure(env, plain: mujoco.Renderer, actions: np.ndarray) -> dict:
    ours, data, cam = env.protocol.renderer, env.data, env.scene.camera_id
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
    step, ours_ms, plain_ms, gar, pen, nv = (float(np.median(c)) for c in zip(*rows))
    return {"views": len(actions), "step_ms": step, "raw_render_mujoco_renderer_ms": plain_ms,
            "raw_render_rotenv_ms": ours_ms, "step_over_render_mujoco_renderer": step / plain_ms,
            "step_over_render_rotenv": step / ours_ms, "gar_ms_per_object": gar, "penetration_ms_per_scene": pen,
            "median_valid_objects": nv}


def run_step_benchmark(steps: int = 20, num_objects: int = 5, width: int = 640, height: int = 480,
                       seed: int = 0, verbose: bool = True) -> dict:
    """Median timings per view set (see the module docstring); returns ``{view_set: {metric: value}}``."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InvalidConfigError(f"steps must be an integer >= 1 (env steps timed per view set), got {steps!r}")
    env = gym.make(rotenv.ENV_ID, num_objects=num_objects, width=width, height=height,
                   reconstructor="geometric", gar=True, record_timings=True).unwrapped
    env.reset(seed=seed)
    plain = mujoco.Renderer(env.model, height=height, width=width)
    for f in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
        plain.scene.flags[f] = False  # the fast profile's settings
    try:
        _measure(env, plain, bench_views("all-visible", 3, np.degrees(env.max_rotation_rad), seed + 1))  # warm-up
        res = {vs: _measure(env, plain, bench_views(vs, steps, np.degrees(env.max_rotation_rad), seed)) for vs in VIEW_SETS}
    finally:
        plain.close()
        env.close()
    if verbose:
        print(format_benchmark(res, num_objects=num_objects, size=f"{width}x{height}"))
    return res


def format_benchmark(res: dict, num_objects: int, size: str) -> str:
    """The benchmark as a plain-text table, one column per view set."""
    sets = list(res)
    lines = [f"rotenv bench: {num_objects} objects, {size}, fast profile, geometric + GAR + all metrics "
             f"(medians over the views of each set)", f"  {'':44s}" + "".join(f"{s:>14s}" for s in sets)]
    rows = [("views", "views", "{:14.0f}"),
            ("valid objects per view", "median_valid_objects", "{:14.1f}"),
            ("raw render, mujoco.Renderer (3 passes) ms", "raw_render_mujoco_renderer_ms", "{:14.1f}"),
            ("raw render, rotenv renderer (2 passes) ms", "raw_render_rotenv_ms", "{:14.1f}"),
            ("env step ms", "step_ms", "{:14.1f}"),
            ("step / raw render (mujoco.Renderer)", "step_over_render_mujoco_renderer", "{:14.2f}"),
            ("step / raw render (rotenv renderer)", "step_over_render_rotenv", "{:14.2f}"),
            ("GAR per object ms", "gar_ms_per_object", "{:14.2f}"),
            ("penetration per scene ms", "penetration_ms_per_scene", "{:14.2f}")]
    for label, key, fmt in rows:
        lines.append(f"  {label:44s}" + "".join(fmt.format(res[s][key]) for s in sets))
    lines.append("  targets: step / raw render (mujoco.Renderer) <= 2.0; GAR per object <= 20 ms")
    return "\n".join(lines)


#: inference targets of the learned models on 2 cores at 640x480
LEARNED_TARGETS = {"depth_ms_per_frame": 60.0, "recon_ms_per_object": 10.0}


def run_learned_benchmark(seeds: tuple[int, ...] = (0, 1, 2), reps: int = 10, threads: int | None = None,
                          width: int = 640, height: int = 480, verbose: bool = True) -> dict:
    """Inference of ``depth="learned"`` (ms per frame: RGB -> PointMap) and ``reconstructor="learned"`` (ms per
    object: one ``reconstruct_view`` over the view's objects), on the reference views of ``seeds``, medians of
    ``reps`` timed calls after a warm-up, next to the raw render of the same view (rotenv's renderer)."""
    from rotenv.learned.depth_net import LearnedDepth
    from rotenv.learned.recon_net import LearnedReconstructor
    from rotenv.observation import Observation

    depth, recon = LearnedDepth(threads=threads), LearnedReconstructor(threads=threads)

    def median_ms(fn) -> float:
        fn()
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            times.append(1e3 * (time.perf_counter() - t0))
        return float(np.median(times))

    rows = []
    env = gym.make(rotenv.ENV_ID, width=width, height=height, reconstructor="geometric", gar=False).unwrapped
    try:
        for seed in seeds:
            env.reset(seed=int(seed))
            frame, _ = env.protocol.observe()
            obs = Observation(rgb=frame.rgb, instance=frame.instance, K=env.intrinsics.K,
                              n_objects=len(env.scene.objects))
            pm = depth(obs, np.random.default_rng(0))
            with_pm = obs.with_point_map(pm)
            idx = [i for i in range(obs.n_objects) if len(with_pm.object_points(i)) >= recon.min_points]
            render_ms = median_ms(lambda: env.protocol.renderer.render(env.data, env.scene.camera_id))
            depth_ms = median_ms(lambda: depth(obs, np.random.default_rng(0)))
            recon_ms = median_ms(lambda: recon.reconstruct_view(with_pm, idx))
            rows.append((render_ms, depth_ms, recon_ms / max(1, len(idx)), len(idx)))
    finally:
        env.close()
    render_ms, depth_ms, recon_obj_ms, n = (float(np.median(c)) for c in zip(*rows))
    res = {"views": len(rows), "objects_per_view": n, "raw_render_rotenv_ms": render_ms, "depth_ms_per_frame": depth_ms,
           "recon_ms_per_object": recon_obj_ms, "depth_over_render": depth_ms / render_ms,
           "torch_threads": __import__("torch").get_num_threads()}
    if verbose:
        print(f"rotenv bench --learned: {width}x{height}, {res['views']} reference views, torch threads "
              f"{res['torch_threads']} (medians)")
        print(f"  raw render, rotenv renderer (2 passes) ms {render_ms:10.1f}")
        for key, label in (("depth_ms_per_frame", "learned depth ms per frame"),
                           ("recon_ms_per_object", "learned recon ms per object")):
            target = LEARNED_TARGETS[key]
            print(f"  {label:42s} {res[key]:10.1f}   target <= {target:g}: {'met' if res[key] <= target else 'MISSED'}")
        print(f"  learned depth / raw render               {res['depth_over_render']:10.2f}")
    return res
