"""``rotenv benchmark`` and ``rotenv benchmark compare`` on the command line: errors before any work, the
leaderboard files."""
import json

from helpers import benchmark_card, benchmark_records, one_error_line, run_main

from rotenv.agents.benchmark_protocol import BenchProtocol


def _write(tmp_path, name, card):
    d = tmp_path / name
    d.mkdir()
    (d / "card.json").write_text(json.dumps(card))
    return d


def test_settings_the_protocol_fixes_are_refused(tmp_path, capsys):
    rc, _, err = run_main(["benchmark", "--quick", "--width", "320", "--out", tmp_path / "b"], capsys)
    assert rc == 2 and "fixes width" in one_error_line(err, "benchmark")
    rc, _, err = run_main(["benchmark", "--quick", "--no-gar", "--out", tmp_path / "b"], capsys)
    assert rc == 2 and "with and without GAR" in one_error_line(err, "benchmark")
    rc, _, err = run_main(["benchmark", "--quick", "--reconstructor", "nope", "--out", tmp_path / "b"], capsys)
    assert rc == 2 and "unknown reconstructor 'nope'" in one_error_line(err, "benchmark")
    assert not (tmp_path / "b").exists()


def test_compare_writes_a_leaderboard_and_refuses_other_protocols(tmp_path, capsys):
    a = _write(tmp_path, "a", benchmark_card(benchmark_records(seed=0), "pipeline A"))
    b = _write(tmp_path, "b", benchmark_card(benchmark_records(seed=1, scale=2.0), "pipeline B"))
    rc, out, err = run_main(["benchmark", "compare", a, b / "card.json", "--out", tmp_path / "lb"], capsys)
    assert rc == 0, err
    assert "| pipeline A |" in out and "pipeline B - pipeline A, gar_icp_c_deg" in out
    assert (tmp_path / "lb" / "leaderboard.md").read_text().strip() in out
    assert (tmp_path / "lb" / "leaderboard.png").stat().st_size > 1000
    full = _write(tmp_path, "full", benchmark_card(benchmark_records(seed=2), "C", BenchProtocol.make()))
    rc, _, err = run_main(["benchmark", "compare", a, full], capsys)
    assert rc == 2 and "different protocols" in one_error_line(err, "benchmark")
    rc, _, err = run_main(["benchmark", "compare", a, tmp_path / "missing"], capsys)
    assert rc == 2 and "not found" in one_error_line(err, "benchmark")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "card.json").write_text(json.dumps({"schema": "rotenv-card/1", "label": "x"}))
    rc, _, err = run_main(["benchmark", "compare", a, tmp_path / "bad"], capsys)
    assert rc == 2 and "missing key 'protocol'" in one_error_line(err, "benchmark")
