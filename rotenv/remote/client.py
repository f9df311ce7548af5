"""``reconstructor="http"`` and ``depth="http"``: clients of a ``rotenv serve`` server (``docs/http.md``).

Each view is one request (the reconstructor sends all of a view's objects at once, ``reconstruct_view``).
The privileged view is sent only when the server's ``GET /info`` declares ``uses_privileged`` (a served
``oracle``); the client's own ``uses_privileged`` mirrors the server's, so the pipeline hands it the truth
only then.

Faults never stop the episode: a server that is down, a timeout, an HTTP error or a response that is not a
valid ``rotenv-http/1`` archive raise :class:`TransportError` (after ``retries`` further attempts for the
first three), which the pipeline records per object in ``info["errors"]``, e.g.
``reconstruction failed: TransportError: ...``; a resumed sweep runs such views again. A response that
arrives but holds NaN marks the object invalid (:class:`~rotenv.recon.base.ReconstructionFailed`), as an
in-process model's NaN would.
"""
from __future__ import annotations

import http.client
import json
import os
import socket
import threading
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rotenv.errors import InvalidConfigError
from rotenv.io import wire
from rotenv.observation import Observation, PointMap, Privileged
from rotenv.recon.base import ObjectRecon, ReconstructionFailed
from rotenv.remote import codec

#: the text ``info["errors"]`` carries for a transport failure; a resumed sweep re-runs views showing it
TRANSPORT_ERROR_MARK = "TransportError:"


class TransportError(RuntimeError):
    """The server could not be reached or did not answer with a valid ``rotenv-http/1`` message."""


class RemoteError(RuntimeError):
    """The served component itself failed (its exception, as the server reports it)."""


def is_transport_error(text: str) -> bool:
    """Whether an ``info["errors"]`` entry (or a records ``error`` cell) is a transport failure."""
    return TRANSPORT_ERROR_MARK in str(text)


@dataclass(frozen=True)
class HttpClientConfig:
    """Where the server is and how patiently to talk to it.

    Attributes:
        url: the server's base URL, e.g. ``http://127.0.0.1:8765`` (what ``rotenv serve`` prints).
        timeout_s: seconds to wait for one answer (a GPU model's view can take a while).
        retries: further attempts after a refused connection, a timeout or an HTTP 5xx (0: none).
        retry_wait_s: seconds between attempts (doubled each time).
    """

    url: str = "http://127.0.0.1:8765"
    timeout_s: float = 120.0
    retries: int = 1
    retry_wait_s: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.url, str) or not self.url.startswith(("http://", "https://")):
            raise InvalidConfigError(f"url must be an http:// URL like 'http://127.0.0.1:8765', got {self.url!r}")
        object.__setattr__(self, "url", self.url.rstrip("/"))
        if not (isinstance(self.timeout_s, (int, float)) and self.timeout_s > 0):
            raise InvalidConfigError(f"timeout_s must be a number > 0, got {self.timeout_s!r}")
        if not (isinstance(self.retries, int) and not isinstance(self.retries, bool) and self.retries >= 0):
            raise InvalidConfigError(f"retries must be an integer >= 0, got {self.retries!r}")
        if not (isinstance(self.retry_wait_s, (int, float)) and self.retry_wait_s >= 0):
            raise InvalidConfigError(f"retry_wait_s must be a number >= 0, got {self.retry_wait_s!r}")


class _Client:
    family = ""  # the server's family this client talks to
    endpoint = ""

    def __init__(self, config: HttpClientConfig | None = None) -> None:
        self.config = HttpClientConfig() if config is None else config
        self._info: dict | None = None
        self._lock = threading.Lock()
        self._id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"
        self.meshes = codec.MeshCache()

    # -- transport
    def _request(self, path: str, body: bytes | None) -> tuple[bytes, str]:
        cfg = self.config
        url = cfg.url + path
        wait = cfg.retry_wait_s
        for attempt in range(cfg.retries + 1):
            last = attempt == cfg.retries
            req = urllib.request.Request(url, data=body, method="POST" if body is not None else "GET",
                                         headers={"Content-Type": wire.CONTENT_TYPE, "X-Rotenv-Client": self._id})
            try:
                with urllib.request.urlopen(req, timeout=cfg.timeout_s) as r:
                    return r.read(), r.headers.get("Content-Type", "")
            except urllib.error.HTTPError as e:
                detail = _error_text(e)
                if e.code < 500 or last:
                    raise TransportError(f"HTTP {e.code} from {url}: {detail}") from None
            except (TimeoutError, socket.timeout):
                if last:
                    raise TransportError(f"no answer from {url} within timeout_s={cfg.timeout_s:g} s "
                                         f"({attempt + 1} attempt(s))") from None
            except urllib.error.URLError as e:
                reason = e.reason
                if isinstance(reason, (TimeoutError, socket.timeout)):
                    if last:
                        raise TransportError(f"no answer from {url} within timeout_s={cfg.timeout_s:g} s "
                                             f"({attempt + 1} attempt(s))") from None
                elif last:
                    raise TransportError(f"server {cfg.url} unreachable ({reason}; {attempt + 1} attempt(s)); is "
                                         f"`rotenv serve` running there?") from None
            except (ConnectionError, OSError, http.client.HTTPException) as e:  # reset or cut mid-answer, bad status line
                if last:
                    raise TransportError(f"connection to {url} failed: {type(e).__name__}: {e}") from None
            time.sleep(wait)
            wait *= 2
        raise AssertionError("unreachable")

    def server_info(self) -> dict:
        """The server's ``GET /info`` (fetched once, then kept); :class:`TransportError` when it cannot be had
        or is not a ``rotenv-http/1`` server of this client's family."""
        with self._lock:
            if self._info is not None:
                return self._info
            body, _ = self._request("/info", None)
            try:
                info = json.loads(body)
            except ValueError:
                raise TransportError(f"malformed response: GET {self.config.url}/info is not JSON "
                                     f"({body[:80]!r})") from None
            if not isinstance(info, dict) or info.get("protocol") != wire.PROTOCOL:
                raise TransportError(f"{self.config.url} is not a {wire.PROTOCOL} server (GET /info gave "
                                     f"{str(info)[:120]})")
            if info.get("family") != self.family:
                raise TransportError(f"{self.config.url} serves a {info.get('family')} ({info.get('name')!r}), "
                                     f"not a {self.family}: point depth='http' at `rotenv serve depth ...` and "
                                     f"reconstructor='http' at `rotenv serve reconstructor ...`")
            self._info = info
            return info

    @property
    def uses_privileged(self) -> bool:
        """What the served component declares (asks the server on first use)."""
        return bool(self.server_info().get("uses_privileged", False))

    def _message(self, meta: dict, observation: Observation, privileged: Privileged | None) -> wire.Message:
        """A request: ``meta``, the observation, and the privileged view when the served component reads it."""
        msg = wire.Message(meta)
        codec.put_observation(msg, observation)
        if self.uses_privileged:
            if privileged is None:
                raise ValueError(f"the server at {self.config.url} reads the privileged view, which this "
                                 "caller did not give")
            codec.put_privileged(msg, privileged)
        return msg

    def _post(self, msg: wire.Message) -> wire.Message:
        body, ctype = self._request(self.endpoint, wire.encode(msg))
        try:
            return wire.decode(body)
        except wire.WireFormatError as e:
            kind = ctype or "no content type"
            raise TransportError(f"malformed response from {self.config.url}{self.endpoint} ({kind}): {e}") from None


def _error_text(e: urllib.error.HTTPError) -> str:
    try:
        raw = e.read()
        return str(json.loads(raw).get("error", raw[:200]))
    except Exception:  # noqa: BLE001 - any body at all
        return str(e.reason)


class HttpReconstructor(_Client):
    """A reconstructor served by ``rotenv serve reconstructor NAME`` (one request per view)."""

    name = "http"
    family = "reconstructor"
    endpoint = "/reconstruct"

    def reconstruct_view(self, observation: Observation, indices: Sequence[int],
                         privileged: Privileged | None = None) -> dict[int, object]:
        msg = self._message({"indices": [int(i) for i in indices]}, observation, privileged)
        resp = self._post(msg)
        objs = resp.meta.get("objects")
        if not isinstance(objs, dict):
            raise TransportError(f"malformed response from {self.config.url}: meta.objects is missing or not an "
                                 f"object ({str(resp.meta)[:120]})")
        return {i: self._object(resp, objs, i) for i in indices}

    def reconstruct(self, observation: Observation, i: int, privileged: Privileged | None = None) -> ObjectRecon:
        r = self.reconstruct_view(observation, [i], privileged)[i]
        if isinstance(r, BaseException):
            raise r
        return r

    def _object(self, resp: wire.Message, objs: dict, i: int):
        o = objs.get(str(i))
        where = f"{self.config.url}, object {i}"
        if not isinstance(o, dict):
            return TransportError(f"malformed response from {where}: no result for this object")
        if "error" in o:
            return RemoteError(f"the served reconstructor failed: {o['error']}")
        try:
            R = resp.array(f"obj{i}_R", (3, 3), np.float64)
            t = resp.array(f"obj{i}_t", (3,), np.float64)
            if f"obj{i}" not in resp.meshes:
                raise wire.WireFormatError(f"no mesh obj{i}.ply")
            s = o.get("s")
            if s is not None and not isinstance(s, (int, float)):
                raise wire.WireFormatError(f"s must be a number, got {s!r}")
        except wire.WireFormatError as e:
            return TransportError(f"malformed response from {where}: {e}")
        v, f = resp.meshes[f"obj{i}"]
        if s is None or not (np.isfinite(R).all() and np.isfinite(t).all() and np.isfinite(s) and np.isfinite(v).all()):
            return ReconstructionFailed(f"the server at {where} returned NaN or inf (R, t, s or mesh vertices)")
        return ObjectRecon(self.meshes.mesh((v, f)), R, t, float(s))


class HttpDepth(_Client):
    """A depth source served by ``rotenv serve depth NAME``; the view's random-generator state travels, so a
    served noisy source draws the same noise as in process."""

    name = "http"
    family = "depth"
    endpoint = "/depth"

    @property
    def aligned_to_truth(self) -> str:
        """What the served source declares: the alignment it fits to the true depth per frame ("" for none),
        so that info and the records say so as for an in-process source; "" while the server cannot be
        reached (its point maps carry the flag too)."""
        try:
            return str(self.server_info().get("aligned_to_truth", "") or "")
        except TransportError:
            return ""

    def __call__(self, observation: Observation, rng: np.random.Generator,
                 privileged: Privileged | None = None) -> PointMap:
        msg = self._message({"rng_state": codec.rng_state(rng)}, observation, privileged)
        resp = self._post(msg)
        if "error" in resp.meta:
            raise RemoteError(f"the served depth source failed: {resp.meta['error']}")
        try:
            pm = codec.get_point_map(resp, observation.instance.shape)
        except (wire.WireFormatError, ValueError) as e:
            raise TransportError(f"malformed response from {self.config.url}/depth: {e}") from None
        pts = pm.points_cam[pm.valid]
        if not (np.isfinite(pts).all() and np.isfinite(pm.K_used).all()):
            raise ValueError(f"the server at {self.config.url} returned NaN or inf points (where valid) or K_used")
        return pm


__all__ = ["HttpClientConfig", "HttpDepth", "HttpReconstructor", "RemoteError", "TRANSPORT_ERROR_MARK",
           "TransportError", "is_transport_error"]
