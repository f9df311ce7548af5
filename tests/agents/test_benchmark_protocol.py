"""The benchmark protocol rotenv-bench/1: its views, its fingerprint, its reserved seeds."""
import re
import subprocess
from pathlib import Path

import pytest

from rotenv.agents import benchmark_protocol as bp
from rotenv.agents.benchmark_protocol import RESERVED_SEEDS, BenchProtocol
from rotenv.errors import InvalidConfigError

ROOT = Path(__file__).resolve().parents[2]
#: files that may name seeds of the block: the protocol that defines it, the docs that document it, the
#: committed cards (they list their seeds) and this test
ALLOWED = ("agents/benchmark_protocol.py", "docs/benchmark.md", "benchmarks/cards/", "benchmarks/gar_points_",
           "tests/agents/test_benchmark_protocol.py")


def test_views_are_the_study_axes_and_the_corners():
    cfg = BenchProtocol.make(quick=True).sweep_config({"reconstructor": "oracle"})
    views = cfg.views()
    by_axis = {a: sorted(v.angle_deg for v in views if v.axis == a) for a in ("roll", "pitch", "yaw")}
    assert by_axis["roll"] == [float(a) for a in range(-30, 31, 5)]
    assert by_axis["pitch"] == by_axis["yaw"] == [float(a) for a in range(-20, 21, 5)]
    corners = {v.rpy_deg for v in views if v.axis == "grid"}
    assert corners == {(r, p, y) for r in (-30.0, 30.0) for p in (-20.0, 20.0) for y in (-20.0, 20.0)}
    assert len(views) == 13 + 9 + 9 + 8
    assert cfg.env_kwargs["width"] == 640 and cfg.env_kwargs["height"] == 480
    assert cfg.env_kwargs["rotation_mode"] == "camera" and cfg.env_kwargs["gar"] is True
    assert cfg.seed_list == tuple(RESERVED_SEEDS)[:20]
    assert BenchProtocol.make().sweep_config({}).seed_list == tuple(RESERVED_SEEDS)


def test_fingerprint_covers_seeds_settings_and_assets(monkeypatch, tmp_path):
    full, quick = BenchProtocol.make(), BenchProtocol.make(quick=True)
    assert full.fingerprint() != quick.fingerprint()
    assert full.fingerprint() == BenchProtocol.make().fingerprint()  # a function of the protocol only
    assert BenchProtocol(width=320, height=240).fingerprint() != full.fingerprint()
    assert BenchProtocol(render_profile="quality").fingerprint() != full.fingerprint()
    f = tmp_path / "scene.json"
    f.write_text('{"a": 1}')
    monkeypatch.setattr(bp, "asset_files", lambda: [("scenes/tabletop/scene.json", f)])
    before = full.fingerprint()
    f.write_text('{"a": 2}')  # one byte of one asset file
    assert full.fingerprint() != before


def test_asset_files_are_the_scene_and_robot_files():
    names = [n for n, _ in bp.asset_files()]
    assert "robots/panda/panda.xml" in names and "scenes/tabletop/objects.json" in names
    assert not any(n.endswith((".md", ".py")) or "trajectories" in n for n in names)


def test_bad_settings_are_refused():
    p = BenchProtocol.make(quick=True)
    with pytest.raises(InvalidConfigError, match="fixes width"):
        p.sweep_config({"width": 320})
    with pytest.raises(InvalidConfigError, match="with and without GAR"):
        p.sweep_config({"gar": False})
    with pytest.raises(InvalidConfigError, match="reserved block"):
        BenchProtocol(seeds=(0, 1))
    with pytest.raises(InvalidConfigError, match="variant"):
        BenchProtocol(variant="tiny")


def _tracked_text_files():
    out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "--cached", "--others", "--exclude-standard"],
                         capture_output=True, text=True, check=True).stdout.split()
    for rel in out:
        p = ROOT / rel
        if p.is_file() and p.suffix not in (".png", ".jpg", ".parquet", ".safetensors", ".stl", ".npz", ".ply"):
            try:
                yield rel, p.read_text()
            except UnicodeDecodeError:
                continue


def _reserved_hits(files) -> list[str]:
    lit = re.compile(r"(?<![\w.])\d[\d_]*(?![\w.])")
    hits = []
    for rel, text in files:
        if rel.startswith(ALLOWED):
            continue
        for m in lit.finditer(text):
            if int(m.group().replace("_", "")) in RESERVED_SEEDS:
                hits.append(f"{rel}: {m.group()}")
    return hits


def test_no_file_uses_a_reserved_seed():
    """No test, demo, doc, script, config or training code names a seed of the block (integer literals, with
    or without underscores); training scenes lie above it."""
    from rotenv.learned.data import MIN_TRAIN_SEED

    assert MIN_TRAIN_SEED > RESERVED_SEEDS.stop - 1
    files = list(_tracked_text_files())
    assert len(files) > 100 and any(rel == "docs/env.md" for rel, _ in files)  # the repository, not nothing
    assert not _reserved_hits(files)


def test_the_scan_finds_a_planted_seed():
    """The scan is not blind: literals inside the block are found, spelled either way; neighbours are not."""
    s = RESERVED_SEEDS.start
    files = [("scripts/x.py", f"seed = {s + 7:_}"), ("docs/y.md", f"seeds {s + 99}"),
             ("tests/z.py", f"{s - 1} {s + 100} {s}.5"), ("benchmarks/cards/a/card.json", f"{s}")]
    assert _reserved_hits(files) == [f"scripts/x.py: {s + 7:_}", f"docs/y.md: {s + 99}"]
