"""rotenv.cli.main: bad input is one line ``rotenv <command>: error: ...`` with exit code 2, saying what was
given and what is expected, with nothing written or lost (an --out that is a file, settings of the wrong type,
a plugin whose dependency is missing, from a plain shell too); rotenv's warnings print as one line.

Expected values are written out here (the allowed types, the file names), not taken from the code under test."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from helpers import one_error_line, run_main
from rotenv.cli.main import main
from rotenv.registry import RECONSTRUCTORS


SMALL = ["--width", "160", "--height", "120", "--num-objects", "4", "--quiet"]


# ------------------------------------------------------------------------------------------- --out is a file
@pytest.mark.parametrize("command", [["sweep", "--axes", "roll", "--step-deg", "30", "--episodes", "1", *SMALL],
                                     ["replay", "--max-frames", "2", *SMALL],
                                     ["search", "--budget", "4", "--landscape-grid", "0", *SMALL],
                                     ["study", "--episodes", "1", *SMALL],
                                     ["check", "protocol", "--seeds", "0", "--width", "160", "--height", "120"]],
                         ids=["sweep", "replay", "search", "study", "check"])
@pytest.mark.parametrize("under", [False, True])
def test_out_pointing_at_a_file_is_one_line_and_runs_nothing(command, under, tmp_path, capsys, monkeypatch):
    """Refused before any env is built (so a long search cannot end in an error after its work is done),
    and the file is left as it was."""
    import gymnasium

    def no_env(*a, **k):
        raise AssertionError("an env was built before the output folder was checked")

    monkeypatch.setattr(gymnasium, "make", no_env)
    f = tmp_path / "taken.txt"
    f.write_text("keep me\n")
    out = f / "sub" if under else f
    rc, _, err = run_main([*command, "--out", str(out)], capsys)
    assert rc == 2
    line = one_error_line(err, command[0])
    assert str(out) in line and "a folder" in line
    assert ("which is a file" in line) if under else ("is an existing file" in line)
    assert f.read_text() == "keep me\n"


@pytest.mark.slow
def test_errors_are_one_line_from_a_plain_shell(tmp_path):
    """The console script in a subprocess: exit code 2, one line on stderr, no traceback."""
    f = tmp_path / "taken"
    f.write_text("x")
    exe = Path(sys.executable).parent / "rotenv"
    for args, fragment in ((["sweep", "--out", str(f)], "is an existing file"),
                           (["bench", "--steps", "0"], "--steps: expected an integer >= 1, got 0"),
                           (["check", "protocol", "--seeds", "x"], "--seeds: expected comma-separated seeds"),
                           (["report", str(tmp_path / "nothing_here")], "no such file or folder")):
        r = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"rotenv {args[0]}: error: ") and fragment in lines[0], \
            (args, r.stderr)


# ------------------------------------------------------------------------------------------- kwargs types
def test_reconstructor_kwargs_of_the_wrong_type_name_the_key_and_the_type(tmp_path, capsys):
    out = tmp_path / "run"
    rc, _, err = run_main(["sweep", "--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": "x"}',
                       "--axes", "roll", "--step-deg", "30", "--episodes", "1", "--out", str(out), *SMALL], capsys)
    assert rc == 2
    line = one_error_line(err, "sweep")
    assert "alpha: expected a number (float), got 'x' (str)" in line
    assert "allowed keys (PriorBias): alpha (float, default 0.5)" in line
    assert "ufunc" not in line and "isfinite" not in line  # numpy's words
    assert not out.exists()  # refused before anything was written


# ------------------------------------------------------------------------------------------- warnings
def test_rotenv_warnings_print_as_one_line():
    """A rotenv warning during a command is one line ``rotenv <command>: warning: ...`` (the skipped replay
    of a report here is on stdout, a warning's line on stderr)."""
    from rotenv.cli.main import _one_line_warnings

    fmt = _one_line_warnings("study")
    import rotenv.agents.study as study

    text = fmt("step_deg 25 is larger than the bound", UserWarning, study.__file__, 40)
    assert text == "rotenv study: warning: step_deg 25 is larger than the bound\n"
    assert fmt("rotenv check protocol: thresholds", UserWarning, study.__file__, 1) == \
        "rotenv study: warning: thresholds\n"
    other = fmt("deprecated", DeprecationWarning, study.__file__, 1)
    assert "DeprecationWarning" in other  # other categories keep Python's own format


def test_a_plugin_with_a_missing_dependency_is_one_line_in_the_cli(registered, capsys):
    from rotenv.cli.main import main

    registered(RECONSTRUCTORS, "needs_extra", "rotenv_no_such_pkg:Model", requires=("rotenv_no_such_pkg",),
               install="pip install rotenv-no-such-pkg")
    code = main(["sweep", "--reconstructor", "needs_extra", "--episodes", "1", "--axes", "roll", "--step-deg", "30",
                 "--width", "160", "--height", "120", "--quiet", "--out", str(pytest.importorskip("tempfile").mkdtemp())])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "needs rotenv_no_such_pkg" in err and "pip install rotenv-no-such-pkg" in err


def test_help_lists_commands(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("sweep", "report", "bench"):
        assert cmd in out


def test_sweep_help_shows_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = capsys.readouterr().out
    assert "--reconstructor-kwargs" in out and "--no-gar" in out and "5.0" in out


def test_sweep_bad_input_is_one_clear_line(tmp_path, capsys):
    assert main(["sweep", "--reconstructor", "nope", "--out", str(tmp_path / "x"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "unknown reconstructor 'nope'" in err and "oracle" in err
    with pytest.raises(SystemExit):
        main(["sweep", "--axes", "roll,spin"])
    with pytest.raises(SystemExit):
        main(["sweep", "--reconstructor-kwargs", "{alpha: 1}"])


@pytest.mark.parametrize("command", ["sweep", "replay", "search", "study", "demo", "train", "check", "bench", "report",
                                     "serve", "export", "score"])
def test_every_option_has_help_and_states_its_default_once(command, capsys):
    import re

    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = capsys.readouterr().out
    body = out.split("\n\n", 1)[1]  # after the usage block
    entries: list[list[str]] = []
    cur = None
    for line in body.splitlines():
        if re.match(r"  \S", line):  # an argument's first line
            cur = [line.strip()]
            entries.append(cur)
        elif line.startswith("   ") and cur is not None:  # its help, continued
            cur.append(line.strip())
        else:  # a section title or a blank line
            cur = None
    names = []
    for entry in entries:
        name = entry[0].split()[0].rstrip(",")
        if name == "-h":
            continue
        names.append(name)
        text = " ".join(entry)
        assert len(entry) > 1 or re.search(r"\S {2,}\S", entry[0]), f"{command} {name} has no help text"
        assert text.count("(default") <= 1, f"{command} {name}: {text}"
    assert len(names) >= 2, out
    if command == "replay":
        flat = " ".join(out.split())
        assert "--out OUT output folder" in flat and "--max-frames MAX_FRAMES replay at most" in flat
