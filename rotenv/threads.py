"""rotenv's thread policy: its per-object work runs on one thread; pools open only where parallelism pays.

GAR's nearest-neighbour queries (pykdtree, OpenMP), the metrics' ICP and the plane fit (open3d, BLAS) work on
a few hundred points per object: spread over the machine's cores they gain little on an idle machine and, as
OpenMP threads spin-wait for a core another process holds, cost a scheduling quantum per call on a busy one.
So :class:`~rotenv.envs.rotation_env.RotationEnv` runs ``reset`` and ``step`` inside :func:`limit` (one
thread for every OpenMP and BLAS pool loaded in the process, and torch's intra-op pool), and a component whose
work is large enough to pay (a learned model's forward pass) opens a pool of its own size with :func:`pool`.
The caps hold while rotenv runs and are restored after: a user's own code in the same process keeps its
settings.

Pools are set through threadpoolctl (every OpenMP / BLAS runtime loaded, bundled copies included) and torch's
``set_num_threads`` where torch is already imported (this module never imports it).
"""
from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

__all__ = ["available_cores", "limit", "pool", "pool_sizes"]

_controller = None
_n_modules = -1


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS says, else the CPU count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _threadpools():
    """threadpoolctl's controller of the runtimes loaded now; listed again only after new imports (listing
    takes ~1.5 ms, a cached limit ~0.03 ms)."""
    global _controller, _n_modules
    if _controller is None or len(sys.modules) != _n_modules:
        from threadpoolctl import ThreadpoolController

        _controller, _n_modules = ThreadpoolController(), len(sys.modules)
    return _controller


@contextlib.contextmanager
def _set(threads: int) -> Iterator[None]:
    torch = sys.modules.get("torch")
    before = torch.get_num_threads() if torch is not None else None
    with _threadpools().limit(limits=threads, user_api=None):
        if torch is not None:
            torch.set_num_threads(threads)
        try:
            yield
        finally:
            if torch is not None:
                torch.set_num_threads(before)


def limit() -> contextlib.AbstractContextManager:
    """Every OpenMP / BLAS pool and torch's at one thread inside the ``with`` block (rotenv's per-view work)."""
    return _set(1)


def pool(threads: int | None) -> contextlib.AbstractContextManager:
    """Pools of ``threads`` threads inside the ``with`` block (None: the cores this process may use), for work
    large enough to gain from them (a learned model's forward pass)."""
    return _set(available_cores() if threads is None else int(threads))


def pool_sizes() -> dict[str, int]:
    """The threads each loaded pool would use now: ``{"openmp": n, "blas": n, "torch": n}`` (the largest per
    kind; a kind that is not loaded is absent)."""
    out: dict[str, int] = {}
    for lib in _threadpools().lib_controllers:
        out[lib.user_api] = max(out.get(lib.user_api, 0), int(lib.num_threads))
    torch = sys.modules.get("torch")
    if torch is not None:
        out["torch"] = int(torch.get_num_threads())
    return out
