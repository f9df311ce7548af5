"""rotenv.viz.rerun_log, ``rotenv sweep --rerun`` and ``rotenv view``: the recording read back with rerun's own
Python API (its chunks, as Arrow record batches), and the extra staying optional.

Run here with rerun-sdk 0.33 (the test extra, pinned by projectaria-tools) and 0.41. The transform of a mesh entity is compared with the layout in ``info`` (not with the GLB it was read from), a
scalar with the value handed in (and, for a sweep, with the mean over the records' valid objects)."""
from __future__ import annotations

import subprocess
import sys
import warnings

import cv2
import numpy as np
import pytest

from helpers import one_error_line, run_main
from rotenv.errors import MissingDependencyError
from rotenv.viz import rerun_log
from rotenv.viz.rerun_log import RecordedView, write_recording

rr = pytest.importorskip("rerun", reason="the rerun tests need pip install 'rotenv[rerun]' (in the test extra)")


def read_chunks(path) -> list[tuple[str, dict]]:
    """(entity path, row dict) of every row of every chunk of an .rrd, with rerun's own reader."""
    try:
        from rerun.chunk import RrdReader  # rerun-sdk 0.41
    except ImportError:
        try:
            from rerun.experimental import RrdReader  # 0.33
        except ImportError:
            RrdReader = None
    if RrdReader is not None:
        chunks = list(RrdReader(str(path)).stream())
    else:  # before the chunk reader
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            chunks = list(rr.recording.load_recording(str(path)).chunks())
    return [(c.entity_path, row) for c in chunks for row in c.to_record_batch().to_pylist()]


def _column(rows, entity, suffix):
    """{view index: value} of the component column ending in ``suffix`` of ``entity``."""
    out = {}
    for e, row in rows:
        if e == entity:
            for k, val in row.items():
                if k.endswith(suffix) and val is not None:
                    out[row.get("view")] = val
    return out


def test_recording_holds_the_entities_a_transform_and_the_scalars(drifting_view, tmp_path):
    d = drifting_view
    wrist = tmp_path / "wrist.png"
    cv2.imwrite(str(wrist), d["overlay"][..., ::-1])
    views = [RecordedView(0, "reference", d["folder"] / "episode0000_view000.glb", None, {"icp_c_deg": 0.0}),
             RecordedView(1, "roll=+20", d["folder"] / "episode0000_view001.glb", wrist,
                          {"icp_c_deg": 7.25}, {"box_0": {"icp_c_deg": 7.5}})]
    path = write_recording(views, tmp_path / "r.rrd")
    rows = read_chunks(path)
    entities = {e for e, _ in rows}
    names = [str(n) for n in d["info"]["object_names"]]
    for lay in ("recon", "gar", "reference", "truth"):
        assert {f"/world/{lay}/{n}" for n in names} <= entities, lay
    assert {"/world/point_map", "/world/camera_frustum", "/world/gravity", "/wrist", "/metrics/icp_c_deg",
            "/metrics/icp_c_deg/box_0", "/view_label"} <= entities
    info = d["info"]
    for i, n in enumerate(names):  # view 1: this view's layout, as info has it
        mat = np.asarray(_column(rows, f"/world/recon/{n}", "Transform3D:mat3x3")[1]).reshape(-1, 9)[0]
        t = np.asarray(_column(rows, f"/world/recon/{n}", "Transform3D:translation")[1]).reshape(-1, 3)[0]
        # rerun stores 3x3 matrices column-major and in float32: measured error 3e-8
        M = mat.reshape(3, 3).T
        assert np.abs(M - info["layout_s"][i] * info["layout_R"][i]).max() < 2e-7, n
        assert np.abs(t - info["layout_t"][i]).max() < 2e-7, n
    scal = _column(rows, "/metrics/icp_c_deg", "Scalars:scalars")
    assert {k: float(np.ravel(v)[0]) for k, v in scal.items()} == {0: 0.0, 1: 7.25}
    img = _column(rows, "/wrist", "buffer")
    assert 1 in img and 0 not in img
    n_pts = len(np.asarray(_column(rows, "/world/point_map", "Points3D:positions")[1]).reshape(-1, 3))
    assert n_pts > 1000


def test_missing_rerun_is_a_clear_error_and_the_rest_works(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "rerun", None)  # `import rerun` now raises ImportError
    with pytest.raises(MissingDependencyError, match=r"pip install 'rotenv\[rerun\]'"):
        rerun_log.import_rerun()
    code, _, err = run_main(["sweep", "--out", str(tmp_path / "s"), "--rerun", str(tmp_path / "r.rrd"), "--quiet"],
                            capsys)
    assert code == 2 and "rerun-sdk" in one_error_line(err, "sweep")
    assert not (tmp_path / "s").exists()  # refused before anything ran or was written
    (tmp_path / "recording.rrd").write_bytes(b"")  # a recording to open: the missing viewer is the error
    code, _, err = run_main(["view", str(tmp_path)], capsys)
    assert code == 2 and "rerun-sdk" in one_error_line(err, "view")


def test_rotenv_imports_without_rerun():
    """In a fresh interpreter where ``import rerun`` fails: the env, the sweep, the CLI and the viz modules
    import, and only the recording asks for rerun."""
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'rerun' or name.startswith('rerun.') or name.startswith('rerun_'):\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import rotenv, rotenv.agents.sweep, rotenv.cli.main, rotenv.viz.glb, rotenv.viz.third_person\n"
        "import rotenv.viz.rerun_log, rotenv.viz.viewer, rotenv.agents.sweep_viz\n"
        "rotenv.cli.main.build_parser()\n"
        "from rotenv.errors import MissingDependencyError\n"
        "try:\n"
        "    rotenv.viz.rerun_log.write_recording([], 'x.rrd')\n"
        "except MissingDependencyError as e:\n"
        "    print('MISSING', e)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "MISSING" in res.stdout and "rotenv[rerun]" in res.stdout


def test_view_without_a_display_says_so(tmp_path, monkeypatch, capsys):
    from rotenv.viz import viewer

    rrd = tmp_path / "recording.rrd"
    write_recording([RecordedView(0, "empty", None, None, {"icp_c_deg": 1.0})], rrd)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    code, _, err = run_main(["view", str(tmp_path)], capsys)
    assert code == 2 and "no display here" in one_error_line(err, "view")
    calls = []
    proc = viewer.open_viewer(rrd, environ={"DISPLAY": ":0"}, popen=lambda argv: calls.append(argv) or
                              type("P", (), {"pid": 1})())
    assert calls == [[sys.executable, "-m", "rerun", str(rrd)]] and proc.pid == 1
    (tmp_path / "other.rrd").write_bytes(b"")
    (tmp_path / "recording.rrd").rename(tmp_path / "a.rrd")
    with pytest.raises(Exception, match="several"):
        viewer.find_recording(tmp_path)


@pytest.mark.slow
def test_sweep_writes_scenes_worst_views_and_a_recording_of_its_records(tmp_path, capsys):
    import pandas as pd

    out = tmp_path / "sw"
    code, printed, err = run_main(["sweep", "--axes", "roll", "--step-deg", "30", "--episodes", "1", "--width", "160",
                                   "--height", "120", "--num-objects", "2", "--reconstructor", "prior_bias",
                                   "--reconstructor-kwargs", '{"alpha": 0.5}', "--out", str(out), "--rerun",
                                   str(out / "recording.rrd"), "--quiet"], capsys)
    assert code == 0, err
    df = pd.read_parquet(out / "records.parquet")
    labels = list(dict.fromkeys(df["view"]))
    assert len(labels) == 3
    glbs = sorted((out / "scenes" / "tabletop" / "episode0000").glob("*.glb"))
    assert len(glbs) == 4  # the reference view and the three of the plan
    summary = (out / "summary.md").read_text()
    assert "## Worst views" in summary and len(list((out / "worst_views").glob("*.png"))) == 2  # the rotated ones
    rows = read_chunks(out / "recording.rrd")
    scal = _column(rows, "/metrics/icp_c_deg", "Scalars:scalars")
    for k, lab in enumerate(labels):
        v = df[(df["view"] == lab) & df["valid"]]
        assert abs(float(np.ravel(scal[k])[0]) - v["icp_c_deg"].mean()) < 1e-9, lab
    value = {k: float(np.ravel(v)[0]) for k, v in scal.items()}
    assert value[0] > 5.0 and value[1] < 0.5 and value[2] > 5.0  # roll -30 and +30 drift (alpha 0.5), roll 0 not


def test_rerun_needs_an_rrd_file_name(tmp_path, capsys):
    code, _, err = run_main(["sweep", "--out", str(tmp_path / "s"), "--rerun", str(tmp_path / "r.txt"), "--quiet"],
                            capsys)
    assert code == 2 and "expected a file name ending in .rrd" in one_error_line(err, "sweep")
    assert not (tmp_path / "s").exists()
