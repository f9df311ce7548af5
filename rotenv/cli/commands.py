"""The ``rotenv`` commands: each reads its parsed arguments and calls the library or an agent (nothing else).

``a.given`` is the set of options typed on the command line (:func:`rotenv.cli.main.given_dests`), so that a
config file's settings are overridden only by flags the user typed.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rotenv.cli.args import env_kwargs_from_args, print_outputs
from rotenv.errors import NothingMeasuredError


#: sweep flags that map onto top-level keys of a sweep config file (pipeline flags go to its [env] table)
SWEEP_KEYS = ("axes", "step_deg", "episodes", "seed", "workers", "executor", "ray_address")


def sweep_config_from_args(a: argparse.Namespace, keys: tuple[str, ...], given: set[str], seeds: list | None,
                           run_kw: dict | None = None):
    """The :class:`SweepConfig` of a sweep-like command (``sweep``, ``export``): the ``--config`` file as the
    base with only the typed flags (``given``; ``keys`` and the pipeline flags) overriding it, or the flags
    alone; ``run_kw`` (workers, executor) where the command runs episodes itself."""
    from rotenv.agents.sweep import SweepConfig

    if a.config:
        # the file is the base; a flag overrides it only when it was typed on the command line
        over: dict = {k: getattr(a, k) for k in keys if k in given}
        env_given = {k: v for k, v in env_kwargs_from_args(a).items() if k in given and k != "scene"}
        if env_given:
            over["env"] = env_given
        if "scene" in given:
            over["scenes"] = a.scene.split(",")
        if seeds:
            over["seeds"] = seeds
        return SweepConfig.from_file(a.config, overrides=over)
    env_kw = env_kwargs_from_args(a)
    scenes = env_kw.pop("scene").split(",")
    extra = {"seeds": seeds} if seeds else {"episodes": a.episodes, "seed": a.seed}
    return SweepConfig(axes=a.axes, step_deg=a.step_deg, env_kwargs=env_kw, scenes=scenes, **extra, **(run_kw or {}))


def cmd_sweep(a: argparse.Namespace) -> int:
    from rotenv.agents.sweep import run_sweep

    given = a.given if (a.config or a.frames) else set()
    seeds = list(a.seeds) if a.seeds else None
    if a.frames:
        from rotenv.cli.frames import frames_sweep_config

        cfg = frames_sweep_config(a, env_kwargs_from_args(a), seeds, given)
    else:
        run_kw = {"workers": a.workers, "executor": a.executor or "auto"}
        if a.ray_address:
            run_kw["ray_address"] = a.ray_address
        cfg = sweep_config_from_args(a, SWEEP_KEYS, given, seeds, run_kw)
    try:
        paths = run_sweep(cfg, a.out, progress=not a.quiet, max_views=a.max_views, save_scenes=a.save_scenes,
                          rerun=a.rerun)
    except NothingMeasuredError as e:  # records and summary are written, but they hold no valid pair
        print_outputs(f"rotenv sweep wrote {a.out}/:", e.paths, e.paths["summary"])
        print(f"rotenv sweep: error: {e}", file=sys.stderr)
        return 1
    print_outputs(f"rotenv sweep wrote {a.out}/:", paths, paths["summary"])
    return 0


def cmd_report(a: argparse.Namespace) -> int:
    from rotenv.reporting.report import DEFAULT_REPORT_DIR, write_report

    out = Path(a.out) if a.out else DEFAULT_REPORT_DIR
    skipped: list[str] = []
    paths = write_report(a.dirs, out, on_skip=lambda note: (skipped.append(note), print(note)))
    print_outputs(f"rotenv report: pooled {len(a.dirs) - len(skipped)} run(s) into {out}/ (the inputs are "
                   f"left as they were):", paths, paths["report"])
    return 0


def cmd_study(a: argparse.Namespace) -> int:
    from rotenv.agents.study import StudyConfig, run_study

    episodes, step = (a.episodes, a.step_deg) if not a.full else (max(a.episodes, 5), min(a.step_deg, 5.0))
    cfg = StudyConfig(episodes=episodes, step_deg=step, seed=a.seed, width=a.width, height=a.height,
                      num_objects=a.num_objects)
    paths = run_study(cfg, a.out, progress=not a.quiet)
    print_outputs(f"rotenv study wrote {a.out}/ (one folder per pipeline, pooled report):", paths, paths["report"])
    return 0


def cmd_demo(a: argparse.Namespace) -> int:
    from rotenv.agents.study import StudyConfig, run_study

    cfg = StudyConfig(episodes=a.episodes, step_deg=a.step_deg, seed=a.seed, suite="demo")
    paths = run_study(cfg, a.out, progress=not a.quiet)
    print_outputs(f"rotenv demo wrote {a.out}/ (one folder per pipeline, pooled report):", paths, paths["report"])
    return 0


#: rotenv train MODEL -> (module, config class) of its training code
TRAINERS = {"depth": ("rotenv.learned.train_depth", "DepthTrainConfig"),
             "recon": ("rotenv.learned.train_recon", "ReconTrainConfig")}


def cmd_train(a: argparse.Namespace) -> int:
    import dataclasses
    import importlib

    mod_name, cls_name = TRAINERS[a.model]
    mod = importlib.import_module(mod_name)
    cls = getattr(mod, cls_name)
    base = cls.tiny() if a.tiny else cls()
    cfg = dataclasses.replace(base, camera=a.camera, seed=a.seed)
    out = Path(a.out or f"runs/train/{a.model}_{a.camera}seed_int{a.seed}")
    mod.train(cfg, out, data_dir=a.data, progress=not a.quiet)
    paths = {k: out / f for k, f in (("weights", "model.safetensors"), ("model card", "model_card.md"),
                                      ("model card (json)", "model_card.json"), ("loss curves", "loss.png"))}
    print_outputs(f"rotenv train {a.model} wrote {out}/ (use it with {a.model}_kwargs={{'weights': '{out}'}}):",
                   paths, paths["model card"])
    return 0


def cmd_replay(a: argparse.Namespace) -> int:
    from rotenv.agents.replay import run_replay

    res = run_replay(a.file, a.out, env_kwargs_from_args(a), seed=a.seed, every_n=a.every_n, progress=not a.quiet,
                     episode=a.episode, max_frames=a.max_frames)
    print_outputs(f"rotenv replay wrote {a.out}/:", res["paths"], Path(a.out) / "summary.md")
    return 0


def cmd_search(a: argparse.Namespace) -> int:
    from rotenv.agents.search import SearchConfig, format_result, run_search

    cfg = SearchConfig(budget=a.budget, metric=a.metric, seed=a.seed, episode_seed=a.episode_seed,
                       warm_start=a.warm_start, warm_start_corners=a.warm_start_corners,
                       warm_start_fraction=a.warm_start_fraction, landscape_grid=a.landscape_grid,
                       min_valid=a.min_valid, grid_baseline=a.best_grid, env_kwargs=env_kwargs_from_args(a))
    res = run_search(cfg, a.out, progress=not a.quiet)
    print(format_result(res, a.out))
    return 0


def cmd_check(a: argparse.Namespace) -> int:
    from rotenv.protocols.check import check_protocol, format_protocol_report
    from rotenv.io.records import check_output_dir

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
              "--depth / --reconstructor / --pose-stage / --gravity (rotation_mode= in Python or a sweep config; "
              "rotenv frames masks --segmenter); "
              "options as JSON in --*-kwargs.")
    return 0


def cmd_bench(a: argparse.Namespace) -> int:
    from rotenv.agents.bench import run_learned_benchmark, run_step_benchmark

    if a.learned:
        run_learned_benchmark(width=a.width, height=a.height)
        return 0
    run_step_benchmark(steps=a.steps, num_objects=a.num_objects, width=a.width, height=a.height, seed=a.seed,
                       sweep_episodes=None if a.no_sweep else a.sweep_episodes,
                       busy_runs=None if a.no_busy else a.busy_runs)
    return 0
