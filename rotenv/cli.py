"""``rotenv`` command line: thin over the library and the agents; nothing happens at import."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import warnings
from pathlib import Path


def _json_dict(text: str) -> dict:
    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not valid JSON: {text!r} ({e.msg}); expected e.g. '{{\"alpha\": 0.5}}'") from e
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object like '{{\"alpha\": 0.5}}', got {text!r}")
    return v


def _int_at_least(lo: int, what: str = "an integer"):
    """An argparse type: an integer >= ``lo``; anything else is refused with what was given."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} >= {lo}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected {what} >= {lo}, got {v}")
        return v
    return parse


_positive_int = _int_at_least(1)
_seed = _int_at_least(0, "a seed (an integer)")


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 1], got {text!r}") from None
    if not (0.0 < v <= 1.0):
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 1], got {text!r}")
    return v


def _grid_points(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or not (v == 0 or v >= 2):
        raise argparse.ArgumentTypeError(f"expected 0 (no landscape) or an integer >= 2 (points per axis), "
                                         f"got {text!r}")
    return v


def _seed_list(text: str) -> tuple[int, ...]:
    """Comma-separated scene seeds (integers >= 0), e.g. ``0,1,5``."""
    items = [x.strip() for x in text.split(",")]
    bad = [repr(x) if x else "an empty entry" for x in items if not x.lstrip("+").isdigit()]
    if bad:
        raise argparse.ArgumentTypeError(f"expected comma-separated seeds (integers >= 0) like 0,1,5, got {text!r} "
                                         f"({', '.join(dict.fromkeys(bad))} is not one)")
    return tuple(int(x) for x in items)


def _axes(text: str) -> tuple[str, ...]:
    from rotenv.camera import AXES

    axes = tuple(a.strip() for a in text.split(",") if a.strip())
    bad = [a for a in axes if a not in AXES]
    if bad or not axes:
        raise argparse.ArgumentTypeError(f"--axes {text!r}: each must be one of {','.join(AXES)}")
    return axes


class _Parser(argparse.ArgumentParser):
    """argparse's parser, with an error as one line (``rotenv <command>: error: ...``, exit code 2) that
    points at ``--help`` instead of printing the whole usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every subcommand's help: an option's help ends with ``(default: X)``, appended here from the option's
    default, unless the help says its default in words already (``(default: ...)`` written in it, which only
    options whose default is ``None`` do, saying what leaving them out means), the default is ``None``, or
    the option is an on/off switch (``store_true``). Help strings never repeat a default the formatter adds."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("(default" in text or action.default is None
                or isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction))):
            return text
        return super()._get_help_string(action)


def _add_pipeline_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("pipeline")
    g.add_argument("--scene", default="tabletop", help="scene name in scenes/ or a path")
    g.add_argument("--num-objects", type=_positive_int, default=None,
                   help="fixed object count (default: the scene's 4..6)")
    g.add_argument("--reconstructor", default="geometric", help="a registered reconstructor: geometric, oracle, "
                   "prior_bias or a plugin's (rotenv list)")
    g.add_argument("--reconstructor-kwargs", type=_json_dict, default={}, metavar="JSON",
                   help="options for the reconstructor, e.g. '{\"alpha\": 0.5}'")
    g.add_argument("--pose-stage", default=None, help="two-stage pipeline: icp or a plugin's (rotenv list) "
                   "(default: none, one-stage)")
    g.add_argument("--pose-stage-kwargs", type=_json_dict, default={}, metavar="JSON",
                   help="options for the pose stage")
    g.add_argument("--depth", default="gt", help="point-map source: gt, sensor or a plugin's (rotenv list)")
    g.add_argument("--depth-kwargs", type=_json_dict, default={}, metavar="JSON",
                   help="options for the depth source")
    g.add_argument("--gar", action=argparse.BooleanOptionalAction, default=True,
                   help="run Gravity-Aware Refinement")
    g.add_argument("--gar-kwargs", type=_json_dict, default={}, metavar="JSON", help="options for GAR")
    g.add_argument("--gravity", default="gt", help="gravity cue for GAR: gt, plane (supporting plane of the point map); "
                   "on frames also imu (the frames' own gravity)")
    g.add_argument("--width", type=int, default=640, help="image width (px)")
    g.add_argument("--height", type=int, default=480, help="image height (px)")
    g.add_argument("--render-profile", default="fast", choices=["fast", "quality"], help="MuJoCo render settings")


def _env_kwargs(a: argparse.Namespace) -> dict:
    kw = {"scene": a.scene, "reconstructor": a.reconstructor, "reconstructor_kwargs": a.reconstructor_kwargs,
          "depth": a.depth, "depth_kwargs": a.depth_kwargs, "gar": a.gar, "gar_kwargs": a.gar_kwargs,
          "width": a.width, "height": a.height, "render_profile": a.render_profile}
    if a.pose_stage:
        kw["pose_stage"] = a.pose_stage
        kw["pose_stage_kwargs"] = a.pose_stage_kwargs
    if a.num_objects is not None:
        kw["num_objects"] = a.num_objects
    if getattr(a, "gravity", "gt") != "gt":
        kw["gravity"] = a.gravity
    return kw


def _print_outputs(header: str, paths: dict, text_file=None) -> None:
    """What a command wrote: a header, one line per file, then the Markdown summary if there is one."""
    print(f"\n{header}")
    for k, p in paths.items():
        print(f"  {k:20s} {p}")
    if text_file is not None and Path(text_file).exists():
        print()
        print(Path(text_file).read_text())


#: rotenv.agents.search.WARM_STARTS, spelled here so that building the parser imports no agent
_WARM_STARTS = ("sobol", "grid")
#: sweep flags that map onto top-level keys of a sweep config file (pipeline flags go to its [env] table)
_SWEEP_KEYS = ("axes", "step_deg", "episodes", "seed", "workers", "executor", "ray_address")


def sweep_config_from_args(a: argparse.Namespace, keys: tuple[str, ...], given: set[str], seeds: list | None,
                           run_kw: dict | None = None):
    """The :class:`SweepConfig` of a sweep-like command (``sweep``, ``export``): the ``--config`` file as the
    base with only the typed flags (``given``; ``keys`` and the pipeline flags) overriding it, or the flags
    alone; ``run_kw`` (workers, executor) where the command runs episodes itself."""
    from rotenv.agents.sweep import SweepConfig

    if a.config:
        # the file is the base; a flag overrides it only when it was typed on the command line
        over: dict = {k: getattr(a, k) for k in keys if k in given}
        env_given = {k: v for k, v in _env_kwargs(a).items() if k in given and k != "scene"}
        if env_given:
            over["env"] = env_given
        if "scene" in given:
            over["scenes"] = a.scene.split(",")
        if seeds:
            over["seeds"] = seeds
        return SweepConfig.from_file(a.config, overrides=over)
    env_kw = _env_kwargs(a)
    scenes = env_kw.pop("scene").split(",")
    extra = {"seeds": seeds} if seeds else {"episodes": a.episodes, "seed": a.seed}
    return SweepConfig(axes=a.axes, step_deg=a.step_deg, env_kwargs=env_kw, scenes=scenes, **extra, **(run_kw or {}))


def cmd_sweep(a: argparse.Namespace) -> int:
    from rotenv.agents.sweep import run_sweep

    given = _given_dests(a.argv) if (a.config or a.frames) else set()
    seeds = list(a.seeds) if a.seeds else None
    if a.homography_kwargs is not None and not a.frames:
        from rotenv.errors import InvalidConfigError

        raise InvalidConfigError("--homography-kwargs applies to --frames sweeps (a frame is the source of the crops)")
    if a.frames:
        from rotenv.frames_cli import frames_sweep_config

        cfg = frames_sweep_config(a, _env_kwargs(a), seeds, given)
    else:
        run_kw = {"workers": a.workers, "executor": a.executor or "auto"}
        if a.ray_address:
            run_kw["ray_address"] = a.ray_address
        cfg = sweep_config_from_args(a, _SWEEP_KEYS, given, seeds, run_kw)
    paths = run_sweep(cfg, a.out, progress=not a.quiet, max_views=a.max_views)
    _print_outputs(f"rotenv sweep wrote {a.out}/:", paths, paths["summary"])
    return 0


def cmd_report(a: argparse.Namespace) -> int:
    from rotenv.report import DEFAULT_REPORT_DIR, write_report

    out = Path(a.out) if a.out else DEFAULT_REPORT_DIR
    skipped: list[str] = []
    paths = write_report(a.dirs, out, on_skip=lambda note: (skipped.append(note), print(note)))
    _print_outputs(f"rotenv report: pooled {len(a.dirs) - len(skipped)} run(s) into {out}/ (the inputs are "
                   f"left as they were):", paths, paths["report"])
    return 0


def cmd_study(a: argparse.Namespace) -> int:
    from rotenv.agents.study import StudyConfig, run_study

    episodes, step = (a.episodes, a.step_deg) if not a.full else (max(a.episodes, 5), min(a.step_deg, 5.0))
    cfg = StudyConfig(episodes=episodes, step_deg=step, seed=a.seed, width=a.width, height=a.height,
                      num_objects=a.num_objects)
    paths = run_study(cfg, a.out, progress=not a.quiet)
    _print_outputs(f"rotenv study wrote {a.out}/ (one folder per pipeline, pooled report):", paths, paths["report"])
    return 0


def cmd_demo(a: argparse.Namespace) -> int:
    from rotenv.agents.study import StudyConfig, run_study

    cfg = StudyConfig(episodes=a.episodes, step_deg=a.step_deg, seed=a.seed, suite="demo")
    paths = run_study(cfg, a.out, progress=not a.quiet)
    _print_outputs(f"rotenv demo wrote {a.out}/ (one folder per pipeline, pooled report):", paths, paths["report"])
    return 0


#: rotenv train MODEL -> (module, config class) of its training code
_TRAINERS = {"depth": ("rotenv.learned.train_depth", "DepthTrainConfig"),
             "recon": ("rotenv.learned.train_recon", "ReconTrainConfig")}


def cmd_train(a: argparse.Namespace) -> int:
    import dataclasses
    import importlib

    mod_name, cls_name = _TRAINERS[a.model]
    mod = importlib.import_module(mod_name)
    cls = getattr(mod, cls_name)
    base = cls.tiny() if a.tiny else cls()
    cfg = dataclasses.replace(base, camera=a.camera, seed=a.seed)
    out = Path(a.out or f"runs/train/{a.model}_{a.camera}_seed{a.seed}")
    mod.train(cfg, out, data_dir=a.data, progress=not a.quiet)
    paths = {k: out / f for k, f in (("weights", "model.safetensors"), ("model card", "model_card.md"),
                                      ("model card (json)", "model_card.json"), ("loss curves", "loss.png"))}
    _print_outputs(f"rotenv train {a.model} wrote {out}/ (use it with {a.model}_kwargs={{'weights': '{out}'}}):",
                   paths, paths["model card"])
    return 0


def cmd_replay(a: argparse.Namespace) -> int:
    from rotenv.agents.replay import run_replay

    res = run_replay(a.file, a.out, _env_kwargs(a), seed=a.seed, every_n=a.every_n, progress=not a.quiet,
                     episode=a.episode, max_frames=a.max_frames)
    _print_outputs(f"rotenv replay wrote {a.out}/:", res["paths"], Path(a.out) / "summary.md")
    return 0


def cmd_search(a: argparse.Namespace) -> int:
    from rotenv.agents.search import SearchConfig, format_result, run_search

    cfg = SearchConfig(budget=a.budget, metric=a.metric, seed=a.seed, episode_seed=a.episode_seed,
                       warm_start=a.warm_start, warm_start_corners=a.warm_start_corners,
                       warm_start_fraction=a.warm_start_fraction, landscape_grid=a.landscape_grid,
                       min_valid=a.min_valid, grid_baseline=a.best_grid, env_kwargs=_env_kwargs(a))
    res = run_search(cfg, a.out, progress=not a.quiet)
    print(format_result(res, a.out))
    return 0


def cmd_check(a: argparse.Namespace) -> int:
    from rotenv.protocol_check import check_protocol, format_protocol_report
    from rotenv.results import check_output_dir

    if a.out:
        check_output_dir(a.out)  # before the views are rendered
    seeds = tuple(a.seeds)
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


def cmd_list(a: argparse.Namespace) -> int:
    from rotenv.registry import describe_all, format_listing

    rows = describe_all()
    if a.family:
        rows = [r for r in rows if r["family"] == a.family]
    if a.json:
        print(json.dumps(rows, indent=2))
    else:
        print(format_listing(rows))
        print(f"\n{sum(r['available'] for r in rows)} of {len(rows)} components can run here. Choose one with "
              "--depth / --reconstructor / --pose-stage (and rotation_mode= in Python); options as JSON in "
              "--*-kwargs.")
    return 0


def cmd_bench(a: argparse.Namespace) -> int:
    from rotenv.bench import run_learned_benchmark, run_step_benchmark

    if a.learned:
        run_learned_benchmark(width=a.width, height=a.height)
        return 0
    run_step_benchmark(steps=a.steps, num_objects=a.num_objects, width=a.width, height=a.height, seed=a.seed,
                       sweep_episodes=None if a.no_sweep else a.sweep_episodes)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="rotenv", description="Stress-test single-view 3D reconstruction under "
                                "robot wrist-camera rotation (MuJoCo Franka + D435-like camera).")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sweep", help="roll/pitch/yaw sweeps; writes records, summary.md and icp_c.png",
                       formatter_class=_HelpFormatter)
    s.add_argument("--axes", type=_axes, default=("roll", "pitch", "yaw"), help="comma-separated axes (default: roll,pitch,yaw)")
    s.add_argument("--step-deg", type=_positive_float, default=5.0, help="angle step; each axis spans its action bounds "
                   "(roll +-30, pitch +-20, yaw +-20 deg)")
    s.add_argument("--episodes", type=_positive_int, default=2, help="scenes (episodes), seeds seed..seed+episodes-1")
    s.add_argument("--seed", type=_seed, default=0, help="first scene seed")
    s.add_argument("--out", default="runs/sweep", help="output folder (a rerun resumes it)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--config", default=None, metavar="FILE", help="sweep config (TOML/YAML/JSON; see "
                   "docs/sweep_config_example.toml): grids, combined rotations, scenes, seeds; flags typed on the "
                   "command line override it")
    s.add_argument("--seeds", type=_seed_list, default=None,
                   help="explicit comma-separated scene seeds (instead of --episodes/--seed)")
    s.add_argument("--workers", type=_positive_int, default=1, help="parallel episode processes (each its own GL context)")
    s.add_argument("--executor", default=None, choices=["serial", "process", "ray"],
                   help="how episodes run (default: serial for 1 worker, process otherwise); ray needs "
                   "pip install 'rotenv[ray]'")
    s.add_argument("--ray-address", default=None, help="Ray cluster address (default: a local Ray instance)")
    s.add_argument("--max-views", type=_positive_int, default=None, help="stop after this many views, rerun to resume "
                   "(default: no limit)")
    s.add_argument("--frames", default=None, metavar="DIR", help="sweep a frame folder (docs/frames.md) instead of "
                   "simulated scenes: one episode per frame (--seeds picks frames by index)")
    s.add_argument("--homography-kwargs", type=_json_dict, default=None, metavar="JSON", help="with --frames: the "
                   "target crop, e.g. '{\"target_hfov_deg\": 40}' (default: the study's 56.9 deg)")
    _add_pipeline_args(s)
    s.set_defaults(func=cmd_sweep)
    from rotenv.frames_cli import add_frames_parser

    add_frames_parser(sub, _HelpFormatter, _seed_list, _positive_int)

    r = sub.add_parser("report", help="study-style tables (I-III, PDE triple) and figures from sweep folders",
                       formatter_class=_HelpFormatter)
    r.add_argument("dirs", nargs="+", help="sweep output folders, or their records.csv / records.parquet (one "
                   "pipeline each; they are pooled); they are only read")
    r.add_argument("--out", default=None, help="report folder, not an input folder nor inside one (default: "
                   "runs/report)")
    r.set_defaults(func=cmd_report)

    rp = sub.add_parser("replay", help="replay a recorded Franka trajectory (CSV/NPZ/LeRobot parquet) with the "
                        "real arm; per-frame records and drift.png", formatter_class=_HelpFormatter)
    rp.add_argument("file", nargs="?", default=None, help="trajectory file (default: the shipped wrist-rotation sweep, "
                    "robots/panda/trajectories/wrist_rotation_sweep.csv; schema in its README.md)")
    rp.add_argument("--out", default="runs/replay", help="output folder: records.csv/.parquet (per frame and "
                    "object), drift.png, summary.md, config.json; a rerun with the same settings resumes it")
    rp.add_argument("--seed", type=_seed, default=0, help="scene seed")
    rp.add_argument("--every-n", type=_positive_int, default=1, help="replay every n-th frame, the first included")
    rp.add_argument("--max-frames", type=_positive_int, default=None, help="replay at most this many frames, evenly spread "
                    "over the trajectory, first and last included; replaces --every-n (default: no limit)")
    rp.add_argument("--episode", type=int, default=None, help="LeRobot parquet: episode_index to replay "
                    "(default: the file's first)")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_pipeline_args(rp)
    rp.set_defaults(func=cmd_replay)

    se = sub.add_parser("search", help="adversarial worst-angle search (Sobol warm start + CMA-ES, random-search "
                        "baseline); worst.json, trace.parquet, landscape.png",
                        formatter_class=_HelpFormatter)
    se.add_argument("--budget", type=_int_at_least(2), default=60, help="env evaluations for the search (and for each baseline)")
    se.add_argument("--metric", default="reward", help="reward, or an info term (e.g. gar_icp_c_deg, pen_rate_delta)")
    se.add_argument("--seed", type=_seed, default=0, help="optimiser seed")
    se.add_argument("--episode-seed", type=_seed, default=0, help="scene seed")
    se.add_argument("--warm-start", default="sobol", choices=list(_WARM_STARTS),
                    help="warm-start point set: scrambled Sobol, or a regular grid (endpoints included)")
    se.add_argument("--warm-start-corners", action=argparse.BooleanOptionalAction, default=True,
                    help="open a Sobol warm start with the 8 corners of the action box (the largest rotations)")
    se.add_argument("--warm-start-fraction", type=_fraction, default=0.35, help="share of --budget spent on the "
                    "warm start; CMA-ES refines with the rest")
    se.add_argument("--landscape-grid", type=_grid_points, default=7, help="grid per slice of landscape.png (0: no plot)")
    se.add_argument("--min-valid", type=_positive_int, default=1, help="views with fewer valid objects score 0")
    se.add_argument("--best-grid", action="store_true", help="also run a same-budget regular grid")
    se.add_argument("--out", default="runs/search", help="output folder: worst.json, trace.parquet/.csv, "
                    "landscape.png")
    se.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_pipeline_args(se)
    se.set_defaults(func=cmd_search)

    st = sub.add_parser("study", help="run the study's pipelines (one/two-stage, GAR, gt/sensor depth) and "
                        "write the study-style report", formatter_class=_HelpFormatter)
    st.add_argument("--episodes", type=_positive_int, default=1, help="scenes per pipeline")
    st.add_argument("--step-deg", type=_positive_float, default=10.0, help="angle step of each axis sweep (deg)")
    st.add_argument("--full", action="store_true", help="scale up: >= 5 scenes and 5 deg steps")
    st.add_argument("--seed", type=_seed, default=0, help="first scene seed")
    st.add_argument("--width", type=int, default=640, help="image width (px)")
    st.add_argument("--height", type=int, default=480, help="image height (px)")
    st.add_argument("--num-objects", type=_positive_int, default=None, help="fixed object count (default: the scene's 4..6)")
    st.add_argument("--out", default="runs/study", help="output folder (one subfolder per pipeline, pooled report)")
    st.add_argument("--quiet", action="store_true", help="no progress bar")
    st.set_defaults(func=cmd_study)

    dm = sub.add_parser("demo", help="what `make demo` runs: geometric on true depth, and the learned "
                        "reconstructor on true and on learned depth, each with and without GAR; pooled report + plots",
                        formatter_class=_HelpFormatter)
    dm.add_argument("--episodes", type=_positive_int, default=2, help="scenes per pipeline")
    dm.add_argument("--step-deg", type=_positive_float, default=5.0, help="angle step of each axis sweep (deg)")
    dm.add_argument("--seed", type=_seed, default=0, help="first scene seed")
    dm.add_argument("--out", default="runs/demo", help="output folder (a rerun resumes it)")
    dm.add_argument("--quiet", action="store_true", help="no progress bar")
    dm.set_defaults(func=cmd_demo)

    tr = sub.add_parser("train", help="train rotenv's learned depth network or reconstructor on its own views "
                        "(CPU, seeded); writes weights, a model card and loss curves", formatter_class=_HelpFormatter)
    tr.add_argument("model", choices=sorted(_TRAINERS), help="depth: monocular metric depth; recon: single-view "
                    "reconstructor (label, rotation, centre, extents per object)")
    tr.add_argument("--camera", default="upright", choices=["upright", "augmented"],
                    help="training views: upright (+-3 deg jitter) or augmented (the action box: roll +-30, "
                         "pitch/yaw +-20 deg)")
    tr.add_argument("--seed", type=_seed, default=0, help="training seed (also picks the training scenes, all "
                    "with scene seeds >= 1,000,000)")
    tr.add_argument("--out", default=None, help="output folder (default runs/train/<model>_<camera>_seed<seed>)")
    tr.add_argument("--data", default=None, help="dataset folder (default <out>/data; written if missing, resumable)")
    tr.add_argument("--tiny", action="store_true", help="a few batches on a few scenes (a smoke test)")
    tr.add_argument("--quiet", action="store_true", help="no progress bars")
    tr.set_defaults(func=cmd_train)

    c = sub.add_parser("check", help="physical checks: 'protocol' = homography views vs true re-renders",
                       formatter_class=_HelpFormatter)
    c.add_argument("what", choices=["protocol"], help="protocol: homography views vs true re-renders")
    c.add_argument("--seeds", type=_seed_list, default=(0, 1), help="comma-separated scene seeds")
    c.add_argument("--width", type=int, default=640, help="image width (px)")
    c.add_argument("--height", type=int, default=480, help="image height (px)")
    c.add_argument("--out", default=None, help="also write protocol_check.csv / .md here (default: print only)")
    c.set_defaults(func=cmd_check)

    ls = sub.add_parser("list", help="every depth source, reconstructor, pose stage and rotation protocol "
                        "(built in or from installed plugins), whether it can run here, and its options",
                        formatter_class=_HelpFormatter)
    ls.add_argument("--family", default=None, choices=["depth source", "reconstructor", "pose stage",
                                                       "rotation protocol"], help="only this family")
    ls.add_argument("--json", action="store_true", help="machine-readable output")
    ls.set_defaults(func=cmd_list)

    from rotenv.cli_byo import add_parsers  # serve, export, score (bring your own model)

    add_parsers(sub)

    b = sub.add_parser("bench", help="step time vs raw render time, per-stage breakdown, homography mode, "
                       "2 workers vs serial; each target with met/MISSED",
                       formatter_class=_HelpFormatter)
    b.add_argument("--steps", type=_positive_int, default=20, help="env steps timed (per view set)")
    b.add_argument("--num-objects", type=_positive_int, default=5, help="fixed object count")
    b.add_argument("--width", type=int, default=640, help="image width (px)")
    b.add_argument("--height", type=int, default=480, help="image height (px)")
    b.add_argument("--seed", type=_seed, default=0, help="scene seed")
    b.add_argument("--sweep-episodes", type=_positive_int, default=2, help="episodes of the sweep run serially and "
                   "with 2 workers (a default-size sweep)")
    b.add_argument("--no-sweep", action="store_true", help="skip the serial vs 2-worker sweep")
    b.add_argument("--learned", action="store_true", help="instead: inference time of the learned depth network "
                   "(ms/frame) and reconstructor (ms/object) against their targets")
    b.set_defaults(func=cmd_bench)
    return p


def _given_dests(argv: list[str] | None) -> set[str]:
    """The options typed on the command line (not left at their defaults): a twin parser whose every
    default is SUPPRESS returns only those. argv is valid here, the real parser has accepted it."""
    twin = build_parser()
    stack = [twin]
    while stack:
        parser = stack.pop()
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                stack.extend(action.choices.values())
            elif not isinstance(action, argparse._HelpAction):
                action.default = argparse.SUPPRESS
        parser._defaults.clear()
    return set(vars(twin.parse_args(argv))) - {"command"}


def _rotenv_roots() -> tuple[str, ...]:
    """The folders of rotenv's own code (the package and its agents), to tell rotenv's warnings apart."""
    import importlib.util

    roots = [str(Path(__file__).resolve().parent)]
    spec = importlib.util.find_spec("rotenv.agents")
    roots += [str(Path(p).resolve()) for p in (spec.submodule_search_locations or [])] if spec else []
    return tuple(roots)


def _one_line_warnings(command: str):
    """A ``warnings.formatwarning`` that writes a warning rotenv's own code raised (a ``UserWarning``) as one
    line, ``rotenv <command>: warning: ...``, and every other warning in Python's own format. (Formatting
    only: code that records warnings, e.g. ``pytest.warns``, still records them.)"""
    original, roots = warnings.formatwarning, _rotenv_roots()

    def fmt(message, category, filename, lineno, line=None):
        if issubclass(category, UserWarning) and str(Path(filename).resolve()).startswith(roots):
            text = str(message)
            if text.startswith("rotenv "):  # already names its command
                text = text.split(": ", 1)[-1]
            return f"rotenv {command}: warning: {text}\n"
        return original(message, category, filename, lineno, line)
    return fmt


def main(argv: list[str] | None = None) -> int:
    from rotenv.errors import RotenvInputError

    args = build_parser().parse_args(argv)
    args.argv = sys.argv[1:] if argv is None else list(argv)
    previous = warnings.formatwarning
    warnings.formatwarning = _one_line_warnings(args.command)
    try:
        return int(args.func(args) or 0)
    except (RotenvInputError, FileNotFoundError) as e:  # bad user input: one clear line, no traceback
        print(f"rotenv {args.command}: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the output went into a pipe that closed early (e.g. `| head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    finally:
        warnings.formatwarning = previous


if __name__ == "__main__":
    sys.exit(main())
