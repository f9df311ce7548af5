"""docs/env.md's "Keys observed" lists are what the env gives (issue 21, item 12): parsed from the page and
compared with a real step and reset, so a key added to ``info`` (as ``gravity_err_deg`` / ``gravity_error``
were) cannot go missing from the page."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from helpers import make_env

DOCS = Path(__file__).resolve().parents[2] / "docs" / "env.md"


def _bullet(start: str) -> str:
    text = DOCS.read_text()
    i = text.index("Keys observed by running the envs")
    section = text[i:text.index("\n## ", i)]
    m = re.search(r"^- " + re.escape(start) + r"(.*?)(?=^- |\Z)", section, re.S | re.M)
    assert m, start
    return m.group(1)


def _names(text: str, present: set[str]) -> set[str]:
    """The backticked keys; ``the six `mde_*``` stands for the keys of that prefix."""
    out = set()
    for name in re.findall(r"`([A-Za-z_0-9*]+)`", text):
        if name.endswith("*"):
            hits = {k for k in present if k.startswith(name[:-1])}
            assert hits, name
            out |= hits
        else:
            out.add(name)
    return out


def test_the_documented_keys_of_a_sensor_step_and_a_reset_are_the_envs():
    env = make_env(depth="sensor", num_objects=4)
    try:
        _, info0 = env.reset(seed=0)
        _, _, _, _, info = env.step(np.radians([10.0, 0.0, 0.0]))
    finally:
        env.close()
    step_doc = _bullet('`rotation_mode="camera"`, `depth="sensor"`').split("step:", 1)[1]
    assert _names(step_doc, set(info)) == set(info)
    reset_doc = _bullet("`reset` (any mode):").split("(frames:", 1)[0]
    assert _names(reset_doc, set(info0)) - {"reset"} == set(info0)
