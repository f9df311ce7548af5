"""Where a sweep's episodes run: in this process, in a pool of spawned processes, or on a Ray cluster.

The three executors run the same work function ``fn(task, emit)``, which calls ``emit(item)`` once per
finished unit (a view of the episode) and returns nothing. The parent gets every item through
``on_item(task, item)``, always in the parent process, so only the parent writes files:

* ``serial``: ``on_item`` is called as each view finishes (a kill loses at most the view in flight).
* ``process``: ``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start method; each worker is
  a fresh interpreter (its own MuJoCo GL context, on the parent's backend: ``rotenv.sim.gl_backend``). A
  worker sends one progress tick per finished view through a queue; an episode's items reach ``on_item``
  when the whole episode is done (a kill loses the episodes in flight, never part of one).
* Parallel workers cap their thread pools (llvmpipe, OpenMP, BLAS) at their share of the cores, see
  ``worker_env``; without that, 2 workers on 2 cores ran slower than 1.
* ``ray``: the same function as a Ray remote task (``num_cpus=1`` each); a local Ray instance with
  ``num_cpus=workers`` unless an ``address`` is given (or Ray is already initialised). Progress ticks per
  finished episode. Needs the optional extra: ``pip install 'rotenv[ray]'``.

Nothing here imports MuJoCo: a spawned worker gets its GL variables (``MUJOCO_GL``, ``PYOPENGL_PLATFORM``:
the backend this process uses, headless by itself without a display) in the environment it starts with,
before the work function's module (and MuJoCo with it) is imported.
"""
from __future__ import annotations

import contextlib
import os
import queue as queue_mod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rotenv.sim import gl_backend
from rotenv.errors import InvalidConfigError, UsageError
from rotenv.threads import available_cores

#: thread pools a worker would otherwise size to the whole machine: Mesa llvmpipe's rasteriser threads,
#: OpenMP (torch, open3d, pykdtree's queries in GAR) and the BLAS libraries. N workers each sized to all
#: cores oversubscribe the machine N times; on 2 cores that made 2 workers slower than 1 (benchmarks/bench_sweep.py).
THREAD_VARS = ("LP_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_TICKS: Any = None  # the progress queue of a process-pool worker


def worker_env(workers: int) -> dict[str, str]:
    """Environment for each of ``workers`` parallel workers: this process's GL backend
    (:func:`rotenv.sim.gl_backend.gl_environ`), and every thread pool capped at this machine's cores divided
    among the workers (at least 1). A variable the caller has set wins."""
    threads = str(max(1, available_cores() // max(1, int(workers))))
    wanted = {**gl_backend.gl_environ(), **{k: threads for k in THREAD_VARS}}
    return {k: os.environ.get(k, v) for k, v in wanted.items()}


def _set_worker_env() -> None:
    gl_backend.configure()  # a worker on another machine (Ray cluster) picks its own headless backend
    _cap_open3d_threads()


def _cap_open3d_threads() -> None:
    """open3d's parallel loops (its ICP in the layout metrics, its plane fit) may not follow the variables
    above; give them the same cap through open3d's own setting, if a cap is set and open3d is installed."""
    n = os.environ.get("OMP_NUM_THREADS")
    if not (n and n.isdigit() and int(n) >= 1):
        return
    try:
        import open3d
    except (ImportError, OSError):  # not installed, or its system library missing: nothing to cap
        return
    open3d.utility.set_max_threads(int(n))


@contextlib.contextmanager
def _environ(env: dict[str, str]):
    """``os.environ`` updated with ``env`` inside the block, restored after. A spawned worker inherits the
    parent's environment when it starts, before it imports anything: the only way to reach libraries it
    loads early (numpy's OpenBLAS reads its thread count when numpy is imported, while the pool's
    initializer is being unpickled)."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _init_process_worker(ticks, env: dict) -> None:
    global _TICKS
    for k, v in env.items():
        os.environ.setdefault(k, v)
    gl_backend.configure()
    _cap_open3d_threads()
    _TICKS = ticks


def _collect_in_process(fn: Callable, task_id: int, task) -> list:
    items: list = []

    def emit(item) -> None:
        items.append(item)
        if _TICKS is not None:
            _TICKS.put(task_id)

    fn(task, emit)
    return items


def _collect_in_ray(fn: Callable, task) -> list:
    _set_worker_env()
    items: list = []
    fn(task, items.append)
    return items


def import_ray():
    try:
        import ray
    except ImportError as e:
        raise InvalidConfigError("executor 'ray' needs Ray, which is not installed: pip install 'rotenv[ray]'") from e
    return ray


def run_tasks(fn: Callable, tasks: Sequence, on_item: Callable[[Any, Any], None], *, executor: str = "serial",
              workers: int = 1, on_progress: Callable[[int], None] | None = None, serial_fn: Callable | None = None,
              ray_address: str | None = None) -> None:
    """Run ``fn(task, emit)`` for every task; ``on_item(task, item)`` in this process for each emitted item.

    ``serial_fn`` (default ``fn``) is what the serial executor calls, e.g. ``fn`` bound to a local env
    cache. ``on_progress(n)`` is told when ``n`` more items are finished. Items of one task arrive in the
    order they were emitted; tasks finish in any order in parallel executors. A task's exception is
    raised here after the tasks still queued are cancelled; items already delivered stay delivered.
    """
    tick = on_progress or (lambda n: None)
    if executor not in EXECUTORS:
        raise InvalidConfigError(f"unknown executor {executor!r}; known executors: {', '.join(EXECUTORS)}")
    if tasks:
        EXECUTORS[executor].run(serial_fn or fn if EXECUTORS[executor].in_process else fn, tasks, on_item,
                                max(1, int(workers)), tick, ray_address)


def _run_serial(fn, tasks, on_item, workers, tick, address) -> None:
    for task in tasks:
        def emit(item, task=task) -> None:
            on_item(task, item)
            tick(1)
        fn(task, emit)


def _run_process_pool(fn, tasks, on_item, workers, tick, address) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool
    workers = min(workers, len(tasks))

    ctx = mp.get_context("spawn")
    ticks = ctx.Queue()
    env = worker_env(workers)
    ticked = [0] * len(tasks)
    finished = [False] * len(tasks)

    def drain() -> None:
        while True:
            try:
                i = ticks.get_nowait()
            except queue_mod.Empty:
                return
            if not finished[i]:
                ticked[i] += 1
                tick(1)

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_process_worker,
                               initargs=(ticks, env))
    ok = False
    try:
        with _environ(env):  # the workers start on the first submit and inherit this environment
            futures = {pool.submit(_collect_in_process, fn, i, t): i for i, t in enumerate(tasks)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            drain()
            for fut in sorted(done, key=futures.get):  # deterministic order among those done together
                i = futures[fut]
                try:
                    items = fut.result()  # re-raises the worker's exception
                except BrokenProcessPool as e:
                    raise UsageError(
                        "a sweep worker process died (see its error above). With the 'spawn' start method the "
                        "main script is imported again in each worker: start the sweep under "
                        "`if __name__ == '__main__':`") from e
                finished[i] = True
                for item in items:
                    on_item(tasks[i], item)
                if len(items) > ticked[i]:
                    tick(len(items) - ticked[i])
        ok = True
    finally:
        if not ok:  # an error or an interrupt: stop the workers now rather than after their episodes
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        ticks.close()
        ticks.join_thread()


def _run_ray(fn, tasks, on_item, workers, tick, address) -> None:
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        import logging

        if address:
            ray.init(address=address, logging_level=logging.WARNING)
        else:
            # Each task takes one CPU (num_cpus=1), so its thread pools get one core each.
            ray.init(num_cpus=workers, include_dashboard=False, logging_level=logging.WARNING,
                     runtime_env={"env_vars": worker_env(available_cores())})
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_collect_in_ray)
        refs = {remote.remote(fn, t): i for i, t in enumerate(tasks)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = refs[ref]
                    items = ray.get(ref)
                    for item in items:
                        on_item(tasks[i], item)
                    tick(len(items))
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


@dataclass(frozen=True)
class Executor:
    """How episodes run: ``run(fn, tasks, on_item, workers, tick, address)``; ``in_process``: in this process
    (the caller may hand it objects it built, e.g. the envs it checked); ``check()`` fails early, before any
    work, when the executor cannot run here."""

    run: Callable
    in_process: bool = False
    check: Callable[[], object] = lambda: None


EXECUTORS = {"serial": Executor(_run_serial, in_process=True), "process": Executor(_run_process_pool),
             "ray": Executor(_run_ray, check=import_ray)}


__all__ = ["EXECUTORS", "Executor", "available_cores", "import_ray", "run_tasks", "worker_env"]
