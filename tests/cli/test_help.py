"""Words that cannot drift from the code (issue 21, item 9): help strings and the example config list every
registered component (they are built from the registry, or checked against it here); defaults print as a
user types them; messages read as English."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from rotenv.cli.main import build_parser
from rotenv.errors import UnknownNameError
from rotenv.registry import DEPTH_SOURCES, GRAVITY_CUES, POSE_STAGES, RECONSTRUCTORS

REPO = Path(__file__).resolve().parents[2]
FAMILIES = {"--reconstructor": RECONSTRUCTORS, "--depth": DEPTH_SOURCES, "--gravity": GRAVITY_CUES,
            "--pose-stage": POSE_STAGES}


def _sub(command: str):
    return build_parser()._subparsers._group_actions[0].choices[command]


def _help(command: str) -> str:
    return re.sub(r"\s+", " ", _sub(command).format_help())


@pytest.mark.parametrize("command", ["sweep", "search", "export"])
def test_help_lists_every_registered_component(command):
    actions = {o: a for a in _sub(command)._actions for o in a.option_strings}
    for flag, reg in FAMILIES.items():
        text = actions[flag].help
        for name in reg.names():
            assert re.search(rf"\b{re.escape(name)}\b", text), (command, flag, name, text)


@pytest.mark.parametrize("command", ["sweep", "export", "search", "report", "replay"])
def test_defaults_print_as_a_user_types_them(command):
    text = _help(command)
    assert not re.search(r"\(default: [(\[]", text), text  # no Python tuples or lists


def test_the_example_config_lists_every_registered_component():
    toml = (REPO / "docs" / "sweep_config_example.toml").read_text()
    for key, reg in (("reconstructor", RECONSTRUCTORS), ("depth", DEPTH_SOURCES), ("gravity", GRAVITY_CUES),
                     ("pose_stage", POSE_STAGES)):
        line = next(x for x in toml.splitlines() if re.match(rf"#? ?{key} = ", x))
        listed = set(re.findall(r"[a-z_0-9]+", line.split("#", 2)[-1]))
        assert set(reg.names()) <= listed, (key, sorted(set(reg.names()) - listed))


def test_messages_read_as_english(tmp_path):
    from rotenv.io.frames import FrameFolderError, read_frame_folder
    from rotenv.learned.weights import resolve

    with pytest.raises(UnknownNameError) as e:
        resolve("depth", "no_such_weights")
    assert "weightss" not in str(e.value) and "known shipped depth weights:" in str(e.value)
    assert "known reconstructors:" in str(UnknownNameError("reconstructor", "x", ["a"]))
    with pytest.raises(FrameFolderError) as e:
        read_frame_folder(tmp_path / "missing")
    assert "no such folder" in str(e.value) and "no folder frames.json" not in str(e.value)


def test_rotenv_list_shows_the_options_of_homography_with_defaults(capsys):
    from helpers import run_main

    rc, out, _ = run_main(["list"], capsys)
    assert rc == 0
    lines = out.splitlines()
    line = next(i for i, x in enumerate(lines) if x.strip().startswith("homography"))
    options = " ".join(lines[line + 1:line + 3])
    # the defaults the None values stand for, spelled out (and true: the paper's crop is f = 1300 px at 1408 px)
    assert "target_hfov_deg=56.87 (the paper's" in options and "source=(the paper's 98.1 deg" in options
    assert "=None" not in options
    import math

    from rotenv.protocols.crop import paper_target

    t = paper_target(640, 480)
    assert math.degrees(2 * math.atan(t.width / 2 / t.fx)) == pytest.approx(2 * math.degrees(math.atan(704 / 1300)))
    assert f"{2 * math.degrees(math.atan(704 / 1300)):.2f}" == "56.87"
