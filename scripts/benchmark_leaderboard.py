"""docs/benchmark.md's leaderboard from the committed score cards (benchmarks/cards/*/card.json).

    python scripts/benchmark_leaderboard.py          # rewrite the table and docs/img/benchmark_leaderboard.png
    python scripts/benchmark_leaderboard.py --check  # exit 1 if the docs' table is not the cards' table

The table is what `rotenv benchmark compare benchmarks/cards/*` prints; it goes between the markers
``<!-- leaderboard:begin -->`` and ``<!-- leaderboard:end -->``.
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


def card_paths(cards_dir: Path = CARDS) -> list[Path]:
    """The committed cards, in a fixed order (by folder name)."""
    return sorted(cards_dir.glob("*/card.json"))


def table(cards_dir: Path = CARDS) -> str:
    from rotenv.agents.benchmark import read_card
    from rotenv.agents.benchmark_compare import leaderboard

    return leaderboard([read_card(p) for p in card_paths(cards_dir)])[0].strip()


def docs_table(doc: Path = DOC) -> str:
    text = doc.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{doc}: no {BEGIN} ... {END} block")
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="only compare, write nothing")
    a = ap.parse_args(argv)
    want = table()
    if a.check:
        ok = docs_table() == want
        print("docs/benchmark.md leaderboard: " + ("up to date" if ok else "differs from the cards; rerun this script"))
        return 0 if ok else 1
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    DOC.write_text(f"{head}{BEGIN}\n{want}\n{END}{rest.split(END, 1)[1]}")
    from rotenv.agents.benchmark import read_card
    from rotenv.agents.benchmark_compare import write_leaderboard_png

    write_leaderboard_png([read_card(p) for p in card_paths()], PNG)
    print(f"wrote the leaderboard of {len(card_paths())} cards into {DOC} and {PNG}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
