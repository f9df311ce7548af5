"""``rotenv`` command line: the parser and the dispatch; the commands are :mod:`rotenv.cli.commands` (thin over
the library and the agents), their shared argument types :mod:`rotenv.cli.args`. Nothing happens at import."""
from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

from rotenv.camera import AXES
from rotenv.registry import ENTRY_POINT_GROUPS
from rotenv.cli import commands as cmd
from rotenv.cli.args import (HelpFormatter, Parser, add_pipeline_args, axes_list, fraction, grid_points, int_at_least,
                             positive_float, positive_int, seed_int, seed_list)

#: rotenv.agents.search.WARM_STARTS, spelled here so that building the parser imports no agent
WARM_STARTS = ("sobol", "grid")


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="rotenv", description="Stress-test single-view 3D reconstruction under "
                                "robot wrist-camera rotation (MuJoCo Franka + D435-like camera).")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("sweep", help="roll/pitch/yaw sweeps; writes records, summary.md and icp_c.png",
                       formatter_class=HelpFormatter)
    s.add_argument("--axes", type=axes_list, default=",".join(AXES), help="comma-separated axes")
    s.add_argument("--step-deg", type=positive_float, default=5.0, help="angle step; each axis spans its action bounds "
                   "(roll +-30, pitch +-20, yaw +-20 deg)")
    s.add_argument("--episodes", type=positive_int, default=2, help="scenes (episodes), seeds seed..seed+episodes-1")
    s.add_argument("--seed", type=seed_int, default=0, help="first scene seed")
    s.add_argument("--out", default="runs/sweep", help="output folder (a rerun resumes it)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--config", default=None, metavar="FILE", help="sweep config (TOML/YAML/JSON; see "
                   "docs/sweep_config_example.toml): grids, combined rotations, scenes, seeds; flags typed on the "
                   "command line override it")
    s.add_argument("--seeds", type=seed_list, default=None,
                   help="explicit comma-separated scene seeds (instead of --episodes/--seed)")
    s.add_argument("--workers", type=positive_int, default=1, help="parallel episode processes (each its own GL context)")
    s.add_argument("--executor", default=None, choices=["serial", "process", "ray"],
                   help="how episodes run (default: serial for 1 worker, process otherwise); ray needs "
                   "pip install 'rotenv[ray]'")
    s.add_argument("--ray-address", default=None, help="Ray cluster address (default: a local Ray instance)")
    s.add_argument("--max-views", type=positive_int, default=None, help="stop after this many views, rerun to resume "
                   "(default: no limit)")
    s.add_argument("--frames", default=None, metavar="DIR", help="sweep a frame folder (docs/frames.md) instead of "
                   "simulated scenes: one episode per frame (--seeds picks frames by index)")
    s.add_argument("--save-scenes", action="store_true", help="also write each view's GLB scene and wrist picture "
                   "into OUT/scenes/ and third-person pictures of the worst views into OUT/worst_views/ and summary.md")
    s.add_argument("--rerun", default=None, metavar="FILE.rrd", help="also write a rerun recording of the sweep "
                   "(implies --save-scenes; pip install 'rotenv[rerun]'); open it with rotenv view")
    add_pipeline_args(s)
    s.set_defaults(func=cmd.cmd_sweep)
    from rotenv.cli.frames import add_frames_parser
    from rotenv.cli.view import add_view_parser

    add_frames_parser(sub)
    add_view_parser(sub)

    r = sub.add_parser("report", help="study-style tables (I-III, PDE triple) and figures from sweep folders",
                       formatter_class=HelpFormatter)
    r.add_argument("dirs", nargs="+", help="sweep output folders, or their records.csv / records.parquet (one "
                   "pipeline each; they are pooled); they are only read")
    r.add_argument("--out", default=None, help="report folder, not an input folder nor inside one (default: "
                   "runs/report)")
    r.set_defaults(func=cmd.cmd_report)

    rp = sub.add_parser("replay", help="replay a recorded Franka trajectory (CSV/NPZ/LeRobot parquet) with the "
                        "real arm; per-frame records and drift.png", formatter_class=HelpFormatter)
    rp.add_argument("file", nargs="?", default=None, help="trajectory file (default: the shipped wrist-rotation sweep, "
                    "robots/panda/trajectories/wrist_rotation_sweep.csv; schema in its README.md)")
    rp.add_argument("--out", default="runs/replay", help="output folder: records.csv/.parquet (per frame and "
                    "object), drift.png, summary.md, config.json; a rerun with the same settings resumes it")
    rp.add_argument("--seed", type=seed_int, default=0, help="scene seed")
    rp.add_argument("--every-n", type=positive_int, default=1, help="replay every n-th frame, the first included")
    rp.add_argument("--max-frames", type=positive_int, default=None, help="replay at most this many frames, evenly spread "
                    "over the trajectory, first and last included; replaces --every-n (default: no limit)")
    rp.add_argument("--episode", type=int, default=None, help="LeRobot parquet: episode_index to replay "
                    "(default: the file's first)")
    rp.add_argument("--quiet", action="store_true", help="no progress bar")
    add_pipeline_args(rp)
    rp.set_defaults(func=cmd.cmd_replay)

    se = sub.add_parser("search", help="adversarial worst-angle search (Sobol warm start + CMA-ES, random-search "
                        "baseline); worst.json, trace.parquet, landscape.png",
                        formatter_class=HelpFormatter)
    se.add_argument("--budget", type=int_at_least(2), default=60, help="env evaluations for the search (and for each baseline)")
    se.add_argument("--metric", default="reward", help="reward, or an info term (e.g. gar_icp_c_deg, pen_rate_delta)")
    se.add_argument("--seed", type=seed_int, default=0, help="optimiser seed")
    se.add_argument("--episode-seed", type=seed_int, default=0, help="scene seed")
    se.add_argument("--warm-start", default="sobol", choices=list(WARM_STARTS),
                    help="warm-start point set: scrambled Sobol, or a regular grid (endpoints included)")
    se.add_argument("--warm-start-corners", action=argparse.BooleanOptionalAction, default=True,
                    help="open a Sobol warm start with the 8 corners of the action box (the largest rotations)")
    se.add_argument("--warm-start-fraction", type=fraction, default=0.35, help="share of --budget spent on the "
                    "warm start; CMA-ES refines with the rest")
    se.add_argument("--landscape-grid", type=grid_points, default=0, help="N: fill landscape.png's three planes "
                    "through the worst rotation with N x N grids of the metric (3 N^2 evaluations more, outside the "
                    "budget; 0: none, the planes show the evaluated rotations only)")
    se.add_argument("--min-valid", type=positive_int, default=1, help="views with fewer valid objects score 0")
    se.add_argument("--best-grid", action="store_true", help="also run a same-budget regular grid")
    se.add_argument("--out", default="runs/search", help="output folder: worst.json, trace.parquet/.csv, "
                    "landscape.png")
    se.add_argument("--quiet", action="store_true", help="no progress bar")
    add_pipeline_args(se)
    se.set_defaults(func=cmd.cmd_search)

    st = sub.add_parser("study", help="run the study's pipelines (one/two-stage, GAR, gt/sensor depth) and "
                        "write the study-style report", formatter_class=HelpFormatter)
    st.add_argument("--episodes", type=positive_int, default=1, help="scenes per pipeline")
    st.add_argument("--step-deg", type=positive_float, default=10.0, help="angle step of each axis sweep (deg)")
    st.add_argument("--full", action="store_true", help="scale up: >= 5 scenes and 5 deg steps")
    st.add_argument("--seed", type=seed_int, default=0, help="first scene seed")
    st.add_argument("--width", type=int, default=640, help="image width (px)")
    st.add_argument("--height", type=int, default=480, help="image height (px)")
    st.add_argument("--num-objects", type=positive_int, default=None, help="fixed object count (default: the scene's 4..6)")
    st.add_argument("--out", default="runs/study", help="output folder (one subfolder per pipeline, pooled report)")
    st.add_argument("--quiet", action="store_true", help="no progress bar")
    st.set_defaults(func=cmd.cmd_study)

    dm = sub.add_parser("demo", help="what `make demo` runs: geometric on true depth, and the learned "
                        "reconstructor on true and on learned depth, each with and without GAR; pooled report + plots",
                        formatter_class=HelpFormatter)
    dm.add_argument("--episodes", type=positive_int, default=2, help="scenes per pipeline")
    dm.add_argument("--step-deg", type=positive_float, default=5.0, help="angle step of each axis sweep (deg)")
    dm.add_argument("--seed", type=seed_int, default=0, help="first scene seed")
    dm.add_argument("--out", default="runs/demo", help="output folder (a rerun resumes it)")
    dm.add_argument("--quiet", action="store_true", help="no progress bar")
    dm.set_defaults(func=cmd.cmd_demo)

    tr = sub.add_parser("train", help="train rotenv's learned depth network or reconstructor on its own views "
                        "(CPU, seeded); writes weights, a model card and loss curves", formatter_class=HelpFormatter)
    tr.add_argument("model", choices=sorted(cmd.TRAINERS), help="depth: monocular metric depth; recon: single-view "
                    "reconstructor (label, rotation, centre, extents per object)")
    tr.add_argument("--camera", default="upright", choices=["upright", "augmented"],
                    help="training views: upright (+-3 deg jitter) or augmented (the action box: roll +-30, "
                         "pitch/yaw +-20 deg)")
    tr.add_argument("--seed", type=seed_int, default=0, help="training seed (also picks the training scenes, all "
                    "with scene seeds >= 1,000,000)")
    tr.add_argument("--out", default=None, help="output folder (default runs/train/<model>_<camera>seed_int<seed>)")
    tr.add_argument("--data", default=None, help="dataset folder (default <out>/data; written if missing, resumable)")
    tr.add_argument("--tiny", action="store_true", help="a few batches on a few scenes (a smoke test)")
    tr.add_argument("--quiet", action="store_true", help="no progress bars")
    tr.set_defaults(func=cmd.cmd_train)

    c = sub.add_parser("check", help="physical checks: 'protocol' = homography views vs true re-renders",
                       formatter_class=HelpFormatter)
    c.add_argument("what", choices=["protocol"], help="protocol: homography views vs true re-renders")
    c.add_argument("--seeds", type=seed_list, default="0,1", help="comma-separated scene seeds")
    c.add_argument("--width", type=int, default=640, help="image width (px)")
    c.add_argument("--height", type=int, default=480, help="image height (px)")
    c.add_argument("--out", default=None, help="also write protocol_check.csv / .md here (default: print only)")
    c.set_defaults(func=cmd.cmd_check)

    ls = sub.add_parser("list", help="every depth source, reconstructor, pose stage, rotation protocol and gravity cue "
                        "(built in or from installed plugins), whether it can run here, and its options",
                        formatter_class=HelpFormatter)
    ls.add_argument("--family", default=None, choices=list(ENTRY_POINT_GROUPS), help="only this family")
    ls.add_argument("--json", action="store_true", help="machine-readable output")
    ls.set_defaults(func=cmd.cmd_list)

    from rotenv.cli.byo import add_parsers  # serve, export, score (bring your own model)

    add_parsers(sub)
    from rotenv.cli.benchmark import add_parser as add_benchmark_parser  # benchmark, benchmark compare

    add_benchmark_parser(sub)

    b = sub.add_parser("bench", help="step time vs raw render time, per-stage breakdown, homography mode, "
                       "2 workers vs serial; each target with met/MISSED",
                       formatter_class=HelpFormatter)
    b.add_argument("--steps", type=positive_int, default=20, help="env steps timed (per view set)")
    b.add_argument("--num-objects", type=positive_int, default=5, help="fixed object count")
    b.add_argument("--width", type=int, default=640, help="image width (px)")
    b.add_argument("--height", type=int, default=480, help="image height (px)")
    b.add_argument("--seed", type=seed_int, default=0, help="scene seed")
    b.add_argument("--sweep-episodes", type=positive_int, default=2, help="episodes of the sweep run serially and "
                   "with 2 workers (a default-size sweep)")
    b.add_argument("--no-sweep", action="store_true", help="skip the serial vs 2-worker sweep")
    b.add_argument("--busy-runs", type=positive_int, default=3, help="times the step is measured idle and then "
                   "beside as many busy processes as cores (started and stopped by the benchmark)")
    b.add_argument("--no-busy", action="store_true", help="skip the idle vs busy-machine measurement")
    b.add_argument("--learned", action="store_true", help="instead: inference time of the learned depth network "
                   "(ms/frame) and reconstructor (ms/object) against their targets")
    b.set_defaults(func=cmd.cmd_bench)
    return p


def given_dests(argv: list[str] | None) -> set[str]:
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

    roots = [str(Path(__file__).resolve().parents[1])]  # rotenv/
    spec = importlib.util.find_spec("rotenv.agents")  # its files are links into agents/: resolve one of them
    roots += [str(Path(spec.origin).resolve().parent)] if spec and spec.origin else []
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
    from rotenv.errors import NothingMeasuredError, RotenvInputError

    args = build_parser().parse_args(argv)
    args.argv = sys.argv[1:] if argv is None else list(argv)
    args.given = given_dests(args.argv)
    previous = warnings.formatwarning
    warnings.formatwarning = _one_line_warnings(args.command)
    try:
        return int(args.func(args) or 0)
    except (RotenvInputError, FileNotFoundError) as e:  # bad user input: one clear line, no traceback
        print(f"rotenv {args.command}: error: {e}", file=sys.stderr)
        return 2
    except NothingMeasuredError as e:  # a run (a study's sweep, say) whose results are all invalid: say why
        print(f"rotenv {args.command}: error: {e}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the output went into a pipe that closed early (e.g. `| head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    finally:
        warnings.formatwarning = previous


if __name__ == "__main__":
    sys.exit(main())
