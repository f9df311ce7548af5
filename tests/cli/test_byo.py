"""rotenv.cli.byo: the ``serve``, ``export`` and ``score`` subcommands (parsers, and end to end: an exported
BOP scene scored, a server in its own process that the env talks to)."""
from __future__ import annotations

import argparse
import json

import pandas as pd
import pytest

from helpers import axis_action, make_env, same_info
from rotenv.cli import byo as cli_byo


def test_byo_subcommands_parse() -> None:
    p = argparse.ArgumentParser(prog="rotenv")
    sub = p.add_subparsers(dest="command", required=True)
    cli_byo.add_parsers(sub)
    a = p.parse_args(["serve", "reconstructor", "oracle", "--port", "0"])
    assert a.command == "serve" and callable(a.func)
    a = p.parse_args(["export", "out_dir", "--format", "bop"])
    assert a.command == "export" and callable(a.func)
    a = p.parse_args(["score", "results.csv", "--views", "views_dir"])
    assert a.command == "score" and callable(a.func)


@pytest.mark.slow
def test_cli_export_and_score(tmp_path, capsys):
    from rotenv.cli.main import main

    views = tmp_path / "views"
    flags = ["--axes", "pitch", "--step-deg", "20", "--seeds", "7", "--num-objects", "3", "--width", "320",
             "--height", "240", "--reconstructor", "oracle", "--quiet"]
    assert main(["export", str(views), "--format", "bop", *flags]) == 0
    gts = json.loads((views / "test" / "000000" / "scene_gt.json").read_text())
    assert sorted(gts, key=int) == ["0", "1", "2", "3"]  # reference + pitch -20, 0, +20
    res = tmp_path / "r.csv"
    res.write_text("scene_id,im_id,obj_id,score,R,t,time\n" + "".join(
        f"0,{im},{o['obj_id']},1,{' '.join(map(repr, o['cam_R_m2c']))},{' '.join(map(repr, o['cam_t_m2c']))},-1\n"
        for im, objs in gts.items() for o in objs))
    capsys.readouterr()
    assert main(["score", str(res), "--views", str(views), "--out", str(tmp_path / "s"), "--quiet"]) == 0
    df = pd.read_parquet(tmp_path / "s" / "records.parquet")
    assert len(df) == 9 and df.loc[df["valid"], "icp_c_deg"].abs().max() < 1e-6
    # BOP's own errors next to rotenv's: the true poses are correct under every threshold
    assert "AR 1.000  AR_VSD 1.000  AR_MSSD 1.000  AR_MSPD 1.000" in capsys.readouterr().out
    assert "| 1.000 | 1.000 | 1.000 | 1.000 | 1.000 |" in (tmp_path / "s" / "summary.md").read_text()
    assert (tmp_path / "s" / "bop_errors.csv").is_file()
    assert main(["score", str(res), "--views", str(views), "--out", str(tmp_path / "s_novsd"), "--quiet",
                 "--no-vsd"]) == 0
    b = json.loads((tmp_path / "s_novsd" / "score.json").read_text())["bop19"]
    assert b["ar"] is None and b["ar_vsd"] is None and b["ar_mssd"] == 1.0
    capsys.readouterr()
    # clear errors: a folder that is not empty, results that do not exist, views that are not an export
    assert main(["export", str(views), *flags]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert main(["score", str(tmp_path / "none.csv"), "--views", str(views)]) == 2
    assert "none.csv not found" in capsys.readouterr().err
    assert main(["score", str(res), "--views", str(tmp_path)]) == 2
    assert "rotenv_export.json: missing" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_serve_in_a_subprocess(tmp_path):
    """`rotenv serve` as a user starts it: its own process, a free port, printed; the env talks to it."""
    import os
    import subprocess
    import sys

    from rotenv.cli.main import main

    assert main(["serve", "reconstructor", "http"]) == 2  # serving the client itself is refused
    proc = subprocess.Popen([sys.executable, "-m", "rotenv.cli.main", "serve", "reconstructor", "oracle", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        line = proc.stdout.readline()
        assert "uses_privileged: True" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
        url = line.split(" at ", 1)[1].split(" ", 1)[0]
        e1, e2 = make_env(reconstructor="oracle", num_objects=4), make_env(reconstructor="http", num_objects=4,
                                                                            reconstructor_kwargs={"url": url})
        try:
            e1.reset(seed=9), e2.reset(seed=9)
            *_, i1 = e1.step(axis_action("pitch", 10))
            *_, i2 = e2.step(axis_action("pitch", 10))
            same_info(i1, i2)
        finally:
            e1.close(), e2.close()
        busy = int(url.rsplit(":", 1)[1])
        assert main(["serve", "reconstructor", "oracle", "--port", str(busy)]) == 2  # the port is taken
    finally:
        proc.terminate()
        proc.wait(timeout=10)
