"""scripts/make_third_person_picture.py: the README's third-person picture is made by this script: two panels
(wrist overlay, third-person), and the drift it quotes is prior_bias's alpha * theta."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import cv2
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_script_writes_the_two_panel_picture_and_the_drift(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("make_third_person_picture",
                                                  REPO / "scripts" / "make_third_person_picture.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    stats = mod.main(["--out", str(tmp_path / "p.png"), "--width", "160", "--height", "120"])
    img = cv2.imread(str(tmp_path / "p.png"))
    assert img.shape == (120, 320, 3)
    assert stats["valid"] >= 3
    lo, hi = stats["rot_err_range_deg"]  # every object: alpha 0.5 x roll 30 deg, exactly (docs/env.md, prior_bias)
    assert abs(lo - 15.0) < 1e-6 and abs(hi - 15.0) < 1e-6
    assert "mean rotation error 15.0 deg" in capsys.readouterr().out
    assert (REPO / "docs" / "img" / "third_person_drift.png").exists()
