"""``rotenv benchmark`` (a score card of one pipeline on the protocol ``rotenv-bench/1``) and ``rotenv benchmark
compare`` (a leaderboard of cards); :mod:`rotenv.cli.main` adds them with :func:`add_parser`. The commands only
call :mod:`rotenv.agents.benchmark` and :mod:`rotenv.agents.benchmark_compare`."""
from __future__ import annotations

import argparse
from pathlib import Path


def cmd_benchmark(a: argparse.Namespace) -> int:
    if getattr(a, "bench_action", None) == "compare":
        return cmd_compare(a)
    from rotenv.agents.benchmark import BenchmarkRun, run_benchmark
    from rotenv.agents.benchmark_protocol import BenchProtocol
    from rotenv.cli.args import env_kwargs_from_args, print_outputs

    run = BenchmarkRun(BenchProtocol.make(quick=a.quick), env_kwargs_from_args(a), workers=a.workers, label=a.label)
    out = a.out or f"runs/benchmark/{'quick' if a.quick else 'full'}"
    paths = run_benchmark(run, out, progress=not a.quiet)
    print_outputs(f"rotenv benchmark wrote {out}/ ({run.protocol.name}, {run.protocol.fingerprint()[:19]}):", paths,
                  paths["card_md"])
    return 0


def cmd_compare(a: argparse.Namespace) -> int:
    from rotenv.agents.benchmark_compare import compare_cards
    from rotenv.cli.args import print_outputs

    res = compare_cards(a.cards, a.out)
    print(res["markdown"])
    if a.out:
        print_outputs(f"rotenv benchmark compare wrote {a.out}/:", res["paths"])
    return 0


def add_parser(sub) -> None:
    """Add ``benchmark`` (with its ``compare`` action) to the ``rotenv`` subparsers ``sub``."""
    from rotenv.cli.args import HelpFormatter, add_pipeline_args, positive_int

    b = sub.add_parser("benchmark", help="score card of one pipeline on the fixed protocol rotenv-bench/1 "
                       "(card.json, card.md, card.png; docs/benchmark.md); `rotenv benchmark compare CARD ...` "
                       "for a leaderboard", formatter_class=HelpFormatter,
                       description="Run the protocol rotenv-bench/1 (100 reserved scenes, or 20 with --quick; roll "
                       "+-30, pitch and yaw +-20 deg in 5 deg steps and the 8 corners; 640x480, camera mode) for "
                       "one pipeline and write its score card. Resumable: rerun with the same --out.")
    b.add_argument("--quick", action="store_true", help="the quick variant: the first 20 of the 100 scenes (its own "
                   "fingerprint; compares only with other quick cards)")
    b.add_argument("--out", default=None, help="output folder: card.json, card.md, card.png, sweep/, search/ "
                   "(default: runs/benchmark/full or runs/benchmark/quick)")
    b.add_argument("--workers", type=positive_int, default=1, help="parallel episode processes")
    b.add_argument("--label", default=None, help="the card's name in a leaderboard (default: its components, "
                   "e.g. 'gt depth geometric')")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    add_pipeline_args(b, simulated=False)
    b.set_defaults(func=cmd_benchmark)
    act = b.add_subparsers(dest="bench_action", required=False, metavar="compare")
    c = act.add_parser("compare", help="leaderboard of score cards; paired bootstrap over shared scenes for cards "
                       "on one protocol fingerprint", formatter_class=HelpFormatter)
    c.add_argument("cards", nargs="+", type=Path, help="card.json files or the folders holding them")
    c.add_argument("--out", default=None, help="also write leaderboard.md and leaderboard.png here (default: print "
                   "only)")
    c.set_defaults(func=cmd_compare)


__all__ = ["add_parser", "cmd_benchmark", "cmd_compare"]
