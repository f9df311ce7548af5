"""``reconstructor="http"``: a reconstructor served by ``rotenv serve reconstructor NAME`` (docs/http.md;
transport in :mod:`rotenv.remote.client`)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rotenv.errors import ReconstructionFailed, RemoteError, TransportError
from rotenv.observation import Observation, Privileged
from rotenv.recon.base import ObjectRecon
from rotenv.remote import wire
from rotenv.remote.client import HttpClient


class HttpReconstructor(HttpClient):
    """A reconstructor served by ``rotenv serve reconstructor NAME`` (one request per view)."""

    name = "http"
    summary = 'a reconstructor served by `rotenv serve reconstructor NAME` (one request per view)'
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


__all__ = ["HttpReconstructor"]
