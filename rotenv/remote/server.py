"""``rotenv serve``: one registered depth source or reconstructor behind an HTTP server on localhost
(protocol ``rotenv-http/1``, ``docs/http.md``).

Endpoints: ``GET /info`` (JSON: protocol, family, name, options, version, ``uses_privileged``), ``POST /reconstruct``
(reconstructors) and ``POST /depth`` (depth sources), each taking and returning a :mod:`rotenv.remote.wire`
archive. The component's own failures travel in the response (per object, or the view's ``meta.error``) with
status 200, as the pipeline reports them in process; a request the server cannot read gets 400, a bug in
the server 500. Calls into the component are serialised by a lock (GPU models are rarely thread-safe);
requests from several clients (vector-env workers) are accepted concurrently and queue there.
"""
from __future__ import annotations

import json
import threading
import traceback
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.remote import wire
from rotenv.observation import uses_privileged
from rotenv.recon.base import BatchedReconstructor
from rotenv.remote import codec

#: ``rotenv serve`` families -> the endpoint their clients POST to
FAMILIES = {"reconstructor": "/reconstruct", "depth": "/depth"}


@dataclass(frozen=True)
class ServeConfig:
    """What ``rotenv serve`` exposes and where. ``family``: ``"reconstructor"`` or ``"depth"``; ``name``: a
    registered component; ``options``: its keyword options; ``port`` 0 picks a free one."""

    family: str
    name: str
    options: dict = field(default_factory=dict)
    host: str = "127.0.0.1"
    port: int = 8765

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise UnknownNameError("serve family", self.family, list(FAMILIES))
        if self.name == "http":
            raise InvalidConfigError("serving the http client itself would only forward to another server; "
                                     "serve the component that computes")
        if not (isinstance(self.port, int) and 0 <= self.port < 65536):
            raise InvalidConfigError(f"port must be an integer in [0, 65535] (0: a free port), got {self.port!r}")


def build_component(family: str, name: str, options: dict | None = None):
    from rotenv.registry import DEPTH_SOURCES, RECONSTRUCTORS

    reg = RECONSTRUCTORS if family == "reconstructor" else DEPTH_SOURCES
    return reg.make(name, **dict(options or {}))


class RotenvServer(ThreadingHTTPServer):
    """The HTTP server around one component (``server.url`` once bound; ``serve_forever`` to run)."""

    daemon_threads = True

    def __init__(self, component, family: str, name: str, options: dict | None = None,
                 host: str = "127.0.0.1", port: int = 0) -> None:
        if family not in FAMILIES:
            raise UnknownNameError("serve family", family, list(FAMILIES))
        self.component, self.family, self.name = component, family, name
        self.options = dict(options or {})
        self.lock = threading.Lock()
        self.meshes = codec.MeshCache()
        self.clients: set[str] = set()  # X-Rotenv-Client ids seen (which processes used this server)
        self.n_requests = 0
        super().__init__((host, port), _Handler)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}"

    def info(self) -> dict:
        import rotenv

        version = getattr(self.component, "version", None) or f"rotenv {rotenv.__version__}"
        return {"protocol": wire.PROTOCOL, "family": self.family, "name": self.name, "options": self.options,
                "version": str(version),
                "uses_privileged": uses_privileged(self.component),
                "batched": isinstance(self.component, BatchedReconstructor),
                "aligned_to_truth": str(getattr(self.component, "aligned_to_truth", "") or "")}

    # -- the two calls
    def reconstruct(self, req: wire.Message) -> wire.Message:
        obs = codec.get_observation(req)
        priv = codec.get_privileged(req, self.meshes)
        idx = req.meta.get("indices")
        if not isinstance(idx, list) or not all(isinstance(i, int) and 0 <= i < obs.n_objects for i in idx):
            raise wire.WireFormatError(f"meta.indices must list object indices in [0, {obs.n_objects}), got {idx!r}")
        c = self.component
        kw = {"privileged": priv} if uses_privileged(c) else {}
        if uses_privileged(c) and priv is None:
            raise wire.WireFormatError(f"{self.name!r} reads the privileged view (GET /info says "
                                       "uses_privileged), but the request has none")
        with self.lock:
            if isinstance(c, BatchedReconstructor):
                try:
                    out = dict(c.reconstruct_view(obs, list(idx), **kw) or {})
                except Exception as e:  # noqa: BLE001 - the whole view failed: every object carries the reason
                    out = {i: e for i in idx}
                res = {i: out.get(i, ValueError("reconstruct_view returned nothing for this object")) for i in idx}
            else:
                res = {}
                for i in idx:
                    try:
                        res[i] = c.reconstruct(obs, i, **kw)
                    except Exception as e:  # noqa: BLE001 - marks only this object
                        res[i] = e
        msg = wire.Message()
        codec.put_recons(msg, res)
        return msg

    def depth(self, req: wire.Message) -> wire.Message:
        obs = codec.get_observation(req)
        priv = codec.get_privileged(req, self.meshes)
        rng = codec.rng_from_state(req.meta.get("rng_state") or {})
        c = self.component
        msg = wire.Message()
        with self.lock:
            try:
                pm = c(obs, rng, privileged=priv) if uses_privileged(c) else c(obs, rng)
                codec.put_point_map(msg, pm)
            except Exception as e:  # noqa: BLE001 - the source's failure, reported as the pipeline would
                msg = wire.Message({"error": f"{type(e).__name__}: {e}"})
        return msg


class _Handler(BaseHTTPRequestHandler):
    server: RotenvServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):  # noqa: A002 - quiet by default; `rotenv serve -v` logs
        if getattr(self.server, "verbose", False):
            super().log_message(format, *args)

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _json(self, code: int, obj: dict) -> None:
        self._send(code, json.dumps(obj).encode(), "application/json")

    def do_GET(self) -> None:  # noqa: N802 - http.server's naming
        if self.path.rstrip("/") == "/info":
            self._json(200, self.server.info())
        else:
            self._json(404, {"error": f"no endpoint GET {self.path}; try GET /info"})

    def do_POST(self) -> None:  # noqa: N802
        srv = self.server
        endpoint = FAMILIES[srv.family]
        n = int(self.headers.get("Content-Length") or 0)
        body = self.rfile.read(n)
        if self.path.rstrip("/") != endpoint:
            self._json(404, {"error": f"this server serves a {srv.family} ({srv.name!r}): POST {endpoint}, "
                                      f"not {self.path}"})
            return
        client = self.headers.get("X-Rotenv-Client")
        if client:
            srv.clients.add(client)
        srv.n_requests += 1
        try:
            req = wire.decode(body)
        except wire.WireFormatError as e:
            self._json(400, {"error": f"malformed request: {e}"})
            return
        try:
            resp = srv.reconstruct(req) if srv.family == "reconstructor" else srv.depth(req)
            out = wire.encode(resp)
        except wire.WireFormatError as e:
            self._json(400, {"error": f"malformed request: {e}"})
            return
        except Exception as e:  # noqa: BLE001 - a server bug: 500 with the reason, the server keeps serving
            self._json(500, {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(limit=5)})
            return
        self._send(200, out, wire.CONTENT_TYPE)


def make_server(config: ServeConfig, component=None) -> RotenvServer:
    """A bound (not yet serving) server for ``config``; ``component`` replaces the registry lookup."""
    comp = build_component(config.family, config.name, config.options) if component is None else component
    return RotenvServer(comp, config.family, config.name, config.options, config.host, config.port)


def serve_in_thread(server: RotenvServer) -> threading.Thread:
    """Run ``server.serve_forever`` in a daemon thread (tests, notebooks); ``server.shutdown()`` stops it."""
    t = threading.Thread(target=server.serve_forever, name=f"rotenv-serve-{server.name}", daemon=True)
    t.start()
    return t


__all__ = ["FAMILIES", "RotenvServer", "ServeConfig", "build_component", "make_server", "serve_in_thread"]
