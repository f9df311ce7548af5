"""In-process tests of ``rotenv study``, ``rotenv check protocol``, ``rotenv bench`` and ``rotenv train``
(``rotenv.cli.main.main``, the commands of rotenv.cli.commands).

Expected values are written out here (pipeline names, the protocol's angle grid) or recomputed from the
written files, not taken from the code under test. No wall-clock time is asserted."""
from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import math
import re

import numpy as np
import pandas as pd
import pytest

from rotenv.cli.main import main
from rotenv.io.records import load_records

#: slow: the study, bench and train commands end to end
pytestmark = pytest.mark.slow


# ------------------------------------------------------------------------------------------------- study
STUDY_ARGS = ["--episodes", "1", "--step-deg", "30", "--width", "160", "--height", "120", "--num-objects", "4"]
#: the study's pipelines (agents/study.py docstring): reconstructor x its depths x stage, each with and without GAR
STUDY_FOLDERS = ([f"{d}-{r}{s}" for d in ("gt", "sensor") for r in ("geometric", "prior_bias") for s in ("", "-icp")]
                 + [f"{d}-{r}{s}" for d in ("gt", "learned") for r in ("learned", "learned-augmented") for s in ("", "-icp")])
STUDY_LABELS = ({f"{D}dep-{r}{s}{g}" for D in ("GT", "SENSOR") for r in ("geometric", "prior_bias[alpha=0.5]")
                 for s in ("", "-ICP") for g in ("", "-GAR")}
                | {f"{D}dep-{r}{s}{g}" for D in ("GT", "LEARNED") for r in ("learned", "learned[weights=augmented]")
                   for s in ("", "-ICP") for g in ("", "-GAR")})
LAYOUT_COLS = ["rot_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift", "pen_rate_delta"]


def _stage(df: pd.DataFrame) -> pd.Series:
    """'' for one-stage rows (pose_stage missing: NaN / None), else the stage name."""
    return df["pose_stage"].fillna("").astype(str).replace({"None": "", "none": "", "nan": ""})


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["study", *STUDY_ARGS, "--out", str(out), "--quiet"])
    records = pd.concat([load_records(out / f) for f in STUDY_FOLDERS], ignore_index=True)
    return rc, out, buf.getvalue(), records


def test_study_exits_0_and_writes_every_file(study) -> None:
    rc, out, text, _ = study
    assert rc == 0
    for name in ("table1_mde.csv", "table2_layout.csv", "table3_propagation.csv", "pde_triple.csv", "findings.csv",
                 "training_comparison.csv", "report.md",
                 "fig5_mde_canonical.png", "fig6_icp_c.png"):
        p = out / name
        assert p.exists() and p.stat().st_size > 0, name
        assert str(p) in text, name  # the command lists what it wrote
    for folder in STUDY_FOLDERS:  # one sweep folder per pipeline, each with its own records and summary
        for name in ("records.parquet", "summary.md", "config.json"):
            assert (out / folder / name).exists(), (folder, name)
    # the printed summary is the report itself
    assert (out / "report.md").read_text().strip() in text


def test_study_records_cover_every_pipeline(study) -> None:
    _, _, _, df = study
    assert set(df["depth"]) == {"gt", "sensor", "learned"}
    assert set(df["reconstructor"]) == {"geometric", "prior_bias", "learned"}
    rot = df[df["angle_deg"] != 0]
    assert len(rot) and rot["valid"].any()
    # every (depth, reconstructor, stage) has rotated valid pairs; GAR and MDE metrics ran everywhere
    groups = rot.assign(stage=_stage(rot)).groupby(["depth", "reconstructor", "reconstructor_kwargs", "stage"])
    assert groups.ngroups == 16
    for key, g in groups:
        v = g[g["valid"]]
        assert len(v) > 0, key
        assert v[["icp_c_deg", "gar_icp_c_deg", "sc_niod"]].notna().all().all(), key


def test_study_layout_table_lists_every_pipeline_without_nan(study) -> None:
    _, out, _, df = study
    t2 = pd.read_csv(out / "table2_layout.csv")
    assert set(t2["pipeline"]) == STUDY_LABELS and len(t2) == len(STUDY_LABELS)
    assert set(t2.loc[t2["pipeline"].str.contains("-ICP"), "stage"]) == {"two-stage"}
    assert set(t2.loc[~t2["pipeline"].str.contains("-ICP"), "stage"]) == {"one-stage"}
    assert t2[LAYOUT_COLS].notna().all().all()
    assert (t2["valid_pairs"] > 0).all() and (t2["valid_pairs"] <= t2["all_pairs"]).all()
    # valid_pairs recomputed from the records: the rotated (object, view) pairs of that pipeline, all axes
    rot = df[df["angle_deg"] != 0]
    n_valid = rot.assign(stage=_stage(rot)).groupby(["depth", "reconstructor", "reconstructor_kwargs",
                                                     "stage"])["valid"].sum()
    assert len(n_valid) == 16
    assert sorted(t2["valid_pairs"].unique()) == sorted(set(int(x) for x in n_valid))
    text = (out / "report.md").read_text()
    for label in STUDY_LABELS:
        assert label in text, label


def test_study_mde_table_has_data_exactly_where_records_do(study) -> None:
    _, out, _, df = study
    t1 = pd.read_csv(out / "table1_mde.csv").set_index("depth")
    assert set(t1.index) == {"GTdep", "SENSORdep", "LEARNEDdep"}
    rot = df[(df["angle_deg"] != 0) & df["valid"]]
    for axis, a in (("roll", "r"), ("pitch", "p"), ("yaw", "y")):
        has = bool((rot["axis"] == axis).any())  # 30 deg steps: pitch and yaw (+-20) have no rotated view
        for col in (f"sc_niod_{a}", f"abs_rel_delta_{a}", f"normal_err_delta_deg_{a}"):
            assert t1[col].notna().all() == has and t1[col].isna().all() == (not has), (col, t1[col].tolist())
    assert (rot["axis"] == "roll").any()
    # ground-truth depth sits at its floor, the sensor model above it (at 160x120 the floor is ~0.01)
    assert abs(t1.loc["GTdep", "abs_rel_delta_r"]) < 1e-12
    assert abs(t1.loc["GTdep", "normal_err_delta_deg_r"]) < 1e-5
    assert 0 < t1.loc["GTdep", "sc_niod_r"] < t1.loc["SENSORdep", "sc_niod_r"]
    assert t1.loc["SENSORdep", "sc_niod_r"] == pytest.approx(
        rot.loc[(rot["depth"] == "sensor") & (rot["axis"] == "roll"), "sc_niod"].median())


def test_study_pde_and_propagation_tables(study) -> None:
    _, out, _, _ = study
    pde = pd.read_csv(out / "pde_triple.csv")
    assert len(pde) and pde[["mean_err_deg", "instability_deg", "inconsistency_deg"]].notna().all().all()
    assert set(pde["pipeline"]) <= STUDY_LABELS and set(pde["axis"]) == {"roll"}
    assert (pde[["mean_err_deg", "instability_deg", "inconsistency_deg"]] >= 0).all().all()
    t3 = pd.read_csv(out / "table3_propagation.csv")
    assert len(t3) and set(t3["pipeline"]) <= STUDY_LABELS
    assert t3["pearson_r"].dropna().between(-1 - 1e-9, 1 + 1e-9).all()


# ------------------------------------------------------------------------------------------------- check
#: the protocol's angle grid per axis (rotenv.protocols.check.DEFAULT_ANGLES_DEG)
PROTOCOL_ANGLES = {"roll": (-30, -15, 15, 30), "pitch": (-20, -10, 10, 20), "yaw": (-20, -10, 10, 20)}
PROTOCOL_COLS = ("seed", "axis", "angle_deg", "n_pixels", "valid_fraction", "seg_agreement",
                 "seg_agreement_objects", "n_object_pixels", "rgb_psnr_db", "depth_err_median_m", "depth_err_p95_m",
                 "depth_err_median_linear_m", "pass_seg", "pass_seg_objects", "pass_psnr", "pass_depth",
                 "pass_geometry", "passed")


def _sections(text: str) -> dict[str, list[str]]:
    """Markdown '## axis' section -> its table body rows (lines starting with '| <signed number> |')."""
    out: dict[str, list[str]] = {}
    cur = None
    for line in text.splitlines():
        if line.startswith("## "):
            cur = line[3:].strip()
            out[cur] = []
        elif cur is not None and re.match(r"^\|\s*[+-]\d", line):
            out[cur].append(line)
    return out


def test_check_protocol_default_resolution(tmp_path, capsys) -> None:
    """640x480 (the resolution the protocol's 1 mm bound is stated for), one seed: 12 views, ~2 s here."""
    from rotenv.protocols import check as pc

    rc = main(["check", "protocol", "--seeds", "0", "--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "Verdict: PASS" in text
    sec = _sections(text)
    for axis, angles in PROTOCOL_ANGLES.items():
        assert axis in sec, axis
        rows = sec[axis]
        assert [r.split("|")[1].strip() for r in rows] == [f"{a:+g}" for a in angles], rows
        assert all(r.split("|")[2].strip() == "0" for r in rows)  # seed column
        assert all(r.rstrip().endswith("yes |") for r in rows)
    df = pd.read_csv(tmp_path / "protocol_check.csv")
    assert set(PROTOCOL_COLS) <= set(df.columns), set(PROTOCOL_COLS) - set(df.columns)
    assert len(df) == 12 and (df["seed"] == 0).all()
    assert {(a, float(x)) for a, xs in PROTOCOL_ANGLES.items() for x in xs} == set(zip(df["axis"], df["angle_deg"]))
    # the verdict columns follow from the numbers and the module thresholds
    assert df["seg_agreement"].between(0, 1).all() and df["valid_fraction"].between(0, 1).all()
    assert (df["n_pixels"] > 0).all()
    np.testing.assert_array_equal(df["pass_seg"], df["seg_agreement"] >= pc.SEG_AGREEMENT_MIN)
    np.testing.assert_array_equal(df["pass_seg_objects"], df["seg_agreement_objects"] >= pc.SEG_OBJECT_AGREEMENT_MIN)
    assert (df["n_object_pixels"] > 0).all() and df["seg_agreement_objects"].between(0, 1).all()
    assert (df["seg_agreement_objects"] <= df["seg_agreement"]).all()  # background pixels only inflate it
    np.testing.assert_array_equal(df["pass_psnr"], df["rgb_psnr_db"] >= pc.RGB_PSNR_MIN_DB)
    np.testing.assert_array_equal(df["pass_depth"], df["depth_err_median_m"] < pc.DEPTH_MEDIAN_MAX_M)
    np.testing.assert_array_equal(df["pass_geometry"], df["depth_err_median_linear_m"] < pc.DEPTH_LINEAR_MEDIAN_MAX_M)
    pass_cols = [c for c in df.columns if c.startswith("pass_")]
    np.testing.assert_array_equal(df["passed"], df[pass_cols].all(axis=1))
    assert df["passed"].all()
    assert (df["depth_err_median_m"] <= df["depth_err_p95_m"]).all()
    assert (tmp_path / "protocol_check.md").read_text().strip() in text


def test_check_protocol_exit_code_1_when_a_view_fails(tmp_path, capsys, monkeypatch) -> None:
    """An unreachable PSNR threshold: every view fails, the verdict says so and the exit code is 1."""
    from rotenv.protocols import check as pc

    monkeypatch.setattr(pc, "RGB_PSNR_MIN_DB", 1e3)
    rc = main(["check", "protocol", "--seeds", "0", "--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert rc == 1
    assert "Verdict: FAIL" in text and "12 of 12" in text
    df = pd.read_csv(tmp_path / "protocol_check.csv")
    assert not df["passed"].any() and not df["pass_psnr"].any()


# ------------------------------------------------------------------------------------------------- bench
def _values(line: str, label: str) -> list[float]:
    """The numbers a bench line gives for ``label`` (one per column), or [] when the line only mentions it
    (e.g. a 'targets: ... <= 2.0' line). Format-tolerant: optional '(qualifier)' and 'ms' after the label,
    an optional trailing '(annotation)'."""
    rest = line.split(label, 1)[1]
    rest = re.sub(r"^\s*\([^)]*\)", "", rest)
    rest = rest.split("(")[0]
    vals = []
    for tok in rest.split():
        if tok == "ms":
            continue
        try:
            vals.append(float(tok))
        except ValueError:
            return []
    return vals


def test_bench_prints_finite_ratio_and_gar_lines(capsys) -> None:
    rc = main(["bench", "--steps", "2", "--width", "160", "--height", "120", "--sweep-episodes", "1",
               "--busy-runs", "2"])
    lines = capsys.readouterr().out.splitlines()
    assert rc == 0
    for label, lo in (("step / raw render", 0.0), ("GAR per object", -1e-12)):
        data = [(ln, _values(ln, label)) for ln in lines if label in ln]
        data = [(ln, v) for ln, v in data if v]
        assert data, (label, lines)
        for ln, vals in data:
            # ratios of two positive durations are > 0; GAR ms per object >= 0
            assert all(math.isfinite(v) and v > lo for v in vals), ln
    # every target is printed once with a finite measured value and a verdict that matches it
    from rotenv.agents.bench import BUSY_TARGETS, STEP_TARGETS, SWEEP_TARGET

    for label, _, op, goal in STEP_TARGETS + BUSY_TARGETS + (SWEEP_TARGET,):
        hits = [ln for ln in lines if ln.strip().startswith(label) and "goal" in ln]
        assert len(hits) == 1, (label, lines)
        value = float(hits[0].split(label, 1)[1].split()[0])
        assert math.isfinite(value) and value > 0, hits[0]
        met = value <= goal if op == "<=" else value >= goal
        assert hits[0].rstrip().endswith("met" if met else "MISSED"), hits[0]
    # the per-stage breakdown names every stage of the step; the 2-worker sweep equals the serial one
    for stage in ("render", "depth", "reconstruct", "pose_stage", "gar", "layout_metrics", "penetration"):
        assert any(ln.split() and ln.split()[0] == stage for ln in lines), (stage, lines)
    assert any("records equal: True" in ln for ln in lines), lines
    # the busy-machine measurement: one line per run, each with both ratios
    runs = [ln for ln in lines if ln.strip().startswith("run ") and "busy" in ln]
    assert len(runs) == 2 and all(ln.count("(x") == 2 for ln in runs), lines


def test_study_findings_table_has_a_verdict_wherever_its_pipelines_ran(study) -> None:
    """Every learned pipeline ran, so every layout comparison of the findings table has numbers and a verdict;
    finding 1 (distortion grows with the angle) needs two angle magnitudes, and 30 deg steps give one."""
    _, out, _, _ = study
    f = pd.read_csv(out / "findings.csv")
    assert len(f) == 11 and f["finding"].str[0].astype(int).tolist() == [1, 2, 2, 3, 3, 4, 4, 4, 4, 5, 5]
    assert f.loc[0, "reproduces"] == "no data" and "one angle magnitude" in f.loc[0, "rotenv"]
    rest = f.iloc[1:]
    assert not rest["reproduces"].str.contains("no data").any(), f.to_string()
    assert not rest["rotenv"].str.contains(r"n/a|nan").any(), f.to_string()
    # one scene: the change over scenes has no interval, so every verdict says why it is inconclusive
    assert (rest["reproduces"] == "inconclusive (1 scene; a verdict needs >= 10)").all(), f.to_string()
    t = pd.read_csv(out / "training_comparison.csv")
    assert set(t["weights"]) == {"upright", "augmented"} and set(t["depth"]) == {"gt", "learned"}
    assert t[["icp_c_deg", "gar_icp_c_deg", "tilt_err_deg_at_0"]].notna().all().all()
    text = (out / "report.md").read_text()
    assert "## Findings: the study's five" in text and "## Beyond the study" in text


#: ``rotenv train`` needs torch (the ``learned`` extra)
needs_torch = pytest.mark.skipif(importlib.util.find_spec("torch") is None, reason="torch is not installed")


@needs_torch
@pytest.mark.parametrize("model", ["depth", "recon"])
def test_train_tiny_writes_a_loadable_model_folder(model, tmp_path, capsys):
    from rotenv.learned.weights import load_weights

    out = tmp_path / model
    assert main(["train", model, "--tiny", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    for name in ("model.safetensors", "model_card.md", "model_card.json", "loss.png"):
        assert (out / name).is_file() and str(out / name) in text, name
    card = json.loads((out / "model_card.json").read_text())
    assert "validation" in json.dumps(card)
    state, arch, path = load_weights(model, str(out))  # a folder written by train is a valid weights= value
    assert path == out / "model.safetensors" and state and arch


@needs_torch
def test_train_refuses_an_unknown_model_and_camera(capsys):
    with pytest.raises(SystemExit):
        main(["train", "normals"])
    assert "invalid choice: 'normals'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "depth", "--camera", "sideways"])
    assert "invalid choice: 'sideways'" in capsys.readouterr().err


def test_tiny_sweep_writes_records_summary_and_plot(tmp_path):
    out = tmp_path / "run"
    args = ["sweep", "--axes", "roll,pitch", "--step-deg", "10", "--episodes", "1", "--width", "320",
            "--height", "240", "--num-objects", "4", "--out", str(out), "--quiet",
            "--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": 0.5}']
    assert main(args) == 0
    for f in ("records.parquet", "records.csv", "summary.md", "icp_c.png", "config.json"):
        assert (out / f).exists(), f
    df = pd.read_parquet(out / "records.parquet")
    need = ["episode", "seed", "axis", "angle_deg", "object", "valid", "icp_c_deg", "rot_err_deg", "trans_drift",
            "scale_drift", "gar_icp_c_deg", "gar_rot_err_deg", "gar_trans_drift", "gar_scale_drift",
            "pen_rate_delta", "reconstructor", "depth", "gar"]
    assert set(need) <= set(df.columns)
    assert sorted(df["angle_deg"].unique()) == [-30, -20, -10, 0, 10, 20, 30]
    assert len(df) == 4 * (7 + 5)
    v = df[df["valid"]]
    assert len(v) >= 0.5 * len(df)
    # prior_bias: rot_err = alpha |theta| on every valid object (measured <= 5.2e-14 deg; alpha 0.485: >= 0.15 deg)
    err = (v["rot_err_deg"] - 0.5 * v["angle_deg"].abs()).abs()
    assert err.max() < 1e-12, err.max()
    assert "GTdep-prior_bias" in (out / "summary.md").read_text()
    # rerunning the same sweep resumes: nothing is added
    assert main(args) == 0
    assert len(pd.read_csv(out / "records.csv")) == len(df)


def test_replay_search_and_report_from_the_cli(tmp_path, capsys):
    small = ["--width", "320", "--height", "240", "--num-objects", "4", "--quiet"]
    assert main(["replay", "--out", str(tmp_path / "rp"), "--every-n", "48", "--reconstructor", "oracle",
                 "--no-gar", *small]) == 0
    df = pd.read_parquet(tmp_path / "rp" / "records.parquet")
    assert {"frame", "time_s"} <= set(df.columns) and (tmp_path / "rp" / "drift.png").exists()
    assert main(["search", "--out", str(tmp_path / "se"), "--budget", "8", "--landscape-grid", "0",
                 "--reconstructor", "prior_bias", "--reconstructor-kwargs", '{"alpha": 0.5}', "--no-gar", *small]) == 0
    import json
    worst = json.loads((tmp_path / "se" / "worst.json").read_text())
    assert {"roll_deg", "pitch_deg", "yaw_deg", "value", "metric", "random_best_value"} <= set(worst)
    run = tmp_path / "sw"
    assert main(["sweep", "--axes", "roll", "--step-deg", "15", "--episodes", "1", "--out", str(run), *small]) == 0
    assert main(["report", str(run), str(tmp_path / "rp"), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "report.md").exists() and (tmp_path / "rep" / "table2_layout.csv").exists()
    assert "replay" in capsys.readouterr().out  # the replay folder is named as skipped, not crashed on


def test_sweep_config_file_with_flags_typed_over_it(tmp_path):
    """The config file is the base; only flags typed on the command line override it, even when they are
    typed at their default value (--gar, --workers 1, --episodes 1 below), and the rest of the file stays."""
    import json

    cfg = tmp_path / "sweep.toml"
    cfg.write_text('seeds = [3, 4]\naxes = ["roll"]\nstep_deg = 15.0\nworkers = 2\n'
                   '[env]\ngar = false\nwidth = 320\nheight = 240\nreconstructor = "oracle"\nnum_objects = 4\n')
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(cfg), "--gar", "--width", "160", "--height", "120", "--step-deg", "30",
                 "--workers", "1", "--episodes", "1", "--out", str(out), "--quiet", "--max-views", "1"]) == 0
    written = json.loads((out / "config.json").read_text())
    assert written["env"] == {"gar": True, "width": 160, "height": 120, "reconstructor": "oracle", "num_objects": 4}
    assert (written["axes"], written["step_deg"], written["workers"]) == (["roll"], 30.0, 1)
    assert (written["episodes"], written["seed"]) == (1, 0) and "seeds" not in written

    out2 = tmp_path / "out2"  # nothing typed: the file as it is
    assert main(["sweep", "--config", str(cfg), "--out", str(out2), "--quiet", "--max-views", "1"]) == 0
    written = json.loads((out2 / "config.json").read_text())
    assert written["env"] == {"gar": False, "width": 320, "height": 240, "reconstructor": "oracle", "num_objects": 4}
    assert (written["seeds"], written["step_deg"], written["workers"]) == ([3, 4], 15.0, 2)


def test_search_warm_start_flags_reach_the_config(tmp_path):
    """--warm-start and --no-warm-start-corners are SearchConfig's warm_start / warm_start_corners."""
    import json

    from rotenv.cli import main as cli
    from rotenv.agents.search import WARM_STARTS

    assert cli.WARM_STARTS == WARM_STARTS
    small = ["--width", "160", "--height", "120", "--num-objects", "4", "--quiet", "--budget", "10",
             "--landscape-grid", "0", "--reconstructor", "prior_bias", "--no-gar"]
    for flags, want in ((["--warm-start", "grid"], ("grid", True)), (["--no-warm-start-corners"], ("sobol", False)),
                        ([], ("sobol", True))):
        out = tmp_path / "-".join(flags or ["default"])
        assert main(["search", "--out", str(out), *small, *flags]) == 0
        cfg = json.loads((out / "worst.json").read_text())["config"]
        assert (cfg["warm_start"], cfg["warm_start_corners"]) == want, flags
    trace = pd.read_parquet(tmp_path / "--warm-start-grid" / "trace.parquet")
    assert set(trace.loc[trace["method"] == "warm_start", "source"]) == {"grid"}
    with pytest.raises(SystemExit):
        main(["search", "--warm-start", "lhs"])
