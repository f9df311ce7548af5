"""``depth="http"``: a depth source served by ``rotenv serve depth NAME`` (docs/http.md; transport in
:mod:`rotenv.remote.client`)."""
from __future__ import annotations

import numpy as np

from rotenv.errors import RemoteError, RotenvInputError, TransportError
from rotenv.observation import Observation, PointMap, Privileged
from rotenv.remote import codec, wire
from rotenv.remote.client import HttpClient


class HttpDepth(HttpClient):
    """A depth source served by ``rotenv serve depth NAME``; the view's random-generator state travels, so a
    served noisy source draws the same noise as in process."""

    name = "http"
    summary = 'a depth source served by `rotenv serve depth NAME` (url, timeout_s, retries)'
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
            raise RotenvInputError(f"the server at {self.config.url} returned NaN or inf points (where valid) or K_used")
        return pm


__all__ = ["HttpDepth"]
