"""What a search costs (issue 21, item 10): ``rotenv search --budget B`` runs B search evaluations and B per
baseline, nothing more; the landscape slices (3 N^2 evaluations) are opt-in and counted apart."""
from __future__ import annotations

import json

import pandas as pd
import pytest

from helpers import run_main
from rotenv.agents.search import SearchConfig
from rotenv.cli.main import build_parser

TINY = ["--width", "160", "--height", "120", "--num-objects", "3", "--reconstructor", "prior_bias", "--no-gar"]


def test_the_landscape_is_opt_in():
    assert SearchConfig().landscape_grid == 0
    assert build_parser().parse_args(["search"]).landscape_grid == 0


@pytest.mark.slow
def test_a_search_costs_its_budget_and_its_baselines(tmp_path, capsys):
    out = tmp_path / "se"
    rc, text, _ = run_main(["search", "--budget", "4", "--out", str(out), "--quiet", *TINY], capsys)
    assert rc == 0
    w = json.loads((out / "worst.json").read_text())
    trace = pd.read_parquet(out / "trace.parquet")
    assert w["search_evaluations"] == 4 and w["landscape_evaluations"] == 0
    assert len(trace) == 4 + 4 and set(trace["method"]) <= {"warm_start", "cma", "random"}
    assert "landscape slices" not in text
