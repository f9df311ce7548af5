"""docs/benchmark.md's leaderboard from the committed score cards (benchmarks/cards/*/card.json).

    python scripts/benchmark_leaderboard.py          # rewrite the table and docs/img/benchmark_leaderboard.png
    python scripts/benchmark_leaderboard.py --check  # exit 1 if the docs' table is not the cards' table

The table is what `rotenv benchmark compare benchmarks/cards/*` prints; it goes between the markers
``<!-- leaderboard:begin -->`` and ``<!-- leaderboard:end -->``. The cards' costs (their ``time`` blocks)
go between ``<!-- cost:begin -->`` and ``<!-- cost:end -->``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CARDS = ROOT / "benchmarks" / "cards"
DOC = ROOT / "docs" / "benchmark.md"
PNG = ROOT / "docs" / "img" / "benchmark_leaderboard.png"
BEGIN, END = "<!-- leaderboard:begin -->", "<!-- leaderboard:end -->"
COST_BEGIN, COST_END = "<!-- cost:begin -->", "<!-- cost:end -->"


def card_paths(cards_dir: Path = CARDS) -> list[Path]:
    """The committed cards, in a fixed order (by folder name)."""
    return sorted(cards_dir.glob("*/card.json"))


def table(cards_dir: Path = CARDS) -> str:
    from rotenv.agents.benchmark import read_card
    from rotenv.agents.benchmark_compare import leaderboard

    return leaderboard([read_card(p) for p in card_paths(cards_dir)])[0].strip()


def cost_table(cards_dir: Path = CARDS) -> str:
    """One row per committed card: what making it cost, from its ``time`` block."""
    from rotenv.agents.benchmark import read_card

    rows = ["| card | variant | views | workers | sweep wall-clock (s) | search (s) | median step (ms) | "
            "all views, one process (min) |", "|---|---|---|---|---|---|---|---|"]
    for p in card_paths(cards_dir):
        c = read_card(p)
        t = c["time"]
        variant = c["protocol"]["variant"]
        rows.append(f"| {p.parent.name} | {variant} | {t['views']} | {t['workers']} | {t['sweep_wall_s_this_run']:.0f} | "
                    f"{t['search_wall_s_this_run']:.0f} | {t['step_ms_median']:.0f} | {t['step_s_total'] / 60:.1f} |")
    return "\n".join(rows)


def _block(text: str, begin: str, end: str, doc: Path) -> str:
    if begin not in text or end not in text:
        raise SystemExit(f"{doc}: no {begin} ... {end} block")
    return text.split(begin, 1)[1].split(end, 1)[0].strip()


def _replace(text: str, begin: str, end: str, body: str) -> str:
    head, rest = text.split(begin, 1)
    return f"{head}{begin}\n{body}\n{end}{rest.split(end, 1)[1]}"


def docs_table(doc: Path = DOC) -> str:
    return _block(doc.read_text(), BEGIN, END, doc)


def docs_cost_table(doc: Path = DOC) -> str:
    return _block(doc.read_text(), COST_BEGIN, COST_END, doc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="only compare, write nothing")
    a = ap.parse_args(argv)
    want, cost = table(), cost_table()
    if a.check:
        ok = docs_table() == want and docs_cost_table() == cost
        print("docs/benchmark.md leaderboard and costs: " + ("up to date" if ok else "differ from the cards; rerun this script"))
        return 0 if ok else 1
    DOC.write_text(_replace(_replace(DOC.read_text(), BEGIN, END, want), COST_BEGIN, COST_END, cost))
    from rotenv.agents.benchmark import read_card
    from rotenv.agents.benchmark_compare import write_leaderboard_png

    write_leaderboard_png([read_card(p) for p in card_paths()], PNG)
    print(f"wrote the leaderboard of {len(card_paths())} cards into {DOC} and {PNG}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
