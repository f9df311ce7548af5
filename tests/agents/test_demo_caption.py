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


def test_the_gar_stability_section_states_the_demo_table():
    """docs/metrics.md gives the demo's GAR figures after the solver change (``before -> now``): "now" is the
    demo table's."""
    table = pd.read_csv(REPO / "docs" / "img" / "icp_c_demo_table2.csv").set_index("pipeline")
    text = _flat((REPO / "docs" / "metrics.md").read_text())
    for name in ("GTdep-geometric-GAR", "GTdep-learned-GAR", "LEARNEDdep-learned-GAR"):
        m = re.search(rf"`{name}` [\d.]+ -> ([\d.]+)", text)
        assert m and float(m.group(1)) == round(table.loc[name, "rot_icp_c_deg"], 2), name
    m = re.search(r"`rot_err_deg` [\d.]+ -> (\d+\.\d+), [\d.]+ -> (\d+\.\d+), [\d.]+ -> (\d+\.\d+)", text)
    want = [round(table.loc[n, "rot_err_deg"], 2) for n in ("GTdep-geometric-GAR", "GTdep-learned-GAR",
                                                            "LEARNEDdep-learned-GAR")]
    assert m and [float(x) for x in m.groups()] == want
