"""rotenv.cli.args: the parser's number types refuse nonsense with one line ``rotenv <command>: error: ...``
(exit code 2) naming the flag, the value given and what is expected, and accept good values."""
from __future__ import annotations

import pytest

from helpers import one_error_line, run_main


# ------------------------------------------------------------------------------------------- numeric flags
BAD_FLAGS = [
    (["bench", "--steps", "0"], "--steps", "0"),
    (["bench", "--steps", "-3"], "--steps", "-3"),
    (["bench", "--num-objects", "0"], "--num-objects", "0"),
    (["bench", "--seed", "-1"], "--seed", "-1"),
    (["bench", "--busy-runs", "0"], "--busy-runs", "0"),
    (["sweep", "--episodes", "0"], "--episodes", "0"),
    (["sweep", "--step-deg", "0"], "--step-deg", "0"),
    (["sweep", "--step-deg", "-5"], "--step-deg", "-5"),
    (["sweep", "--step-deg", "nan"], "--step-deg", "nan"),
    (["sweep", "--step-deg", "five"], "--step-deg", "five"),
    (["sweep", "--workers", "0"], "--workers", "0"),
    (["sweep", "--max-views", "0"], "--max-views", "0"),
    (["sweep", "--seed", "-1"], "--seed", "-1"),
    (["sweep", "--seeds", "1,x"], "--seeds", "1,x"),
    (["sweep", "--seeds", "0,-2"], "--seeds", "0,-2"),
    (["sweep", "--seeds", ","], "--seeds", ","),
    (["sweep", "--num-objects", "0"], "--num-objects", "0"),
    (["check", "protocol", "--seeds", "x"], "--seeds", "x"),
    (["search", "--budget", "0"], "--budget", "0"),
    (["search", "--budget", "1"], "--budget", "1"),
    (["search", "--landscape-grid", "1"], "--landscape-grid", "1"),
    (["search", "--warm-start-fraction", "0"], "--warm-start-fraction", "0"),
    (["search", "--warm-start-fraction", "1.5"], "--warm-start-fraction", "1.5"),
    (["search", "--min-valid", "0"], "--min-valid", "0"),
    (["search", "--episode-seed", "-1"], "--episode-seed", "-1"),
    (["replay", "--every-n", "0"], "--every-n", "0"),
    (["replay", "--max-frames", "0"], "--max-frames", "0"),
    (["study", "--episodes", "0"], "--episodes", "0"),
    (["study", "--step-deg", "0"], "--step-deg", "0"),
]


@pytest.mark.parametrize("argv, flag, given", BAD_FLAGS, ids=[" ".join(a) for a, _, _ in BAD_FLAGS])
def test_nonsense_numbers_are_refused_by_the_parser(argv, flag, given, capsys):
    """Refused while parsing (nothing runs): the flag, the value given and what is expected, on one line."""
    rc, out, err = run_main(argv, capsys)
    assert rc == 2 and not out
    line = one_error_line(err, argv[0])
    assert f"argument {flag}: expected " in line and given in line, line


def test_good_numbers_parse():
    from rotenv.cli.main import build_parser

    a = build_parser().parse_args(["sweep", "--seeds", "0, 3,12", "--step-deg", "2.5", "--max-views", "1"])
    assert a.seeds == (0, 3, 12) and a.step_deg == 2.5 and a.max_views == 1
    a = build_parser().parse_args(["search", "--landscape-grid", "0", "--warm-start-fraction", "1", "--budget", "2"])
    assert (a.landscape_grid, a.warm_start_fraction, a.budget) == (0, 1.0, 2)
    assert build_parser().parse_args(["check", "protocol"]).seeds == (0, 1)
