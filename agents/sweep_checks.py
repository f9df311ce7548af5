"""What a sweep checks about itself, before and after it runs: that a resumed folder holds the same sweep
(:func:`config_diff` names the keys that differ), which served components it talks to and what they serve
(:func:`served_identity`, their ``GET /info``), that the components registered in this process reach its
worker processes (:func:`check_registrations_reach_workers`), and that it measured something
(:func:`check_measured`).
"""
from __future__ import annotations

import json
from pathlib import Path

from rotenv.errors import NothingMeasuredError


def _flat(d, prefix: str = "") -> dict:
    """A nested dict as ``{"env.reconstructor": ..., ...}`` (lists and scalars are leaves)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def config_diff(old: dict, new: dict) -> str:
    """The keys in which two configurations differ, one ``key: old -> new`` each (``(unset)`` for a key one lacks)."""
    a, b = _flat(old), _flat(new)
    missing = "(unset)"
    return "; ".join(f"{k}: {json.dumps(a.get(k, missing), default=str)} -> {json.dumps(b.get(k, missing), default=str)}"
                     for k in sorted(set(a) | set(b)) if a.get(k, missing) != b.get(k, missing))


def served_components(env) -> dict:
    """The env's pipeline components that are clients of a ``rotenv serve`` server, by role."""
    from rotenv.remote.client import HttpClient

    p = env.pipeline
    roles = {"depth": p.depth_source, "reconstructor": p.reconstructor, "pose_stage": p.pose_stage,
             "gravity": p.gravity}
    return {k: c for k, c in roles.items() if isinstance(c, HttpClient)}


def served_identity(env, ask: bool = True) -> dict:
    """Per served component (by role), what its server serves (``GET /info``: name, options, version), or None
    where that cannot be had (``ask=False``: not asked yet). Part of a sweep's configuration and records."""
    return {k: c.identity(ask=ask) for k, c in served_components(env).items()}


def in_process_registrations(env) -> tuple:
    """``(family, Entry)`` of each component ``env`` uses that was registered in this process
    (:meth:`rotenv.registry.Registry.register`, not an installed entry point): what a spawned worker, which
    sees only entry points, must register too (:func:`check_registrations_reach_workers`)."""
    from rotenv import registry

    p = env.pipeline_config
    used = ((registry.DEPTH_SOURCES, p.depth), (registry.RECONSTRUCTORS, p.reconstructor),
            (registry.POSE_STAGES, p.pose_stage), (registry.GRAVITY_CUES, p.gravity),
            (registry.ROTATION_PROTOCOLS, env.source_settings.get("rotation_mode")))
    out = []
    for reg, name in used:
        if name is None:
            continue
        e = reg.entry(name)
        if e.source == "user":
            out.append((reg.family, e))
    return tuple(out)


def check_registrations_reach_workers(registrations: tuple, executor: str) -> None:
    """A spawned worker gets each in-process registration by pickling it: a ``"module:attr"`` target always
    travels, a factory only when it can be imported by name (defined at the top of a module or script). Any
    other is refused here, before the sweep starts, naming the component and the ways out."""
    import pickle

    if executor != "process":  # in this process, or Ray (which pickles by value)
        return
    from rotenv.errors import UsageError

    for family, e in registrations:
        try:
            pickle.loads(pickle.dumps(e))
        except Exception as err:  # noqa: BLE001 - any reason it cannot travel
            raise UsageError(
                f"{family} {e.name!r} is registered in this process with {e.target!r}, which the {executor} "
                f"executor's worker processes cannot import ({type(err).__name__}: {err}): in-process "
                f"registrations reach other processes only as a name they can import. Register it as "
                f"\"module:attr\" (e.g. register({e.name!r}, \"my_package.models:MyModel\")) or from a factory "
                f"defined at the top level of a module, declare it as an entry point (docs/models.md), or run "
                f"with workers=1") from None


def register_in_worker(registrations: tuple) -> None:
    from rotenv import registry

    regs = {r.family: r for r in (registry.DEPTH_SOURCES, registry.RECONSTRUCTORS, registry.POSE_STAGES,
                                  registry.GRAVITY_CUES, registry.ROTATION_PROTOCOLS)}
    for family, e in registrations:
        reg = regs[family]
        if e.name not in reg or reg.entry(e.name) != e:
            reg.register(e.name, e.target, summary=e.summary, requires=e.requires, install=e.install, source=e.source)


def check_measured(df, out: Path, paths: dict | None = None, what: str = "sweep") -> None:
    """Say loudly when the records ``df`` of a sweep (or a ``what``: ``"score"``) in ``out`` measured less than
    they seem to: no valid pair at all
    raises :class:`~rotenv.errors.NothingMeasuredError` with the reasons; pairs that failed for a reason other
    than the visibility filter (a model, a server) warn (``UserWarning``) with the reasons."""
    import warnings

    from rotenv.reporting.validity import failed_pairs, validity_text

    text = validity_text(df)
    if not df["valid"].any():
        raise NothingMeasuredError(f"the {what} in {out} measured nothing: {text}. Its records and summary are "
                                   "written; a rerun into the same folder runs again the views that failed in "
                                   "transit", paths)
    if failed_pairs(df):
        warnings.warn(f"the {what} in {out} has pairs that failed: {text}", stacklevel=3)


__all__ = ["check_measured", "check_registrations_reach_workers", "config_diff", "in_process_registrations",
           "register_in_worker", "served_components", "served_identity"]
