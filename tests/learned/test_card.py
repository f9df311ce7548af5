"""rotenv.learned.card: the model card as JSON and Markdown."""
from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from rotenv.learned import card  # noqa: E402


def test_model_card_json_and_markdown(tmp_path):
    c = {"title": "t", "summary": "s", "data": {"camera": "upright", "scenes": 3},
         "validation": {"box": {"tilt_deg": 1.25, "n": 4}, "can": {"tilt_deg": 2.5, "n": 2}}}
    jp, mp = card.write_card(tmp_path, c)
    assert json.loads(jp.read_text()) == c
    md = mp.read_text()
    assert "| box | 1.25 | 4 |" in md and "| can | 2.5 | 2 |" in md and "- **camera**: upright" in md
    png = card.plot_losses({"train": [1.0, 0.5, 0.25], "val": [1.1, 0.6, 0.4]}, tmp_path / "loss.png", "t")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
