"""``rotenv serve``, ``rotenv export`` and ``rotenv score``: bringing a model of your own (over HTTP, or
offline through BOP files). Parsers and commands; :mod:`rotenv.cli.main` adds them with :func:`add_parsers`.
Each command only calls library functions (:mod:`rotenv.remote.server`, :mod:`rotenv.agents.bop_export`,
:mod:`rotenv.agents.bop_score`)."""
from __future__ import annotations

import argparse
import errno
import json
import sys
from pathlib import Path

from rotenv.camera import AXES

#: sweep flags of `rotenv export` that map onto top-level keys of a sweep config file
EXPORT_KEYS = ("axes", "step_deg", "episodes", "seed")


def cmd_serve(a: argparse.Namespace) -> int:
    from rotenv.errors import RotenvInputError
    from rotenv.remote.server import ServeConfig, make_server

    cfg = ServeConfig(a.family, a.name, a.options, host=a.host, port=a.port)
    try:
        server = make_server(cfg)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise RotenvInputError(f"port {a.port} on {a.host} is in use; pick another --port (0: a free one)") from None
        raise RotenvInputError(f"cannot listen on {a.host}:{a.port}: {e}") from None
    server.verbose = a.verbose
    info = server.info()
    print(f"rotenv serve: {a.family} {a.name!r} at {server.url} (uses_privileged: {info['uses_privileged']}); "
          f"clients: {a.family}='http', {a.family}_kwargs={{\"url\": \"{server.url}\"}}; Ctrl-C stops", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


def _export_config(a: argparse.Namespace):
    from rotenv.cli.commands import sweep_config_from_args

    return sweep_config_from_args(a, EXPORT_KEYS, a.given if a.config else set(),
                                  list(a.seeds) if a.seeds else None)


def cmd_export(a: argparse.Namespace) -> int:
    from rotenv.cli.args import print_outputs
    from rotenv.agents.bop_export import export_bop

    paths = export_bop(_export_config(a), a.dir, progress=not a.quiet)
    print_outputs(f"rotenv export wrote a BOP dataset to {a.dir}/ (docs/bop.md):", paths)
    return 0


def cmd_score(a: argparse.Namespace) -> int:
    from rotenv.cli.args import print_outputs
    from rotenv.agents.bop_score import score_results

    from rotenv.errors import NothingMeasuredError

    try:
        paths = score_results(a.results, a.views, a.out, progress=not a.quiet, vsd=not a.no_vsd)
    except NothingMeasuredError as e:  # records and score.json are written, but they hold no valid pair
        print_outputs(f"rotenv score wrote {a.out}/:", e.paths, e.paths["summary"])
        print(f"rotenv score: error: {e}", file=sys.stderr)
        return 1
    print_outputs(f"rotenv score wrote {a.out}/:", paths, paths["summary"])
    b = json.loads(Path(paths["score"]).read_text())["bop19"]
    fmt = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
    print(f"BOP 2019 ({b['n_targets']} targets): AR {fmt(b['ar'])}  AR_VSD {fmt(b['ar_vsd'])}  "
          f"AR_MSSD {fmt(b['ar_mssd'])}  AR_MSPD {fmt(b['ar_mspd'])}  ADD(-S) 0.1d {fmt(b['add_s_recall_0.1d'])}")
    return 0


def add_parsers(sub) -> None:
    """Add ``serve``, ``export`` and ``score`` to the ``rotenv`` subparsers ``sub``."""
    from rotenv.cli.args import (HelpFormatter, add_pipeline_args, axes_list, json_dict, positive_float, positive_int,
                            seed_int, seed_list)

    sv = sub.add_parser("serve", help="expose a registered reconstructor or depth source over HTTP (docs/http.md); "
                        "clients: reconstructor='http' / depth='http'", formatter_class=HelpFormatter)
    sv.add_argument("family", choices=["reconstructor", "depth"], help="what to serve")
    sv.add_argument("name", help="a registered component (rotenv list), e.g. oracle, geometric, learned, sensor")
    sv.add_argument("--options", type=json_dict, default={}, metavar="JSON", help="the component's options, "
                    "e.g. '{\"alpha\": 0.5}'")
    sv.add_argument("--host", default="127.0.0.1", help="address to listen on (localhost only by default)")
    sv.add_argument("--port", type=int, default=8765, help="port (0: a free one, printed)")
    sv.add_argument("-v", "--verbose", action="store_true", help="log every request")
    sv.set_defaults(func=cmd_serve)

    ex = sub.add_parser("export", help="a sweep's views (reference and rotated) as BOP scenes for any method, "
                        "no code needed (docs/bop.md)", formatter_class=HelpFormatter)
    ex.add_argument("dir", help="a new or empty output folder")
    ex.add_argument("--format", default="bop", choices=["bop"], help="file format")
    ex.add_argument("--config", default=None, metavar="FILE", help="sweep config (TOML/YAML/JSON) whose views "
                    "to export; flags typed on the command line override it")
    ex.add_argument("--axes", type=axes_list, default=",".join(AXES), help="comma-separated axes")
    ex.add_argument("--step-deg", type=positive_float, default=5.0, help="angle step")
    ex.add_argument("--episodes", type=positive_int, default=2, help="scenes (episodes), seeds seed..seed+episodes-1")
    ex.add_argument("--seed", type=seed_int, default=0, help="first scene seed")
    ex.add_argument("--seeds", type=seed_list, default=None, help="explicit comma-separated scene seeds")
    ex.add_argument("--quiet", action="store_true", help="no progress bar")
    add_pipeline_args(ex)
    ex.set_defaults(func=cmd_export)

    sc = sub.add_parser("score", help="score a method's BOP results CSV or rotenv reconstruction JSON on "
                        "exported views: the records, summary and plot of a sweep (docs/bop.md)",
                        formatter_class=HelpFormatter)
    sc.add_argument("results", help="BOP results .csv (scene_id,im_id,obj_id,score,R,t,time; t in mm) or rotenv "
                    "reconstruction-results .json")
    sc.add_argument("--views", required=True, metavar="DIR", help="the folder `rotenv export` wrote")
    sc.add_argument("--out", default="runs/score", help="output folder")
    sc.add_argument("--quiet", action="store_true", help="no progress bar")
    sc.add_argument("--no-vsd", action="store_true", help="skip BOP's VSD (its depth renders of each model at the "
                    "estimated and the true pose); AR_BOP19 then stays empty")
    sc.set_defaults(func=cmd_score)


__all__ = ["add_parsers", "cmd_export", "cmd_score", "cmd_serve"]
