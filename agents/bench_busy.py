"""The step beside a busy machine: idle against as many busy processes as cores, in one run, several times.

rotenv usually shares its machine (a model server, a training job, a second sweep). OpenMP threads that
spin-wait for a core another process holds cost a scheduling quantum per call, so a step that is fast idle can
collapse busy; rotenv's thread policy (:mod:`rotenv.threads`) keeps its per-object work on one thread. This
benchmark starts the busy processes itself (``python -c "while True: pass"``, one per core this process may
use, each in a session of its own like another program's), times the same views idle and busy back to back,
and stops them, ``runs`` times: the slowdown was erratic before the policy, so every run must meet the
targets (:data:`BUSY_TARGETS`), not their median.
The machine's 1-minute load average is printed with each run: "idle" means no busy process of ours, and
other users' work shows there.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from rotenv import threads
from rotenv.errors import InvalidConfigError

__all__ = ["BUSY_TARGETS", "busy_processes", "format_busy_benchmark", "gar_ms_per_object", "median_or_nan",
           "run_busy_benchmark"]

#: (label, result key, comparison, target): the largest busy / idle ratio over the runs
BUSY_TARGETS = (
    ("step busy / idle (worst run)", "step_busy_over_idle_max", "<=", 2.0),
    ("GAR per object busy / idle (worst run)", "gar_busy_over_idle_max", "<=", 2.0),
)

_SPIN = "while True: pass"


class busy_processes:
    """``n`` processes that each keep one core busy (a pure-Python loop) while the ``with`` block runs;
    killed on exit, also on an error or an interrupt."""

    def __init__(self, n: int, settle_s: float = 0.3) -> None:
        self.n, self.settle_s = int(n), float(settle_s)
        self._procs: list[subprocess.Popen] = []

    def __enter__(self) -> busy_processes:
        try:
            for _ in range(self.n):
                # a session of its own, as another program's would be: with the kernel's autogroup scheduling,
                # a busy process in the benchmark's own session would only split the benchmark's own share
                self._procs.append(subprocess.Popen([sys.executable, "-c", _SPIN], stdin=subprocess.DEVNULL,
                                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                                    start_new_session=True))
            time.sleep(self.settle_s)  # the interpreters started and spinning
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        for p in self._procs:
            p.kill()
        for p in self._procs:
            p.wait()
        self._procs.clear()

    def running(self) -> int:
        """How many of the busy processes are alive now."""
        return sum(p.poll() is None for p in self._procs)


def gar_ms_per_object(env, info: dict) -> float | None:
    """GAR's time (ms) per object it refined in the env's last step (``info["timings_ms"]``; the env needs
    ``record_timings=True``), or None when it refined none (a view that says nothing of GAR's cost)."""
    n_ok = sum(o.ok for o in env.last_view.objects)  # the objects GAR ran on
    return info["timings_ms"]["gar"] / n_ok if n_ok else None


def median_or_nan(values: list) -> float:
    """The median of the values that are not None (NaN when none are)."""
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else float("nan")


def _step_and_gar_ms(env, actions: np.ndarray) -> tuple[float, float]:
    """Medians over ``actions`` of the step's wall time (ms) and of GAR's time per refined object (ms)."""
    step, gar = [], []
    for a in actions:
        t0 = time.perf_counter()
        _, _, _, _, info = env.step(a)
        step.append(1e3 * (time.perf_counter() - t0))
        gar.append(gar_ms_per_object(env, info))
    return float(np.median(step)), median_or_nan(gar)


def run_busy_benchmark(env, actions: np.ndarray, runs: int = 3, busy: int | None = None,
                       verbose: bool = True) -> dict:
    """Time ``env.step`` over ``actions`` idle, then beside ``busy`` busy processes (default: the cores this
    process may use), ``runs`` times back to back, on an env already reset and warmed up (built with
    ``record_timings=True`` and GAR on). Returns the per-run values (``idle_step_ms``, ``busy_step_ms``,
    ``idle_gar_ms``, ``busy_gar_ms``, ``load_1min``: lists), the worst ratios (``*_busy_over_idle_max``), the
    busy count, and the pool sizes rotenv's per-object work ran with (``pools_in_step``)."""
    for name, v, lo in (("runs", runs, 1), ("busy", 1 if busy is None else busy, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            what = "idle/busy measurements" if name == "runs" else "busy processes"
            raise InvalidConfigError(f"{name} must be an integer >= {lo} ({what}), got {v!r}")
    n_busy = threads.available_cores() if busy is None else int(busy)
    res: dict = {k: [] for k in ("idle_step_ms", "busy_step_ms", "idle_gar_ms", "busy_gar_ms", "load_1min")}
    for _ in range(int(runs)):
        res["load_1min"].append(float(os.getloadavg()[0]))
        idle_step, idle_gar = _step_and_gar_ms(env, actions)
        with busy_processes(n_busy) as procs:
            busy_step, busy_gar = _step_and_gar_ms(env, actions)
            if procs.running() != n_busy:
                raise RuntimeError(f"{n_busy - procs.running()} of {n_busy} busy processes died during the run")
        for k, v in (("idle_step_ms", idle_step), ("busy_step_ms", busy_step), ("idle_gar_ms", idle_gar),
                     ("busy_gar_ms", busy_gar)):
            res[k].append(v)
    res["step_busy_over_idle"] = [b / i for b, i in zip(res["busy_step_ms"], res["idle_step_ms"])]
    res["gar_busy_over_idle"] = [b / i for b, i in zip(res["busy_gar_ms"], res["idle_gar_ms"])]
    res["step_busy_over_idle_max"] = max(res["step_busy_over_idle"])
    res["gar_busy_over_idle_max"] = max(res["gar_busy_over_idle"])
    with threads.limit():
        res["pools_in_step"] = threads.pool_sizes()
    res.update(busy=n_busy, views=len(actions), runs=int(runs))
    if verbose:
        print(format_busy_benchmark(res))
    return res


def format_busy_benchmark(r: dict) -> str:
    """One line per run (idle and busy step and GAR per object, their ratios, the load average before it)."""
    pools = ", ".join(f"{k} {v}" for k, v in sorted(r["pools_in_step"].items())) or "none loaded"
    lines = [f"  busy machine: {r['busy']} busy process{'es' if r['busy'] != 1 else ''} (one per core) beside the "
             f"env, {r['views']} all-visible views per measurement, {r['runs']} runs back to back (medians); "
             f"thread pools in a step: {pools}"]
    for k in range(r["runs"]):
        lines.append(
            f"    run {k + 1}: step idle {r['idle_step_ms'][k]:.1f} ms, busy {r['busy_step_ms'][k]:.1f} ms "
            f"(x{r['step_busy_over_idle'][k]:.2f}); GAR per object idle {r['idle_gar_ms'][k]:.2f} ms, busy "
            f"{r['busy_gar_ms'][k]:.2f} ms (x{r['gar_busy_over_idle'][k]:.2f}); load before {r['load_1min'][k]:.2f}")
    return "\n".join(lines)
