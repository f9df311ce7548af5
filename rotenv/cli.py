"""``rotenv`` command line: thin over the library and the agents; nothing happens at import."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _json_dict(text: str) -> dict:
    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not valid JSON: {text!r} ({e.msg}); expected e.g. '{{\"alpha\": 0.5}}'") from e
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object like '{{\"alpha\": 0.5}}', got {text!r}")
    return v


def _axes(text: str) -> tuple[str, ...]:
    from rotenv.camera import AXES

    axes = tuple(a.strip() for a in text.split(",") if a.strip())
    bad = [a for a in axes if a not in AXES]
    if bad or not axes:
        raise argparse.ArgumentTypeError(f"--axes {text!r}: each must be one of {','.join(AXES)}")
    return axes


def _add_pipeline_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("pipeline")
    g.add_argument("--scene", default="tabletop", help="scene name in scenes/ or a path (default: tabletop)")
    g.add_argument("--num-objects", type=int, default=None, help="fixed object count (default: scene's 4..6)")
    g.add_argument("--reconstructor", default="geometric", help="oracle | prior_bias | geometric (default)")
    g.add_argument("--reconstructor-kwargs", type=_json_dict, default={}, metavar="JSON",
                   help="options for the reconstructor, e.g. '{\"alpha\": 0.5}'")
    g.add_argument("--pose-stage", default=None, help="two-stage pipeline: icp (default: none, one-stage)")
    g.add_argument("--pose-stage-kwargs", type=_json_dict, default={}, metavar="JSON")
    g.add_argument("--depth", default="gt", help="point-map source: gt (default) | sensor")
    g.add_argument("--depth-kwargs", type=_json_dict, default={}, metavar="JSON")
    g.add_argument("--gar", action=argparse.BooleanOptionalAction, default=True,
                   help="run Gravity-Aware Refinement (default: on)")
    g.add_argument("--gar-kwargs", type=_json_dict, default={}, metavar="JSON")
    g.add_argument("--width", type=int, default=640)
    g.add_argument("--height", type=int, default=480)
    g.add_argument("--render-profile", default="fast", choices=["fast", "quality"])


def _pipeline_defaults() -> argparse.Namespace:
    p = argparse.ArgumentParser()
    _add_pipeline_args(p)
    return p.parse_args([])


def _env_kwargs(a: argparse.Namespace) -> dict:
    kw = {"scene": a.scene, "reconstructor": a.reconstructor, "reconstructor_kwargs": a.reconstructor_kwargs,
          "depth": a.depth, "depth_kwargs": a.depth_kwargs, "gar": a.gar, "gar_kwargs": a.gar_kwargs,
          "width": a.width, "height": a.height, "render_profile": a.render_profile}
    if a.pose_stage:
        kw["pose_stage"] = a.pose_stage
        kw["pose_stage_kwargs"] = a.pose_stage_kwargs
    if a.num_objects is not None:
        kw["num_objects"] = a.num_objects
    return kw


def _print_outputs(header: str, paths: dict, text_file=None) -> None:
    """What a command wrote: a header, one line per file, then the Markdown summary if there is one."""
    print(f"\n{header}")
    for k, p in paths.items():
        print(f"  {k:20s} {p}")
    if text_file is not None and Path(text_file).exists():
        print()
        print(Path(text_file).read_text())


_SWEEP_DEFAULTS = {"axes": ("roll", "pitch", "yaw"), "step_deg": 5.0, "episodes": 2, "seed": 0}


def cmd_sweep(a: argparse.Namespace) -> int:
    from rotenv.agents.sweep import SweepConfig, run_sweep

    run_kw = {"workers": a.workers, "executor": a.executor or "auto"}
    if a.ray_address:
        run_kw["ray_address"] = a.ray_address
    seeds = [int(x) for x in a.seeds.split(",")] if a.seeds else None
    if a.config:
        # the file is the base; a flag overrides it only when given (differs from its default)
        over: dict = {k: getattr(a, k) for k, d in _SWEEP_DEFAULTS.items() if getattr(a, k) != d}
        env_given = {k: v for k, v in _env_kwargs(a).items() if v != _env_kwargs(_pipeline_defaults()).get(k)}
        if "scene" in env_given:
            over["scenes"] = env_given.pop("scene").split(",")
        if env_given:
            over["env"] = env_given
        if seeds:
            over["seeds"] = seeds
        over.update({k: v for k, v in run_kw.items() if k != "executor" or a.executor})
        cfg = SweepConfig.from_file(a.config, overrides=over)
    else:
        env_kw = _env_kwargs(a)
        scenes = env_kw.pop("scene").split(",")
        extra = {"seeds": seeds} if seeds else {"episodes": a.episodes, "seed": a.seed}
        cfg = SweepConfig(axes=a.axes, step_deg=a.step_deg, env_kwargs=env_kw, scenes=scenes, **extra, **run_kw)
    paths = run_sweep(cfg, a.out, progress=not a.quiet, max_views=a.max_views)
    _print_outputs(f"rotenv sweep wrote {a.out}/:", paths, paths["summary"])
    return 0


def cmd_report(a: argparse.Namespace) -> int:
    import pandas as pd

    from rotenv.report import plot_icp_c, write_study_report, write_summary
    from rotenv.results import load_records

    frames = []
    for d in a.dirs:
        df = load_records(Path(d))
        if not df["axis"].isin(["roll", "pitch", "yaw"]).any():
            print(f"{d}: no roll/pitch/yaw sweep records (a replay?); its own summary.md stays as it is")
            continue
        write_summary(df, Path(d))
        plot_icp_c(df, Path(d))
        frames.append(df)
    if not frames:
        raise FileNotFoundError(f"none of {a.dirs} holds sweep records")
    out = Path(a.out) if a.out else (Path(a.dirs[0]) if len(a.dirs) == 1 else Path("runs/report"))
    paths = write_study_report(pd.concat(frames, ignore_index=True), out)
    _print_outputs(f"rotenv report: pooled {len(frames)} run(s) into {out}/:", paths, paths["report"])
    return 0


def cmd_study(a: argparse.Namespace) -> int:
    from rotenv.agents.study import StudyConfig, run_study

    episodes, step = (a.episodes, a.step_deg) if not a.full else (max(a.episodes, 5), min(a.step_deg, 5.0))
    cfg = StudyConfig(episodes=episodes, step_deg=step, seed=a.seed, width=a.width, height=a.height,
                      num_objects=a.num_objects)
    paths = run_study(cfg, a.out, progress=not a.quiet)
    _print_outputs(f"rotenv study wrote {a.out}/ (one folder per pipeline, pooled report):", paths, paths["report"])
    return 0


def cmd_replay(a: argparse.Namespace) -> int:
    from rotenv.agents.replay import run_replay

    res = run_replay(a.file, a.out, _env_kwargs(a), seed=a.seed, every_n=a.every_n, progress=not a.quiet,
                     episode=a.episode, max_frames=a.max_frames)
    _print_outputs(f"rotenv replay wrote {a.out}/:", res["paths"], Path(a.out) / "summary.md")
    return 0


def cmd_search(a: argparse.Namespace) -> int:
    from rotenv.agents.search import SearchConfig, run_search

    cfg = SearchConfig(budget=a.budget, metric=a.metric, seed=a.seed, episode_seed=a.episode_seed,
                       warm_start_fraction=a.warm_start_fraction, landscape_grid=a.landscape_grid,
                       min_valid=a.min_valid, grid_baseline=a.best_grid, env_kwargs=_env_kwargs(a))
    res = run_search(cfg, a.out, progress=not a.quiet)
    r, p, y = res.worst_deg
    print(f"\nrotenv search ({cfg.metric}, budget {cfg.budget}) wrote {a.out}/ worst.json, trace.parquet, landscape.png")
    print(f"  worst rotation: roll {r:+.2f}, pitch {p:+.2f}, yaw {y:+.2f} deg -> {res.value:.3f}")
    if res.random_best_value is not None:
        print(f"  random search (same budget) best: {res.random_best_value:.3f}")
    if res.grid_best_value is not None:
        print(f"  grid (same budget) best: {res.grid_best_value:.3f}")
    return 0


def cmd_check(a: argparse.Namespace) -> int:
    from rotenv.protocol_check import check_protocol, format_protocol_report

    seeds = tuple(int(x) for x in a.seeds.split(","))
    df = check_protocol(env_kwargs={"reconstructor": "oracle", "gar": False, "width": a.width, "height": a.height},
                        seeds=seeds)
    text = format_protocol_report(df)
    print(text)
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        df.to_csv(out / "protocol_check.csv", index=False)
        (out / "protocol_check.md").write_text(text + "\n")
        print(f"wrote {out / 'protocol_check.csv'} and {out / 'protocol_check.md'}")
    return 0 if bool(df["passed"].all()) else 1


def cmd_bench(a: argparse.Namespace) -> int:
    from rotenv.bench import run_step_benchmark

    run_step_benchmark(steps=a.steps, num_objects=a.num_objects, width=a.width, height=a.height, seed=a.seed)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rotenv", description="Stress-test single-view 3D reconstruction under "
                                "robot wrist-camera rotation (MuJoCo Franka + D435-like camera).")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sweep", help="roll/pitch/yaw sweeps; writes records, summary.md and icp_c.png",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    s.add_argument("--axes", type=_axes, default=("roll", "pitch", "yaw"), help="comma-separated axes")
    s.add_argument("--step-deg", type=float, default=5.0, help="angle step; each axis spans its action bounds "
                   "(roll +-30, pitch +-20, yaw +-20 deg)")
    s.add_argument("--episodes", type=int, default=2, help="scenes (episodes), seeds seed..seed+episodes-1")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", default="runs/sweep", help="output folder (a rerun resumes it)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--config", default=None, metavar="FILE", help="sweep config (TOML/YAML/JSON; see "
                   "docs/sweep_config_example.toml): grids, combined rotations, scenes, seeds; flags override it")
    s.add_argument("--seeds", default=None, help="explicit comma-separated scene seeds (instead of --episodes/--seed)")
    s.add_argument("--workers", type=int, default=1, help="parallel episode processes (each its own EGL context)")
    s.add_argument("--executor", default=None, choices=["serial", "process", "ray"],
                   help="default: serial for 1 worker, process otherwise; ray needs pip install 'rotenv[ray]'")
    s.add_argument("--ray-address", default=None, help="Ray cluster address (default: a local Ray instance)")
    s.add_argument("--max-views", type=int, default=None, help="stop after this many views (rerun to resume)")
    _add_pipeline_args(s)
    s.set_defaults(func=cmd_sweep)

    r = sub.add_parser("report", help="study-style tables (I-III, PDE triple) and figures from sweep folders")
    r.add_argument("dirs", nargs="+", help="sweep output folders (one pipeline each; they are pooled)")
    r.add_argument("--out", default=None, help="report folder (default: the folder itself for one run, "
                   "runs/report for several)")
    r.set_defaults(func=cmd_report)

    rp = sub.add_parser("replay", help="replay a recorded Franka trajectory (CSV/NPZ/LeRobot parquet) with the "
                        "real arm; per-frame records and drift.png", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    rp.add_argument("file", nargs="?", default=None, help="trajectory file (default: the shipped wrist-rotation sweep, "
                    "robots/panda/trajectories/wrist_rotation_sweep.csv; schema in its README.md)")
    rp.add_argument("--out", default="runs/replay")
    rp.add_argument("--seed", type=int, default=0, help="scene seed")
    rp.add_argument("--every-n", type=int, default=1, help="replay every n-th frame")
    rp.add_argument("--max-frames", type=int, default=None)
    rp.add_argument("--episode", type=int, default=None, help="LeRobot parquet: episode_index to replay")
    rp.add_argument("--quiet", action="store_true")
    _add_pipeline_args(rp)
    rp.set_defaults(func=cmd_replay)

    se = sub.add_parser("search", help="adversarial worst-angle search (Sobol warm start + CMA-ES, random-search "
                        "baseline); worst.json, trace.parquet, landscape.png",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    se.add_argument("--budget", type=int, default=60, help="env evaluations for the search (and for each baseline)")
    se.add_argument("--metric", default="reward", help="reward, or an info term (e.g. gar_icp_c_deg, pen_rate_delta)")
    se.add_argument("--seed", type=int, default=0, help="optimiser seed")
    se.add_argument("--episode-seed", type=int, default=0, help="scene seed")
    se.add_argument("--warm-start-fraction", type=float, default=0.35)
    se.add_argument("--landscape-grid", type=int, default=7, help="grid per slice of landscape.png (0: no plot)")
    se.add_argument("--min-valid", type=int, default=1, help="views with fewer valid objects score 0")
    se.add_argument("--best-grid", action="store_true", help="also run a same-budget regular grid")
    se.add_argument("--out", default="runs/search")
    se.add_argument("--quiet", action="store_true")
    _add_pipeline_args(se)
    se.set_defaults(func=cmd_search)

    st = sub.add_parser("study", help="run the study's pipelines (one/two-stage, GAR, gt/sensor depth) and "
                        "write the study-style report", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    st.add_argument("--episodes", type=int, default=1, help="scenes per pipeline")
    st.add_argument("--step-deg", type=float, default=10.0)
    st.add_argument("--full", action="store_true", help="scale up: >= 5 scenes and 5 deg steps")
    st.add_argument("--seed", type=int, default=0)
    st.add_argument("--width", type=int, default=640)
    st.add_argument("--height", type=int, default=480)
    st.add_argument("--num-objects", type=int, default=None)
    st.add_argument("--out", default="runs/study")
    st.add_argument("--quiet", action="store_true")
    st.set_defaults(func=cmd_study)

    c = sub.add_parser("check", help="physical checks: 'protocol' = homography views vs true re-renders")
    c.add_argument("what", choices=["protocol"])
    c.add_argument("--seeds", default="0,1", help="comma-separated scene seeds")
    c.add_argument("--width", type=int, default=640)
    c.add_argument("--height", type=int, default=480)
    c.add_argument("--out", default=None, help="also write protocol_check.csv / .md here")
    c.set_defaults(func=cmd_check)

    b = sub.add_parser("bench", help="step time vs raw render time, GAR ms/object, penetration ms/scene",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    b.add_argument("--steps", type=int, default=20)
    b.add_argument("--num-objects", type=int, default=5)
    b.add_argument("--width", type=int, default=640)
    b.add_argument("--height", type=int, default=480)
    b.add_argument("--seed", type=int, default=0)
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    from rotenv.errors import RotenvInputError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (RotenvInputError, FileNotFoundError) as e:  # bad user input: one clear line, no traceback
        print(f"rotenv {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
