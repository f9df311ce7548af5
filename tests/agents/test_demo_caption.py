"""The README's numbers about the demo are the demo's (issue 21, item 12): its caption is what
``rotenv.agents.study.demo_caption`` writes from the demo's ``table2_layout.csv`` (kept beside the figure as
``docs/img/icp_c_demo_table2.csv``; ``rotenv demo`` writes the caption as ``caption.md`` to refresh both)."""
from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from rotenv.agents.study import demo_caption

REPO = Path(__file__).resolve().parents[2]


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_the_readme_caption_states_the_demo_table():
    table = pd.read_csv(REPO / "docs" / "img" / "icp_c_demo_table2.csv")
    assert _flat(demo_caption(table)) in _flat((REPO / "README.md").read_text())
    # and the caption is the table's numbers, rounded as shown
    icp = dict(zip(table["pipeline"], table["rot_icp_c_deg"]))
    assert f"back to {icp['GTdep-learned-GAR']:.1f} deg" in demo_caption(table)
