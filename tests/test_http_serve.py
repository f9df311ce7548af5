"""`rotenv serve` and the http clients over real HTTP on 127.0.0.1: a served oracle gives the in-process
records, every transport fault is survived with its reason, vector-env workers share one server, and a
resumed sweep re-runs the views that failed in transit."""
from __future__ import annotations

import io
import json
import socket
import threading
import time
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import gymnasium as gym
import numpy as np
import pytest
from helpers import SMALL, axis_action, make_env

import rotenv
from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.remote import wire
from rotenv.recon.base import ObjectRecon
from rotenv.recon.reference import Oracle
from rotenv.remote.server import ServeConfig, make_server, serve_in_thread

IDENTITY_COLS = ("reconstructor", "reconstructor_kwargs", "depth", "step_ms")


@pytest.fixture
def served():
    """serve(family, name | component) -> a running server; all are shut down after the test."""
    servers = []

    def start(family="reconstructor", name="oracle", component=None, port=0, **options):
        srv = make_server(ServeConfig(family, name, options, port=port), component=component)
        serve_in_thread(srv)
        servers.append(srv)
        return srv

    yield start
    for s in servers:
        s.shutdown()
        s.server_close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _same_info(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for k in a:
        if k == "timings_ms":
            continue
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x, y, err_msg=k)
        else:
            assert x.tolist() == y.tolist(), k


def _sweep_cfg(**env) -> SweepConfig:
    return SweepConfig(axes=("roll",), step_deg=15.0, seeds=(4,), env_kwargs={**SMALL, "num_objects": 4, **env})


def _metrics(df):
    return df.drop(columns=[c for c in IDENTITY_COLS if c in df]).reset_index(drop=True)


def test_served_oracle_sweep_equals_in_process(served, tmp_path):
    import pandas as pd

    srv = served()
    ref = run_sweep(_sweep_cfg(reconstructor="oracle"), tmp_path / "local", progress=False)
    rem = run_sweep(_sweep_cfg(reconstructor="http", reconstructor_kwargs={"url": srv.url}), tmp_path / "http",
                    progress=False)
    a, b = pd.read_parquet(ref["records_parquet"]), pd.read_parquet(rem["records_parquet"])
    assert len(a) == 5 * 4 and a["valid"].sum() >= 10  # 5 views x 4 objects, most of them valid
    pd.testing.assert_frame_equal(_metrics(a), _metrics(b), check_exact=True)
    assert (b["reconstructor"] == "http").all()
    assert srv.n_requests == 5 + 1  # one request per view (reference + 5 steps; the 0 deg view is a step)


def test_served_sensor_depth_draws_the_same_noise(served):
    srv = served("depth", "sensor")
    e1, e2 = make_env(depth="sensor", num_objects=4), make_env(depth="http", depth_kwargs={"url": srv.url}, num_objects=4)
    try:
        _, i1 = e1.reset(seed=2)
        _, i2 = e2.reset(seed=2)
        _same_info(i1, i2)
        for a in (axis_action("yaw", 8), axis_action("pitch", -6)):
            o1, r1, *_, i1 = e1.step(a)
            o2, r2, *_, i2 = e2.step(a)
            np.testing.assert_array_equal(o1["depth"], o2["depth"])  # the view's rng state travelled
            assert r1 == r2
            _same_info(i1, i2)
        assert e2.pipeline.depth_source.uses_privileged  # sensor reads the true depth: the server says so
    finally:
        e1.close(), e2.close()


class _Slow:
    name = "slow"

    def reconstruct(self, obs, i):
        time.sleep(1.5)
        raise AssertionError("the client should have given up")


class _NaN:
    name = "nan"

    def reconstruct(self, obs, i):
        import trimesh

        R = np.eye(3)
        R[0, 0] = np.nan
        return ObjectRecon(trimesh.creation.box(), R, np.zeros(3), 0.1)


def _raw_server(status: int, body: bytes, ctype: str = "application/zip", claim_length: int | None = None):
    """A server that says it is a rotenv reconstructor and then answers every POST with (status, body);
    ``claim_length``: the Content-Length it announces (more than it sends: the answer is cut off)."""
    info = json.dumps({"protocol": wire.PROTOCOL, "family": "reconstructor", "name": "raw",
                       "uses_privileged": False}).encode()

    class H(BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass

        def _send(self, code, b, ct, length=None):
            self.send_response(code)
            self.send_header("Content-Type", ct)
            self.send_header("Content-Length", str(len(b) if length is None else length))
            self.end_headers()
            self.wfile.write(b)

        def do_GET(self):
            self._send(200, info, "application/json")

        def do_POST(self):
            self.rfile.read(int(self.headers["Content-Length"]))
            self._send(status, body, ctype, claim_length)

    srv = ThreadingHTTPServer(("127.0.0.1", 0), H)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def _zip_with_meta(meta_text: str) -> bytes:
    b = io.BytesIO()
    with zipfile.ZipFile(b, "w") as z:
        z.writestr("meta.json", meta_text)
    return b.getvalue()


def _fault_cases(served):
    dead = f"http://127.0.0.1:{_free_port()}"
    slow = served(component=_Slow(), name="slow")
    nan = served(component=_NaN(), name="nan")
    e500 = _raw_server(500, b'{"error": "CUDA out of memory"}', "application/json")
    bad_json = _raw_server(200, _zip_with_meta("{not json"))
    not_zip = _raw_server(200, b"<html>proxy error</html>", "text/html")
    cut = _raw_server(200, b"PK\x03\x04 the first bytes only", claim_length=4096)  # server died mid-answer
    yield "server down", {"url": dead, "retries": 1, "retry_wait_s": 0.05}, ["TransportError:", "unreachable"]
    yield "timeout", {"url": slow.url, "timeout_s": 0.3, "retries": 0}, ["TransportError:", "timeout_s=0.3"]
    yield "HTTP 500", {"url": f"http://127.0.0.1:{e500.server_address[1]}", "retries": 1, "retry_wait_s": 0.05}, \
        ["TransportError:", "HTTP 500", "CUDA out of memory"]
    yield "malformed JSON", {"url": f"http://127.0.0.1:{bad_json.server_address[1]}"}, \
        ["TransportError:", "malformed response", "meta.json is not valid JSON"]
    yield "not an archive", {"url": f"http://127.0.0.1:{not_zip.server_address[1]}"}, \
        ["TransportError:", "malformed response", "proxy error"]
    yield "cut off mid-answer", {"url": f"http://127.0.0.1:{cut.server_address[1]}", "retries": 0}, \
        ["TransportError:", "IncompleteRead"]
    yield "NaN arrays", {"url": nan.url}, ["ReconstructionFailed:", "NaN"]
    for s in (e500, bad_json, not_zip, cut):
        s.shutdown()
        s.server_close()


def test_every_fault_is_survived_with_its_reason(served):
    for what, kwargs, expected in _fault_cases(served):
        env = make_env(reconstructor="http", reconstructor_kwargs=kwargs, num_objects=4)
        try:
            _, info = env.reset(seed=1)
            _, reward, *_, info = env.step(axis_action("roll", 10))  # the episode goes on
            assert reward == 0.0 and not info["valid"].any(), what
            checked = 0
            for i, err in enumerate(info["errors"]):  # every object, with the reason
                if err.startswith("not visible"):
                    continue
                checked += 1
                assert err.startswith("reconstruction failed: "), (what, err)
                for text in expected:
                    assert text in err, (what, text, err)
            assert checked >= 2, (what, info["errors"])
        finally:
            env.close()


class _AlignedDepth:
    """A depth source that says it aligns to the true depth (as hf / moge do for relative models)."""

    name = "aligned"
    uses_privileged = True
    aligned_to_truth = "scale_shift"

    def __call__(self, obs, rng, privileged=None):
        from dataclasses import replace

        from rotenv.observation import PointMap

        return replace(PointMap.from_depth(privileged.depth_gt_m, obs.K), aligned_to_truth=self.aligned_to_truth)


def test_a_served_aligned_depth_source_is_recorded_as_aligned(served):
    """The alignment to the true depth reads privileged truth, so the records must say so, served or not."""
    srv = served("depth", component=_AlignedDepth(), name="aligned")
    env = make_env(depth="http", depth_kwargs={"url": srv.url}, num_objects=3)
    try:
        _, info = env.reset(seed=0)
        assert info["depth_aligned_to_truth"] == "scale_shift"
        _, _, *_, info = env.step(axis_action("roll", 6))
        assert info["depth_aligned_to_truth"] == "scale_shift"
        assert env._last_pair["cur"].point_map.aligned_to_truth == "scale_shift"  # it travelled with the map
        from rotenv.io.records import rows_from_info

        rows = rows_from_info(info, {"scene": "s", "episode": 0, "axis": "roll", "view": "6"})
        assert rows and all(r["depth_aligned_to_truth"] == "scale_shift" for r in rows)
    finally:
        env.close()


def test_depth_server_down_marks_every_object(served):
    env = make_env(depth="http", depth_kwargs={"url": f"http://127.0.0.1:{_free_port()}", "retries": 0}, num_objects=4)
    try:
        _, info = env.reset(seed=1)
        errs = [e for e in info["errors"] if not e.startswith("not visible")]
        assert errs and all("depth source 'http' failed: TransportError:" in e for e in errs)
    finally:
        env.close()


def test_wrong_family_is_named(served):
    srv = served("depth", "gt")
    env = make_env(reconstructor="http", reconstructor_kwargs={"url": srv.url}, num_objects=4)
    try:
        _, info = env.reset(seed=1)
        assert any("serves a depth ('gt'), not a reconstructor" in e for e in info["errors"])
    finally:
        env.close()


def _make_http_env(url):
    import rotenv as _r  # noqa: F401 - registers the id in the worker

    return gym.make(rotenv.ENV_ID, reconstructor="http", reconstructor_kwargs={"url": url}, num_objects=4, **SMALL)


def test_two_vector_env_workers_share_one_server(served):
    import functools

    srv = served()
    venv = gym.vector.AsyncVectorEnv([functools.partial(_make_http_env, srv.url)] * 2, context="spawn")
    try:
        _, vinfo = venv.reset(seed=[5, 6])
        acts = np.stack([axis_action("roll", 12), axis_action("yaw", -9)]).astype(np.float32)
        _, vrew, *_, vinfo = venv.step(acts)
    finally:
        venv.close()
    assert len(srv.clients) == 2  # two processes talked to the one server
    for w, seed in enumerate((5, 6)):
        env = make_env(reconstructor="oracle", num_objects=4)
        try:
            env.reset(seed=seed)
            _, r, *_, info = env.step(acts[w])
        finally:
            env.close()
        assert vrew[w] == r
        np.testing.assert_array_equal(vinfo["icp_c_deg"][w], info["icp_c_deg"])
        assert list(vinfo["errors"][w]) == list(info["errors"])


def test_resume_retries_views_that_failed_in_transit(served, tmp_path):
    import pandas as pd

    port = _free_port()
    cfg = _sweep_cfg(reconstructor="http",
                     reconstructor_kwargs={"url": f"http://127.0.0.1:{port}", "retries": 0})
    out = tmp_path / "sweep"
    first = pd.read_parquet(run_sweep(cfg, out, progress=False)["records_parquet"])
    assert not first["valid"].any() and first["error"].str.contains("TransportError:").any()  # nothing lost
    journal = [json.loads(x) for x in (out / "records.journal").read_text().splitlines()]
    assert len(journal) == 5 and all(e.get("retry") for e in journal)
    srv = served(port=port)  # the server is back
    second = pd.read_parquet(run_sweep(cfg, out, progress=False)["records_parquet"])
    ref = pd.read_parquet(run_sweep(_sweep_cfg(reconstructor="oracle"), tmp_path / "local",
                                    progress=False)["records_parquet"])
    pd.testing.assert_frame_equal(_metrics(second), _metrics(ref), check_exact=True)
    assert srv.n_requests == 6
    third = run_sweep(cfg, out, progress=False)  # all done now: nothing runs again
    assert srv.n_requests == 6 and len(pd.read_parquet(third["records_parquet"])) == len(ref)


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
            _same_info(i1, i2)
        finally:
            e1.close(), e2.close()
        busy = int(url.rsplit(":", 1)[1])
        assert main(["serve", "reconstructor", "oracle", "--port", str(busy)]) == 2  # the port is taken
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_privileged_view_is_sent_only_to_a_server_that_declares_it():
    """A served geometric baseline (no truth) gets the observation only and gives the in-process records;
    a served oracle gets the truth as well."""
    from rotenv.registry import RECONSTRUCTORS
    from rotenv.remote.server import RotenvServer

    class Recording(RotenvServer):
        def reconstruct(self, req):
            self.seen = set(req.arrays) | {f"{m}.ply" for m in req.meshes} | set(req.meta)
            return super().reconstruct(req)

    for name, privileged in (("geometric", False), ("oracle", True)):
        srv = Recording(RECONSTRUCTORS.make(name), "reconstructor", name)
        serve_in_thread(srv)
        e1 = make_env(reconstructor=name, num_objects=4)
        e2 = make_env(reconstructor="http", reconstructor_kwargs={"url": srv.url}, num_objects=4)
        try:
            _, i1 = e1.reset(seed=8)
            _, i2 = e2.reset(seed=8)
            _same_info(i1, i2)
            *_, i1 = e1.step(axis_action("yaw", -12))
            *_, i2 = e2.step(axis_action("yaw", -12))
            _same_info(i1, i2)
        finally:
            e1.close(), e2.close()
            srv.shutdown(), srv.server_close()
        assert {"rgb", "instance", "K", "points_cam", "valid", "K_used", "indices"} <= srv.seen
        truth = {"privileged", "truth", "R_cur_ref", "t_cur_ref", "depth_gt_m", "truth0_R", "truth0.ply"}
        assert (truth <= srv.seen) if privileged else not (truth & srv.seen), (name, srv.seen)
