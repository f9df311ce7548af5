"""``run_benchmark`` end to end on a one-scene, small-image variant of the protocol: the files, the card's
schema and provenance, and a rerun that resumes instead of recomputing."""
import json
from dataclasses import replace

import pytest

from rotenv.agents.benchmark import BenchmarkRun, read_card, run_benchmark
from rotenv.agents.benchmark_protocol import BenchProtocol
from rotenv.errors import InvalidConfigError

pytestmark = pytest.mark.slow


def test_run_writes_a_valid_card_and_resumes(tmp_path, monkeypatch):
    p = replace(BenchProtocol.make(quick=True), width=160, height=120, seeds=BenchProtocol.make().seeds[:1])
    run = BenchmarkRun(p, {"reconstructor": "oracle"}, search_budget=4, label="oracle small")
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    paths = run_benchmark(run, tmp_path / "b", progress=False)
    card = read_card(paths["card_json"])
    assert card["label"] == "oracle small" and card["protocol"]["fingerprint"] == p.fingerprint()
    assert card["protocol"]["views_per_scene"] == 39 and card["per_scene"]["scenes"][0][2] == p.seeds[0]
    assert card["worst_case"]["budget"] == 4 and card["provenance"]["components"]["reconstructor"]["name"] == "oracle"
    assert card["provenance"]["rotenv_version"] and card["time"]["views"] == 39
    # a serial run without OMP_NUM_THREADS: the sweep's and the search's forward passes on this process's cores
    import os

    cores = len(os.sched_getaffinity(0))
    assert card["provenance"]["machine"]["forward_threads"] == {"sweep": cores, "search": cores}
    assert "## Headline" in paths["card_md"].read_text() and paths["card_png"].stat().st_size > 1000
    journal = (tmp_path / "b" / "sweep" / "records.journal").read_text()
    again = run_benchmark(run, tmp_path / "b", progress=False)  # everything done: nothing recomputed
    assert (tmp_path / "b" / "sweep" / "records.journal").read_text() == journal
    assert json.loads(again["card_json"].read_text())["per_scene"] == card["per_scene"]
    other = BenchmarkRun(replace(p, width=320, height=240), {"reconstructor": "oracle"}, search_budget=4)
    with pytest.raises(InvalidConfigError, match="another protocol"):
        run_benchmark(other, tmp_path / "b", progress=False)
