"""Step-time benchmark: everything measured in one run, on the same machine state, reported as ratios.

Two raw-render baselines for the same views (RGB + depth + segmentation, the images an observation needs):
``mujoco.Renderer`` with its three passes (what a user would write), and
rotenv's own two-pass renderer (the stricter one: it is what the step itself pays). env step = rotate the
camera, render, geometric reconstruction, GAR, all metrics, info. The targets (:data:`STEP_TARGETS`,
:data:`SWEEP_TARGET`) are printed with the measured value and whether each is met, after a per-stage
breakdown of the step (``info["timings_ms"]``: render, depth, reconstruct, pose stage, GAR, layout metrics,
penetration, and the rest as ``other``).

The step's cost grows with the number of objects that pass the visibility filter (only those are
reconstructed, refined and compared), so the views are chosen on purpose and the count is printed:

* ``sweep``: the demo's views, each axis over its action bounds in 5 deg steps (roll +-30, pitch and
  yaw +-20); at the larger angles objects leave the shared field of view.
* ``all-visible``: small random rotations (within +-5 deg on each axis), where every object stays
  valid: the most work a step does.
"""
from __future__ import annotations

import os
import time

import gymnasium as gym
import mujoco
import numpy as np

import rotenv
from rotenv.agents.bench_busy import (BUSY_TARGETS, format_busy_benchmark, gar_ms_per_object, median_or_nan,
                                      run_busy_benchmark)
from rotenv.errors import InvalidConfigError, RotenvInputError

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
    raise RotenvInputError(f"unknown view set {view_set!r}; known: {', '.join(VIEW_SETS)}")


#: the step's stages as ``info["timings_ms"]`` names them
STAGES = ("render", "depth", "reconstruct", "pose_stage", "gar", "layout_metrics", "penetration")

#: (label, result key, comparison, target) of the step, measured on the ``all-visible`` views (every object
#: valid: the most work a step does)
STEP_TARGETS = (
    ("pipeline per step, render excluded (ms)", "pipeline_ms", "<=", 12.0),
    ("step / raw render (mujoco.Renderer)", "step_over_render_mujoco_renderer", "<=", 1.5),
    ("GAR per object (ms)", "gar_ms_per_object", "<=", 1.5),
    ("layout metrics per object (ms)", "layout_metrics_ms_per_object", "<=", 1.0),
    ("homography step / camera step", "homography_over_camera_step", "<=", 0.5),
)
#: the sweep's target: 2 workers against serial on a default-size sweep
SWEEP_TARGET = ("sweep speed-up, 2 workers / serial", "speedup", ">=", 1.8)


def _met(value: float, op: str, target: float) -> bool:
    return bool(value <= target) if op == "<=" else bool(value >= target)


def _measure(env, plain: mujoco.Renderer, actions: np.ndarray) -> dict:
    ours, data, cam = env.protocol.renderer, env.data, env.source.scene.camera_id
    rows, stages, gar = [], [], []
    for a in actions:
        t0 = time.perf_counter()
        _, _, _, _, info = env.step(a)
        t1 = time.perf_counter()
        ours.render(data, cam)  # the same view again: raw render only
        t2 = time.perf_counter()
        _mujoco_renderer_frame(plain, data, cam)
        t3 = time.perf_counter()
        tm = info["timings_ms"]
        n_valid = int(info["valid"].sum())
        rows.append((1e3 * (t1 - t0), 1e3 * (t2 - t1), 1e3 * (t3 - t2), tm["layout_metrics"] / max(1, n_valid),
                     tm["penetration"], n_valid))
        gar.append(gar_ms_per_object(env, info))
        stage = {k: float(tm.get(k, 0.0)) for k in STAGES}
        stage["other"] = 1e3 * (t1 - t0) - sum(stage.values())
        stages.append(stage)
    step, ours_ms, plain_ms, lay, pen, nv = (float(np.median(c)) for c in zip(*rows))
    render = float(np.median([st["render"] for st in stages]))
    return {"views": len(actions), "step_ms": step, "raw_render_mujoco_renderer_ms": plain_ms,
            "raw_render_rotenv_ms": ours_ms, "step_over_render_mujoco_renderer": step / plain_ms,
            "step_over_render_rotenv": step / ours_ms, "pipeline_ms": step - render,
            "gar_ms_per_object": median_or_nan(gar), "layout_metrics_ms_per_object": lay,
            "penetration_ms_per_scene": pen, "median_valid_objects": nv,
            "stages_ms": {k: float(np.median([st[k] for st in stages])) for k in stages[0]}}


def _step_ms(env, actions: np.ndarray) -> float:
    """Median wall time (ms) of ``env.step`` over ``actions``."""
    times = []
    for a in actions:
        t0 = time.perf_counter()
        env.step(a)
        times.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(times))


def run_step_benchmark(steps: int = 20, num_objects: int = 5, width: int = 640, height: int = 480,
                       seed: int = 0, verbose: bool = True, sweep_episodes: int | None = 2,
                       busy_runs: int | None = 3) -> dict:
    """Median timings per view set (see the module docstring), the homography-mode step against the
    camera-mode step on the all-visible views, (unless ``busy_runs`` is None) the all-visible step idle and
    beside as many busy processes as cores, ``busy_runs`` times (:func:`rotenv.agents.bench_busy.run_busy_benchmark`),
    and (unless ``sweep_episodes`` is None) :func:`run_sweep_benchmark`. Returns ``{view_set: {metric: value},
    "homography": {...}, "busy": {...}, "workers": {...}, "targets": [{"target", "measured", "goal", "met"}]}``."""
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InvalidConfigError(f"steps must be an integer >= 1 (env steps timed per view set), got {steps!r}")
    if busy_runs is not None and (isinstance(busy_runs, bool) or not isinstance(busy_runs, (int, np.integer))
                                  or busy_runs < 1):
        raise InvalidConfigError(f"busy_runs must be an integer >= 1 (idle/busy measurements) or None, "
                                 f"got {busy_runs!r}")
    kw = dict(num_objects=num_objects, width=width, height=height, reconstructor="geometric", gar=True,
              record_timings=True)
    env = gym.make(rotenv.ENV_ID, **kw).unwrapped
    env.reset(seed=seed)
    plain = mujoco.Renderer(env.model, height=height, width=width)
    for f in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
        plain.scene.flags[f] = False  # the fast profile's settings
    lim_deg = np.degrees(env.max_rotation_rad)
    try:
        _measure(env, plain, bench_views("all-visible", 3, lim_deg, seed + 1))  # warm-up
        res: dict = {vs: _measure(env, plain, bench_views(vs, steps, lim_deg, seed)) for vs in VIEW_SETS}
        if busy_runs is not None:
            res["busy"] = run_busy_benchmark(env, bench_views("all-visible", steps, lim_deg, seed), runs=busy_runs,
                                             verbose=False)
    finally:
        plain.close()
        env.close()
    # homography mode against camera mode: the same scene and views, one mode after the other
    views = bench_views("all-visible", steps, lim_deg, seed)
    envs = {m: gym.make(rotenv.ENV_ID, rotation_mode=m, **kw).unwrapped for m in ("camera", "homography")}
    try:
        for e in envs.values():
            e.reset(seed=seed)
            _step_ms(e, views[:2])  # warm-up
        cam_ms, hom_ms = (_step_ms(envs[m], views) for m in ("camera", "homography"))
    finally:
        for e in envs.values():
            e.close()
    res["homography"] = {"camera_step_ms": cam_ms, "homography_step_ms": hom_ms}
    res["all-visible"]["homography_over_camera_step"] = hom_ms / cam_ms
    targets = [(label, res["all-visible"][key], op, goal) for label, key, op, goal in STEP_TARGETS]
    if "busy" in res:
        targets += [(label, res["busy"][key], op, goal) for label, key, op, goal in BUSY_TARGETS]
    if sweep_episodes is not None:
        res["workers"] = run_sweep_benchmark(episodes=sweep_episodes, width=width, height=height, verbose=False)
        label, key, op, goal = SWEEP_TARGET
        targets.append((label, res["workers"][key], op, goal))
    res["targets"] = [{"target": label, "measured": float(v), "goal": f"{op} {goal:g}", "met": _met(v, op, goal)}
                      for label, v, op, goal in targets]
    if verbose:
        print(format_benchmark(res, num_objects=num_objects, size=f"{width}x{height}"))
    return res


def _startup_probe(width: int, height: int) -> dict:
    """What a fresh worker process pays before its first view, measured in one started as the sweep's
    workers are (their thread caps): Python with rotenv's imports, the env (model compile, GL context), the
    first reset (scene build, settling, the reference view's reconstruction); seconds."""
    import json
    import subprocess
    import sys

    from rotenv.agents.executors import worker_env

    code = ("import time, json; t0 = time.perf_counter(); import numpy as np, gymnasium as gym, rotenv, "
            "rotenv.envs.franka, rotenv.evaluation.pair, rotenv.agents.sweep; t1 = time.perf_counter(); "
            f"env = gym.make(rotenv.ENV_ID, width={int(width)}, height={int(height)}, reconstructor='geometric', "
            "gar=True); t2 = time.perf_counter(); env.reset(seed=0); t3 = time.perf_counter(); env.close(); "
            "print(json.dumps({'imports_s': t1 - t0, 'env_make_s': t2 - t1, 'first_reset_s': t3 - t2}))")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, **worker_env(2)})
    probe = json.loads(out.stdout.strip().splitlines()[-1])
    probe["process_total_s"] = time.perf_counter() - t0
    return probe


def _cpu_s() -> float:
    """CPU-seconds (user + system) of this process and of its children that have ended (the sweep's workers,
    once their pool is shut down)."""
    import resource

    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                  resource.getrusage(resource.RUSAGE_CHILDREN)))


def run_sweep_benchmark(episodes: int = 2, workers: int = 2, width: int = 640, height: int = 480,
                        verbose: bool = True) -> dict:
    """Wall time of a default-size sweep (``rotenv sweep``'s defaults: 5 deg steps over each axis,
    ``episodes`` scenes, geometric + GAR) run serially and with ``workers`` processes into temporary
    folders (their records must agree), the CPU-seconds each run used (workers included), and the start-up a
    fresh worker pays (:func:`_startup_probe`) next to the time of a view: where the rest of the ideal
    speed-up goes. On a shared machine the wall times move with the others' load; the CPU-seconds much less:
    ``workers * serial_cpu_s / workers_cpu_s`` is the most the workers could gain on free cores if the serial
    run used one core."""
    import dataclasses
    import tempfile
    from pathlib import Path

    import pandas as pd

    from rotenv.agents.sweep import SweepConfig, records_equal, run_sweep

    cfg = SweepConfig(step_deg=5.0, episodes=int(episodes),
                      env_kwargs=dict(width=int(width), height=int(height), reconstructor="geometric", gar=True))
    n_views = len(cfg.plan())
    with tempfile.TemporaryDirectory(prefix="rotenv-bench-") as tmp:
        times, cpu = {}, {}
        for name, c in (("serial", cfg), ("workers", dataclasses.replace(cfg, workers=int(workers)))):
            c0, t0 = _cpu_s(), time.perf_counter()
            run_sweep(c, Path(tmp) / name, progress=False)
            times[name], cpu[name] = time.perf_counter() - t0, _cpu_s() - c0
        a, b = (pd.read_parquet(Path(tmp) / n / "records.parquet") for n in ("serial", "workers"))
        same = bool(records_equal(a, b))
        step_ms = float(a["step_ms"].median()) if "step_ms" in a else float("nan")
    probe = _startup_probe(width, height)
    res = {"episodes": int(episodes), "workers": int(workers), "views": n_views, "serial_s": times["serial"],
           "workers_s": times["workers"], "speedup": times["serial"] / times["workers"], "records_equal": same,
           "serial_cpu_s": cpu["serial"], "workers_cpu_s": cpu["workers"], "load_1min": float(os.getloadavg()[0]),
           "median_step_ms": step_ms, **{f"worker_{k}": v for k, v in probe.items()}}
    if verbose:
        print(format_sweep_benchmark(res))
    return res


def format_sweep_benchmark(r: dict) -> str:
    """The sweep benchmark as text: both wall times, the speed-up, a fresh worker's start-up."""
    return "\n".join([
        f"  sweep of {r['views']} views ({r['episodes']} episode{'s' if r['episodes'] != 1 else ''}): serial {r['serial_s']:.1f} s, {r['workers']} "
        f"workers {r['workers_s']:.1f} s, x{r['speedup']:.2f}; records equal: {r['records_equal']}",
        f"  CPU-seconds (workers included): serial {r['serial_cpu_s']:.1f}, {r['workers']} workers "
        f"{r['workers_cpu_s']:.1f} ({r['workers_cpu_s'] / r['serial_cpu_s']:.2f}x); load average after "
        f"{r['load_1min']:.2f}",
        f"  a fresh worker's start-up {r['worker_process_total_s']:.2f} s (imports {r['worker_imports_s']:.2f} s, "
        f"env + GL context {r['worker_env_make_s']:.2f} s, first reset {r['worker_first_reset_s']:.2f} s); "
        f"a view {r['median_step_ms']:.0f} ms"])


def format_benchmark(res: dict, num_objects: int, size: str) -> str:
    """The benchmark as plain text: one column per view set, the per-stage breakdown, then the targets."""
    sets = list(VIEW_SETS)
    lines = [f"rotenv bench: {num_objects} objects, {size}, fast profile, geometric + GAR + all metrics "
             f"(medians over the views of each set)", f"  {'':44s}" + "".join(f"{s:>14s}" for s in sets)]
    rows = [("views", "views", "{:14.0f}"),
            ("valid objects per view", "median_valid_objects", "{:14.1f}"),
            ("raw render, mujoco.Renderer (3 passes) ms", "raw_render_mujoco_renderer_ms", "{:14.1f}"),
            ("raw render, rotenv renderer (2 passes) ms", "raw_render_rotenv_ms", "{:14.1f}"),
            ("env step ms", "step_ms", "{:14.1f}"),
            ("pipeline per step, render excluded ms", "pipeline_ms", "{:14.1f}"),
            ("step / raw render (mujoco.Renderer)", "step_over_render_mujoco_renderer", "{:14.2f}"),
            ("step / raw render (rotenv renderer)", "step_over_render_rotenv", "{:14.2f}"),
            ("GAR per object ms", "gar_ms_per_object", "{:14.2f}"),
            ("layout metrics per object ms", "layout_metrics_ms_per_object", "{:14.2f}"),
            ("penetration per scene ms", "penetration_ms_per_scene", "{:14.2f}")]
    for label, key, fmt in rows:
        lines.append(f"  {label:44s}" + "".join(fmt.format(res[s][key]) for s in sets))
    lines.append("  per stage, ms (medians)")
    for k in res[sets[0]]["stages_ms"]:
        lines.append(f"    {k:42s}" + "".join(f"{res[s]['stages_ms'][k]:14.2f}" for s in sets))
    if "homography" in res:
        h = res["homography"]
        lines.append(f"  homography-mode step {h['homography_step_ms']:.1f} ms, camera-mode step "
                     f"{h['camera_step_ms']:.1f} ms (all-visible views, same scene)")
    if "busy" in res:
        lines.append(format_busy_benchmark(res["busy"]))
    if "workers" in res:
        lines.append(format_sweep_benchmark(res["workers"]))
    if "targets" in res:
        lines.append("  targets (step targets on the all-visible views):")
        for t in res["targets"]:
            lines.append(f"    {t['target']:44s} {t['measured']:10.2f}   goal {t['goal']:8s} "
                         f"{'met' if t['met'] else 'MISSED'}")
    return "\n".join(lines)


#: inference targets of the learned models on 2 cores at 640x480
LEARNED_TARGETS = {"depth_ms_per_frame": 60.0, "recon_ms_per_object": 10.0}


def run_learned_benchmark(seeds: tuple[int, ...] = (0, 1, 2), reps: int = 10, threads: int | None = None,
                          width: int = 640, height: int = 480, verbose: bool = True) -> dict:
    """Inference of ``depth="learned"`` (ms per frame: RGB -> PointMap) and ``reconstructor="learned"`` (ms per
    object: one ``reconstruct_view`` over the view's objects), on the reference views of ``seeds``, medians of
    ``reps`` timed calls after a warm-up, next to the raw render of the same view (rotenv's renderer)."""
    from rotenv.depth.learned import LearnedDepth
    from rotenv.recon.learned import LearnedReconstructor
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
                              n_objects=len(env.source.scene.objects))
            pm = depth(obs, np.random.default_rng(0))
            with_pm = obs.with_point_map(pm)
            idx = [i for i in range(obs.n_objects) if len(with_pm.object_points(i)) >= recon.min_points]
            render_ms = median_ms(lambda: env.protocol.renderer.render(env.data, env.source.scene.camera_id))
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
