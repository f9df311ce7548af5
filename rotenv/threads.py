"""rotenv's thread policy: its per-object work runs on one thread; pools open only where parallelism pays.

GAR's nearest-neighbour queries (pykdtree, OpenMP), the metrics' ICP and the plane fit (open3d, BLAS) work on
a few hundred points per object: spread over the machine's cores they gain little on an idle machine and, as
OpenMP threads spin-wait for a core another process holds, cost a scheduling quantum per call on a busy one.
So :class:`~rotenv.envs.rotation_env.RotationEnv` runs ``reset`` and ``step`` inside :func:`limit` (one
thread for every pool loaded in the process, listed below), and a component whose
work is large enough to pay (a learned model's forward pass) opens a pool of its own size with :func:`pool`.
The caps hold while rotenv runs and are restored after: a user's own code in the same process keeps its
settings.

Pools are set through threadpoolctl (every OpenMP / BLAS runtime loaded, bundled copies included), and through
their own settings where threadpoolctl cannot reach them: torch's ``set_num_threads``, open3d's
``utility.set_max_threads`` (its TBB pool: the metrics' ICP, the plane fit) and OpenCV's ``setNumThreads``
(its warps and filters), each only where the library is already imported (this module imports none of them;
a runtime first loaded inside a ``with`` block keeps its own size until the next block). The per-object work's
results do not depend on the count (tests/test_threads.py), except the ICP pose stages' open3d ICP on thousands
of points, which therefore enters :func:`limit` itself; so the count is not one of the settings a record
carries.
"""
from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator, Mapping

__all__ = ["available_cores", "limit", "pool", "pool_sizes", "share"]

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
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError as e:  # an environment installed before rotenv required it
            from rotenv.errors import MissingDependencyError

            raise MissingDependencyError(f"rotenv's thread policy needs threadpoolctl, a dependency of rotenv: "
                                         f"pip install 'threadpoolctl>=3.1' (or reinstall rotenv) ({e})") from e
        _controller, _n_modules = ThreadpoolController(), len(sys.modules)
    return _controller


def _open3d_utility():
    """open3d's ``utility`` module where open3d is imported and has a thread setting, else None."""
    o3d = sys.modules.get("open3d")
    util = getattr(o3d, "utility", None) if o3d is not None else None
    return util if util is not None and hasattr(util, "set_max_threads") else None


def _own_settings() -> list[tuple[str, object, object]]:
    """(kind, get, set) of the pools threadpoolctl does not reach, for the libraries imported now."""
    out = []
    torch, o3d, cv2 = sys.modules.get("torch"), _open3d_utility(), sys.modules.get("cv2")
    if torch is not None:
        out.append(("torch", torch.get_num_threads, torch.set_num_threads))
    if o3d is not None:
        out.append(("open3d", o3d.get_max_threads, o3d.set_max_threads))
    if cv2 is not None and hasattr(cv2, "setNumThreads"):
        out.append(("opencv", cv2.getNumThreads, cv2.setNumThreads))
    return out


@contextlib.contextmanager
def _set(threads: int) -> Iterator[None]:
    own = _own_settings()
    before = [get() for _, get, _ in own]
    with _threadpools().limit(limits=threads, user_api=None):
        for _, _, put in own:
            put(threads)
        try:
            yield
        finally:
            for (_, _, put), n in zip(own, before):
                put(n)


def limit() -> contextlib.AbstractContextManager:
    """Every OpenMP / BLAS pool, torch's, open3d's and OpenCV's at one thread inside the ``with`` block
    (rotenv's per-view work)."""
    return _set(1)


def share(environ: Mapping[str, str] | None = None) -> int:
    """This process's share of the cores: ``OMP_NUM_THREADS`` where it is set to a positive integer (a sweep
    worker's cap, ``rotenv.agents.executors.worker_env``, or the user's), at most the cores this process may
    use; else those cores. ``environ``: the environment to read (default: this process's)."""
    n = (os.environ if environ is None else environ).get("OMP_NUM_THREADS", "").strip()
    return min(int(n), available_cores()) if n.isdigit() and int(n) >= 1 else available_cores()


def pool(threads: int | None) -> contextlib.AbstractContextManager:
    """Pools of ``threads`` threads inside the ``with`` block (None: :func:`share`, this process's share of
    the cores), for work large enough to gain from them (a learned model's forward pass). Unlike rotenv's
    per-object work, a forward pass's last bits may depend on the count (torch's reductions): a learned depth
    map moved by 1 float32 ulp between 1 and 2 threads."""
    return _set(share() if threads is None else int(threads))


def pool_sizes() -> dict[str, int]:
    """The threads each loaded pool would use now: ``{"openmp": n, "blas": n, "torch": n, "open3d": n,
    "opencv": n}`` (the largest per kind; a kind that is not loaded is absent)."""
    out: dict[str, int] = {}
    for lib in _threadpools().lib_controllers:
        out[lib.user_api] = max(out.get(lib.user_api, 0), int(lib.num_threads))
    for kind, get, _ in _own_settings():
        out[kind] = int(get())
    return out
