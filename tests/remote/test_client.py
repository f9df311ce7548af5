"""rotenv.remote.client over real HTTP on 127.0.0.1: every transport fault is survived with its reason, and
a server of the wrong family is named."""
from __future__ import annotations

import io
import json
import threading
import time
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from helpers import axis_action, free_port, make_env
from rotenv.recon.base import ObjectRecon
from rotenv.remote import wire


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
    dead = f"http://127.0.0.1:{free_port()}"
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


@pytest.mark.slow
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


def test_wrong_family_is_named(served):
    srv = served("depth", "gt")
    env = make_env(reconstructor="http", reconstructor_kwargs={"url": srv.url}, num_objects=4)
    try:
        _, info = env.reset(seed=1)
        assert any("serves a depth ('gt'), not a reconstructor" in e for e in info["errors"])
    finally:
        env.close()
