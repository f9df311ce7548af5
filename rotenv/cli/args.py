"""What the ``rotenv`` commands share: argument types (one-line errors), the help formatter, the pipeline flags
(built from the registry and the pipeline's defaults) and how a command prints what it wrote."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def json_dict(text: str) -> dict:
    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not valid JSON: {text!r} ({e.msg}); expected e.g. '{{\"alpha\": 0.5}}'") from e
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object like '{{\"alpha\": 0.5}}', got {text!r}")
    return v


def int_at_least(lo: int, what: str = "an integer"):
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


positive_int = int_at_least(1)


seed_int = int_at_least(0, "a seed (an integer)")


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 1], got {text!r}") from None
    if not (0.0 < v <= 1.0):
        raise argparse.ArgumentTypeError(f"expected a fraction in (0, 1], got {text!r}")
    return v


def grid_points(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or not (v == 0 or v >= 2):
        raise argparse.ArgumentTypeError(f"expected 0 (no landscape) or an integer >= 2 (points per axis), "
                                         f"got {text!r}")
    return v


def seed_list(text: str) -> tuple[int, ...]:
    """Comma-separated scene seeds (integers >= 0), e.g. ``0,1,5``."""
    items = [x.strip() for x in text.split(",")]
    bad = [repr(x) if x else "an empty entry" for x in items if not x.lstrip("+").isdigit()]
    if bad:
        raise argparse.ArgumentTypeError(f"expected comma-separated seeds (integers >= 0) like 0,1,5, got {text!r} "
                                         f"({', '.join(dict.fromkeys(bad))} is not one)")
    return tuple(int(x) for x in items)


def axes_list(text: str) -> tuple[str, ...]:
    from rotenv.camera import AXES

    axes = tuple(a.strip() for a in text.split(",") if a.strip())
    bad = [a for a in axes if a not in AXES]
    if bad or not axes:
        raise argparse.ArgumentTypeError(f"--axes {text!r}: each must be one of {','.join(AXES)}")
    return axes


class Parser(argparse.ArgumentParser):
    """argparse's parser, with an error as one line (``rotenv <command>: error: ...``, exit code 2) that
    points at ``--help`` instead of printing the whole usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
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


def _names(family: str) -> str:
    from rotenv.registry import FAMILIES

    return ", ".join(FAMILIES[family].names())


def add_pipeline_args(p: argparse.ArgumentParser, simulated: bool = True) -> None:
    """The pipeline and image flags of every command that runs an env; ``simulated`` adds the scene's."""
    from rotenv.envs.settings import EnvSettings
    from rotenv.pipeline.pipeline import PipelineConfig

    pc, es = PipelineConfig(), EnvSettings()
    g = p.add_argument_group("pipeline")
    if simulated:
        g.add_argument("--scene", default="tabletop", help="scene name in scenes/ or a path")
        g.add_argument("--num-objects", type=positive_int, default=None,
                       help="fixed object count (default: the scene's 4..6)")
    g.add_argument("--reconstructor", default=pc.reconstructor,
                   help=f"a registered reconstructor: {_names('reconstructor')} (rotenv list)")
    g.add_argument("--reconstructor-kwargs", type=json_dict, default={}, metavar="JSON",
                   help="options for the reconstructor, e.g. '{\"alpha\": 0.5}'")
    g.add_argument("--pose-stage", default=pc.pose_stage, help=f"two-stage pipeline: {_names('pose stage')} "
                   "(rotenv list) (default: none, one-stage)")
    g.add_argument("--pose-stage-kwargs", type=json_dict, default={}, metavar="JSON",
                   help="options for the pose stage")
    g.add_argument("--depth", default=pc.depth, help=f"point-map source: {_names('depth source')} (rotenv list)")
    g.add_argument("--depth-kwargs", type=json_dict, default={}, metavar="JSON",
                   help="options for the depth source")
    g.add_argument("--gar", action=argparse.BooleanOptionalAction, default=pc.gar,
                   help="run Gravity-Aware Refinement")
    g.add_argument("--gar-kwargs", type=json_dict, default={}, metavar="JSON", help="options for GAR")
    g.add_argument("--gravity", default=None, help=f"gravity cue for GAR: {_names('gravity cue')} (rotenv list); "
                   f"default {pc.gravity!r} in simulation, with --frames the best cue the folder carries (truth, "
                   "then measured, then plane; the records' gravity column says which)")
    g.add_argument("--gravity-kwargs", type=json_dict, default={}, metavar="JSON",
                   help="options for the gravity cue, e.g. '{\"distance_m\": 0.01}' for plane")
    g.add_argument("--rotation-kwargs", type=json_dict, default={}, metavar="JSON",
                   help="options for the rotation protocol, e.g. the target crop '{\"target_hfov_deg\": 40}'")
    g.add_argument("--width", type=int, default=es.width, help="image width (px)")
    g.add_argument("--height", type=int, default=es.height, help="image height (px)")
    if simulated:
        g.add_argument("--render-profile", default="fast", choices=["fast", "quality"], help="MuJoCo render settings")


def env_kwargs_from_args(a: argparse.Namespace) -> dict:
    """The env settings of the pipeline flags; options left at their defaults are left out (a sweep's
    ``config.json`` then holds what was chosen)."""
    kw = {"reconstructor": a.reconstructor, "reconstructor_kwargs": a.reconstructor_kwargs,
          "depth": a.depth, "depth_kwargs": a.depth_kwargs, "gar": a.gar, "gar_kwargs": a.gar_kwargs,
          "width": a.width, "height": a.height}
    if hasattr(a, "scene"):
        kw = {"scene": a.scene, **kw, "render_profile": a.render_profile}
    if a.pose_stage:
        kw["pose_stage"] = a.pose_stage
        kw["pose_stage_kwargs"] = a.pose_stage_kwargs
    if getattr(a, "num_objects", None) is not None:
        kw["num_objects"] = a.num_objects
    if a.gravity is not None and (a.gravity != "gt" or getattr(a, "frames", None)):  # frames: gt is no default
        kw["gravity"] = a.gravity
    for k in ("gravity_kwargs", "rotation_kwargs"):
        if getattr(a, k, None):
            kw[k] = dict(getattr(a, k))
    return kw


def print_outputs(header: str, paths: dict, text_file=None) -> None:
    """What a command wrote: a header, one line per file, then the Markdown summary if there is one."""
    print(f"\n{header}")
    for k, p in paths.items():
        print(f"  {k:20s} {p}")
    if text_file is not None and Path(text_file).exists():
        print()
        print(Path(text_file).read_text())
