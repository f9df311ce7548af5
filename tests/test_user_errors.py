"""Bad input from the command line: one line ``rotenv <command>: error: ...`` with exit code 2, saying what was
given and what is expected, and nothing written or lost; and what ``rotenv search`` tells its user (the worst
of every evaluation, the corners, the landscape's evaluations apart from the budget).

Expected values are written out here (the action box, the allowed types, the file names) or recomputed from
the written files, not taken from the code under test."""
from __future__ import annotations

import dataclasses
import itertools
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rotenv.cli.main import main
from rotenv.errors import InvalidConfigError
from rotenv.config import config_from_kwargs
from rotenv.io.trajectory import load_trajectory

SMALL = ["--width", "160", "--height", "120", "--num-objects", "4", "--quiet"]
PRIOR = ["--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": 0.5}', "--no-gar"]
SAMPLE_CSV = Path(__file__).resolve().parents[1] / "robots" / "panda" / "trajectories" / "wrist_rotation_sweep.csv"


def _run(argv, capsys) -> tuple[int, str, str]:
    """``main(argv)`` in this process: (exit code, stdout, stderr); argparse's exit is caught too."""
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def _one_error_line(err: str, command: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rotenv {command}: error: "), lines[0]
    assert "Traceback" not in err
    return lines[0]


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
    rc, _, err = _run([*command, "--out", str(out)], capsys)
    assert rc == 2
    line = _one_error_line(err, command[0])
    assert str(out) in line and "a folder" in line
    assert ("which is a file" in line) if under else ("is an existing file" in line)
    assert f.read_text() == "keep me\n"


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


# ------------------------------------------------------------------------------------------- numeric flags
BAD_FLAGS = [
    (["bench", "--steps", "0"], "--steps", "0"),
    (["bench", "--steps", "-3"], "--steps", "-3"),
    (["bench", "--num-objects", "0"], "--num-objects", "0"),
    (["bench", "--seed", "-1"], "--seed", "-1"),
    (["sweep", "--episodes", "0"], "--episodes", "0"),
    (["sweep", "--step-deg", "0"], "--step-deg", "0"),
    (["sweep", "--step-deg", "-5"], "--step-deg", "-5"),
    (["sweep", "--step-deg", "nan"], "--step-deg", "nan"),
    (["sweep", "--step-deg", "five"], "--step-deg", "five"),
    (["sweep", "--workers", "0"], "--workers", "0"),
    (["sweep", "--max-views", "0"], "--max-views", "0"),
    (["sweep", "--seed", "-1"], "--seed", "-1"),
    (["sweep", "--seeds", "1,x"], "--seeds", "1,x"),
    (["sweep", "--seeds", "0,-2"], "--seeds", "0,-2"),
    (["sweep", "--seeds", ","], "--seeds", ","),
    (["sweep", "--num-objects", "0"], "--num-objects", "0"),
    (["check", "protocol", "--seeds", "x"], "--seeds", "x"),
    (["search", "--budget", "0"], "--budget", "0"),
    (["search", "--budget", "1"], "--budget", "1"),
    (["search", "--landscape-grid", "1"], "--landscape-grid", "1"),
    (["search", "--warm-start-fraction", "0"], "--warm-start-fraction", "0"),
    (["search", "--warm-start-fraction", "1.5"], "--warm-start-fraction", "1.5"),
    (["search", "--min-valid", "0"], "--min-valid", "0"),
    (["search", "--episode-seed", "-1"], "--episode-seed", "-1"),
    (["replay", "--every-n", "0"], "--every-n", "0"),
    (["replay", "--max-frames", "0"], "--max-frames", "0"),
    (["study", "--episodes", "0"], "--episodes", "0"),
    (["study", "--step-deg", "0"], "--step-deg", "0"),
]


@pytest.mark.parametrize("argv, flag, given", BAD_FLAGS, ids=[" ".join(a) for a, _, _ in BAD_FLAGS])
def test_nonsense_numbers_are_refused_by_the_parser(argv, flag, given, capsys):
    """Refused while parsing (nothing runs): the flag, the value given and what is expected, on one line."""
    rc, out, err = _run(argv, capsys)
    assert rc == 2 and not out
    line = _one_error_line(err, argv[0])
    assert f"argument {flag}: expected " in line and given in line, line


def test_good_numbers_still_parse():
    from rotenv.cli.main import build_parser

    a = build_parser().parse_args(["sweep", "--seeds", "0, 3,12", "--step-deg", "2.5", "--max-views", "1"])
    assert a.seeds == (0, 3, 12) and a.step_deg == 2.5 and a.max_views == 1
    a = build_parser().parse_args(["search", "--landscape-grid", "0", "--warm-start-fraction", "1", "--budget", "2"])
    assert (a.landscape_grid, a.warm_start_fraction, a.budget) == (0, 1.0, 2)
    assert build_parser().parse_args(["check", "protocol"]).seeds == (0, 1)


def test_negative_seeds_are_refused_by_the_library_too():
    from rotenv.agents.search import SearchConfig
    from rotenv.agents.sweep import SweepConfig

    with pytest.raises(InvalidConfigError, match="seed must be >= 0"):
        SweepConfig(seed=-1)
    with pytest.raises(InvalidConfigError, match=r"seeds \[0, -2\].*>= 0"):
        SweepConfig(seeds=(0, -2))
    for k in ("seed", "episode_seed"):
        with pytest.raises(InvalidConfigError, match=f"{k} must be an integer >= 0"):
            SearchConfig(**{k: -1})


def test_bench_steps_checked_by_the_library():
    from rotenv.agents.bench import run_step_benchmark

    with pytest.raises(InvalidConfigError, match=r"steps must be an integer >= 1.*got 0"):
        run_step_benchmark(steps=0)


# ------------------------------------------------------------------------------------------- kwargs types
def test_reconstructor_kwargs_of_the_wrong_type_name_the_key_and_the_type(tmp_path, capsys):
    out = tmp_path / "run"
    rc, _, err = _run(["sweep", "--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": "x"}',
                       "--axes", "roll", "--step-deg", "30", "--episodes", "1", "--out", str(out), *SMALL], capsys)
    assert rc == 2
    line = _one_error_line(err, "sweep")
    assert "alpha: expected a number (float), got 'x' (str)" in line
    assert "allowed keys (PriorBias): alpha (float, default 0.5)" in line
    assert "ufunc" not in line and "isfinite" not in line  # numpy's words
    assert not out.exists()  # refused before anything was written


@dataclasses.dataclass(frozen=True)
class _Cfg:
    """String annotations (this module has ``from __future__ import annotations``), as the configs have."""

    rate: float = 0.5
    count: int = 3
    flag: bool = True
    label: str = "a"
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    passes: tuple[int, ...] = (4,)
    names: tuple[str, ...] = ("x", "y")
    limit: int | None = None
    pair: tuple = (1.0, 2.0)
    name: str = "cfg"


GOOD = [dict(rate=1), dict(rate=0.25), dict(rate=np.float32(0.5)), dict(count=7), dict(count=np.int64(2)),
        dict(flag=False), dict(label="b"), dict(up=[0, 1, 0]), dict(up=(0.0, 0.5, 0.5)), dict(passes=[]),
        dict(passes=[1, 2, 3]), dict(names="x"), dict(names=["a"]), dict(limit=None), dict(limit=5),
        dict(pair=[3.0, 4.0])]
BAD = [(dict(rate="x"), "rate: expected a number (float), got 'x' (str)"),
       (dict(rate=True), "rate: expected a number (float), got True (bool)"),
       (dict(rate=None), "rate: expected a number (float), got None"),
       (dict(count=2.0), "count: expected an integer (int), got 2.0 (float)"),
       (dict(count="3"), "count: expected an integer (int), got '3' (str)"),
       (dict(count=True), "count: expected an integer (int), got True (bool)"),
       (dict(flag=1), "flag: expected true or false (bool), got 1 (int)"),
       (dict(flag="yes"), "flag: expected true or false (bool), got 'yes' (str)"),
       (dict(label=3), "label: expected a string (str), got 3 (int)"),
       (dict(up=[0, 1]), "up: expected a list of 3 numbers (float), got [0, 1] (list)"),
       (dict(up=[0, 1, 0, 0]), "up: expected a list of 3 numbers (float)"),
       (dict(up="up"), "up: expected a list of 3 numbers (float), got 'up' (str)"),
       (dict(up=[0, "a", 1]), "up: expected a list of 3 numbers (float)"),
       (dict(passes=[1, 2.5]), "passes: expected a list of integers (int)"),
       (dict(passes=4), "passes: expected a list of integers (int), got 4 (int)"),
       (dict(names=[1]), "names: expected a list of strings (str)"),
       (dict(limit=2.5), "limit: expected an integer (int) or None, got 2.5 (float)"),
       (dict(pair=[1.0]), "pair: expected a list of 2 numbers (float), got [1.0] (list)"),
       (dict(pair=[1.0, "b"]), "pair: expected a list of 2 numbers (float)")]


@pytest.mark.parametrize("kw", GOOD, ids=[str(k) for k in GOOD])
def test_config_from_kwargs_accepts_values_of_the_annotated_type(kw):
    cfg = config_from_kwargs(_Cfg, kw, "cfg_kwargs", exclude=("name",))
    for k, v in kw.items():
        assert getattr(cfg, k) is v or getattr(cfg, k) == v


@pytest.mark.parametrize("kw, message", BAD, ids=[str(k) for k, _ in BAD])
def test_config_from_kwargs_names_the_key_the_type_and_the_allowed_keys(kw, message):
    with pytest.raises(InvalidConfigError) as e:
        config_from_kwargs(_Cfg, kw, "cfg_kwargs", exclude=("name",))
    text = str(e.value)
    assert text.startswith("cfg_kwargs: ") and message in text, text
    # the allowed keys, each with its type and default; the excluded field is not one
    for key in ("rate (float, default 0.5)", "count (int, default 3)", "limit (int | None, default None)",
                "up (tuple[float, float, float], default (0.0, 0.0, 1.0))"):
        assert key in text, (key, text)
    assert "name (" not in text


def test_config_from_kwargs_still_leaves_ranges_to_the_dataclass():
    """A value of the right type but out of range: the dataclass's own message, as before."""
    from rotenv.recon.reference import PriorBias

    with pytest.raises(InvalidConfigError, match=r"alpha must be in \[0, 1\], got 1.5"):
        config_from_kwargs(PriorBias, {"alpha": 1.5}, "reconstructor_kwargs", exclude=("name",))
    with pytest.raises(InvalidConfigError, match=r"expected an object of settings.*got \[1\] \(list\)"):
        config_from_kwargs(PriorBias, [1], "reconstructor_kwargs", exclude=("name",))


def test_every_shipped_config_accepts_its_own_defaults():
    """The type check must not refuse a config's own default values (e.g. a tuple of strings, int | None)."""
    from rotenv.depth.sensor import SensorNoiseConfig
    from rotenv.pipeline.gar import GARConfig
    from rotenv.recon.geometric import Geometric
    from rotenv.pose.icp import IcpPoseConfig
    from rotenv.recon.reference import PriorBias
    from rotenv.protocols.arm import RobotMotionConfig

    for cls in (SensorNoiseConfig, GARConfig, Geometric, IcpPoseConfig, PriorBias, RobotMotionConfig):
        defaults = {f.name: f.default for f in dataclasses.fields(cls)
                    if f.default is not dataclasses.MISSING and f.name != "name"}
        assert config_from_kwargs(cls, defaults, "kwargs", exclude=("name",)) == cls(**defaults), cls


# ------------------------------------------------------------------------------------------- replay inputs
def test_replay_of_a_folder_says_it_is_a_folder_and_lists_trajectories(tmp_path, capsys):
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "run1.csv").write_text(SAMPLE_CSV.read_text())
    (tmp_path / "logs" / "notes.md").write_text("x")
    rc, _, err = _run(["replay", str(tmp_path / "logs"), "--out", str(tmp_path / "o"), *SMALL], capsys)
    assert rc == 2
    line = _one_error_line(err, "replay")
    assert "is a folder; expected a trajectory file" in line and "run1.csv" in line and "notes.md" not in line
    assert "unknown trajectory format" not in line
    (tmp_path / "empty").mkdir()
    rc, _, err = _run(["replay", str(tmp_path / "empty"), *SMALL], capsys)
    assert rc == 2 and "it holds no such file" in _one_error_line(err, "replay")
    assert not (tmp_path / "o").exists()


def _sample_rows() -> tuple[list[str], list[list[str]]]:
    lines = [ln for ln in SAMPLE_CSV.read_text().splitlines() if ln and not ln.startswith("#")]
    header = lines[0].split(",")
    assert header == ["time_s"] + [f"panda_joint{i}" for i in range(1, 8)]
    return header, [ln.split(",") for ln in lines[1:40]]


def test_one_based_q1_to_q7_columns_get_a_message_that_says_so(tmp_path, capsys):
    """No Franka export numbers q from 1 (libfranka: state.q[0..6], franka_ros: field.position0..6 /
    field.q0..6), so q1..q7 is refused, but the message says what is wrong with what was found, not that q7
    is missing; the rename it suggests then loads the same joints."""
    header, rows = _sample_rows()
    text = "time_s," + ",".join(f"q{i}" for i in range(1, 8)) + "\n" + "\n".join(",".join(r) for r in rows)
    p = tmp_path / "one_based.csv"
    p.write_text(text + "\n")
    rc, _, err = _run(["replay", str(p), "--out", str(tmp_path / "o"), *SMALL], capsys)
    assert rc == 2
    line = _one_error_line(err, "replay")
    for fragment in ("q1..q7", "numbered from 1", "q0..q6", "panda_joint1..panda_joint7",
                     "Columns found: time_s, q1, q2, q3, q4, q5, q6, q7"):
        assert fragment in line, (fragment, line)
    assert "missing q7" not in line and "6 of the 7" not in line
    renamed = tmp_path / "renamed.csv"
    renamed.write_text(text.replace(",".join(f"q{i}" for i in range(1, 8)),
                                    ",".join(f"panda_joint{i}" for i in range(1, 8)), 1) + "\n")
    q = np.array([[float(x) for x in r[1:]] for r in rows])
    np.testing.assert_allclose(load_trajectory(renamed).q, q)


def test_franka_state_field_q_columns_are_read(tmp_path):
    """franka_ros ``rostopic echo -p /franka_state_controller/franka_states``: %time (ns) and field.q0..6
    (with field.q_d0..6 beside them, the commanded joints, which must not be taken)."""
    _, rows = _sample_rows()
    q = np.array([[float(x) for x in r[1:]] for r in rows])
    t_ns = 1_700_000_000_000_000_000 + np.arange(len(rows)) * 33_000_000
    cols = ["%time", "field.header.seq"] + [f"field.q_d{i}" for i in range(7)] + [f"field.q{i}" for i in range(7)]
    lines = [",".join(cols)] + [",".join([str(t), str(k)] + ["0.0"] * 7 + [repr(float(x)) for x in q[k]])
                                for k, t in enumerate(t_ns)]
    p = tmp_path / "franka_states.csv"
    p.write_text("\n".join(lines) + "\n")
    traj = load_trajectory(p)
    np.testing.assert_allclose(traj.q, q)
    np.testing.assert_allclose(traj.time_s, np.arange(len(rows)) * 0.033, atol=1e-12)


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


# ------------------------------------------------------------------------------------------- rotenv search
ENV_KW = dict(reconstructor="prior_bias", reconstructor_kwargs={"alpha": 0.5}, gar=False, width=160, height=120,
              num_objects=4)
#: the action box of the env's default max_rotation_deg (roll 30, pitch 20, yaw 20 deg)
BOX_DEG = np.array([30.0, 20.0, 20.0])
CORNERS_DEG = {tuple(c) for c in itertools.product(*[(-b, b) for b in BOX_DEG])}


def _search(tmp_path, name: str, **kw):
    from rotenv.agents.search import SearchConfig, run_search

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = run_search(SearchConfig(env_kwargs=ENV_KW, **kw), out_dir=tmp_path / name, progress=False)
    return res, json.loads((tmp_path / name / "worst.json").read_text()), \
        pd.read_csv(tmp_path / name / "trace.csv"), [str(x.message) for x in w if issubclass(x.category, UserWarning)]


def _corner_rows(trace: pd.DataFrame) -> set:
    warm = trace[trace["method"] == "warm_start"]
    return {tuple(np.round(r, 4)) for r in warm[["roll_deg", "pitch_deg", "yaw_deg"]].to_numpy()} & CORNERS_DEG


def test_corners_kept_when_the_warm_start_fraction_gives_fewer_than_8(tmp_path):
    """Budget 20 x 0.35 = 7 warm-start points: the 8 corners are kept (the warm start is raised to 8), and
    worst.json says so; the search still spends exactly its budget."""
    res, w, trace, warned = _search(tmp_path, "b20", budget=20, landscape_grid=0)
    assert _corner_rows(trace) == CORNERS_DEG
    search = trace[trace["method"].isin(["warm_start", "cma"])]
    assert len(search) == 20 == w["search_evaluations"] == w["budget"]
    assert (trace["method"] == "warm_start").sum() == 8 == w["warm_start"]["points"] == w["warm_start"]["corners"]
    assert w["warm_start"]["points_requested"] == 7
    assert "raised to the 8 corners" in w["warm_start"]["note"]
    assert not warned  # kept: nothing to warn about


def test_corners_that_do_not_fit_are_a_warning_and_in_worst_json(tmp_path):
    res, w, trace, warned = _search(tmp_path, "b6", budget=6, landscape_grid=0, random_baseline=False)
    assert not _corner_rows(trace)
    assert len(warned) == 1 and "corners are not used" in warned[0] and "budget 6" in warned[0]
    assert w["warm_start"]["corners"] == 0 and "corners are not used" in w["warm_start"]["note"]
    res, w, trace, warned = _search(tmp_path, "b6_off", budget=6, landscape_grid=0, random_baseline=False,
                                    warm_start_corners=False)
    assert not warned and w["warm_start"]["note"] is None  # asked for no corners: nothing to say


def test_grid_warm_start_without_corners_says_so():
    """Budget 60 x 0.35 = 21 grid points: a 3x1x7 grid, which holds no corner (pitch is 0 throughout)."""
    from rotenv.agents.search import SearchConfig
    from rotenv.agents.search_points import grid_points

    lo, hi = -np.radians(BOX_DEG), np.radians(BOX_DEG)
    cfg = SearchConfig(budget=60, warm_start="grid")
    pts = {tuple(np.round(np.degrees(p), 4)) for p in grid_points(cfg.n_warm, lo, hi)}
    assert not pts & CORNERS_DEG
    assert "holds none of the 8 corners" in cfg.warm_start_note(lo, hi)
    cfg = SearchConfig(budget=60, warm_start="grid", warm_start_fraction=8 / 60)  # 2x2x2: the corners
    assert {tuple(np.round(np.degrees(p), 4)) for p in grid_points(cfg.n_warm, lo, hi)} == CORNERS_DEG
    assert cfg.warm_start_note(lo, hi) is None


def test_search_prints_the_worst_of_any_evaluation_and_counts_the_landscape_apart(tmp_path, capsys):
    """Budget 4 with 3x3 landscape slices: the landscape (27 evaluations, outside the budget) finds a worse
    rotation than the search. The printout gives the worst of every evaluation, and who found it, as the
    trace has it; the budget line counts the search's evaluations only."""
    out = tmp_path / "se"
    rc, text, _ = _run(["search", "--budget", "4", "--landscape-grid", "3", "--out", str(out), *PRIOR, *SMALL], capsys)
    assert rc == 0
    trace = pd.read_csv(out / "trace.csv")
    w = json.loads((out / "worst.json").read_text())
    top = trace.loc[trace["value"].idxmax()]
    search = trace[trace["method"].isin(["warm_start", "cma"])]
    assert top["value"] > search["value"].max() + 1e-6  # the case this test is about: search is not the worst
    m = re.search(r"worst of any evaluation: ([0-9.]+) at roll ([+-][0-9.]+), pitch ([+-][0-9.]+), "
                  r"yaw ([+-][0-9.]+) deg, found by (\w+)", text)
    assert m, text
    assert float(m.group(1)) == pytest.approx(top["value"], abs=5e-4)
    assert [float(m.group(k)) for k in (2, 3, 4)] == pytest.approx(
        [top["roll_deg"], top["pitch_deg"], top["yaw_deg"]], abs=5e-3)
    assert m.group(5) == top["method"] == w["worst_any_method"]["method"]
    # the search's own worst is printed too, as its own line
    ms = re.search(r"search \(warm start \+ CMA-ES, (\d+) evaluations = the budget\): ([0-9.]+)", text)
    assert ms and int(ms.group(1)) == 4 == len(search) and float(ms.group(2)) == pytest.approx(
        search["value"].max(), abs=5e-4)
    # landscape evaluations apart from the budget, in the printout and in worst.json
    n_land = int((trace["method"] == "landscape").sum())
    assert n_land == 27 == w["landscape_evaluations"]
    assert w["search_evaluations"] == 4 and w["baseline_evaluations"] == {"random": 4, "grid": 0}
    ml = re.search(r"landscape slices \((\d+) evaluations, not in the budget\) best: ([0-9.]+)", text)
    assert ml and int(ml.group(1)) == 27
    assert float(ml.group(2)) == pytest.approx(trace.loc[trace["method"] == "landscape", "value"].max(), abs=5e-4)
    distinct = trace[["roll_deg", "pitch_deg", "yaw_deg"]].round(9).drop_duplicates()
    assert w["env_steps"] == len(distinct)
