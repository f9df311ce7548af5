"""A process boundary for models that live elsewhere: ``rotenv serve`` (:mod:`rotenv.remote.server`) exposes a
registered depth source or reconstructor over HTTP, and ``depth="http"`` / ``reconstructor="http"``
(:mod:`rotenv.remote.client`) are its clients. Protocol: ``docs/http.md``; wire format: :mod:`rotenv.remote.wire`."""
