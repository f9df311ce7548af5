"""The HTTP transport of ``reconstructor="http"`` (:mod:`rotenv.recon.http`) and ``depth="http"``
(:mod:`rotenv.depth.http`), clients of a ``rotenv serve`` server (``docs/http.md``).

Each view is one request (the reconstructor sends all of a view's objects at once, ``reconstruct_view``).
The privileged view is sent only when the server's ``GET /info`` declares ``uses_privileged`` (a served
``oracle``); the client's own ``uses_privileged`` mirrors the server's, so the pipeline hands it the truth
only then.

Faults never stop the episode: a server that is down, a timeout, an HTTP error or a response that is not a
valid ``rotenv-http/1`` archive raise :class:`TransportError` (after ``retries`` further attempts for the
first three), which the pipeline records per object in ``info["errors"]``, e.g.
``reconstruction failed: TransportError: ...``; a resumed sweep runs such views again. A response that
arrives but holds NaN marks the object invalid (:class:`~rotenv.errors.ReconstructionFailed`), as an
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
from dataclasses import dataclass

from rotenv.config import options_config
from rotenv.errors import InvalidConfigError, RotenvInputError, TransportError
from rotenv.observation import Observation, Privileged
from rotenv.remote import codec, wire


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


class HttpClient:
    """What the HTTP clients share: the server's address, retries, ``GET /info`` and one request per view."""

    family = ""  # the server's family this client talks to
    endpoint = ""
    options = HttpClientConfig

    def __init__(self, config: HttpClientConfig | None = None, /, **options) -> None:
        self.config = options_config(HttpClientConfig, config, options, f"{self.family} 'http' options")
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
    def known_info(self) -> dict | None:
        """The server's ``GET /info`` if it was had already (no request), else None."""
        return self._info

    def identity(self, ask: bool = True) -> dict | None:
        """What the server serves: ``{"name", "options", "version"}`` of its ``GET /info`` (asked for with
        ``ask``, else only if already had); None when it cannot be had (the server is down)."""
        info = self._info
        if info is None and ask:
            try:
                info = self.server_info()
            except TransportError:
                return None
        if info is None:
            return None
        return {"name": info.get("name"), "options": info.get("options"), "version": info.get("version")}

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
                raise RotenvInputError(f"the server at {self.config.url} reads the privileged view, which this "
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


__all__ = ["HttpClient", "HttpClientConfig"]
