"""Scripted camera-rotation sweeps: single-axis sweeps over the action bounds, grids of combined rotations,
several scenes and seeds; serial, in parallel processes, or on Ray; resumable.

The plan is a list of views, each with a stable key ``(scene, episode, axis, view)``: ``axis`` is the swept
axis (``roll`` / ``pitch`` / ``yaw``) or ``grid`` for a combined rotation, ``view`` the rotation as text,
e.g. ``roll=+10,pitch=-5,yaw=+0`` (degrees; applied as ``Rot = Rz(roll) Rx(pitch) Ry(yaw)``, see
:mod:`rotenv.camera`). Single-axis views keep ``angle_deg`` = the swept angle; grid views get
``angle_deg`` = the total rotation angle of the combined rotation (so 0 is still the reference view).

The unit of work is one episode ``(scene, seed)`` -> its views' rows (:func:`run_episode`); executors
(:mod:`rotenv.agents.executors`) run episodes in this process, in spawned processes or as Ray tasks, and
the parent appends the rows to ``records.csv`` as they arrive. ``records.parquet`` is then written sorted
in plan order, so it is the same for every executor and worker count, and for a resumed run (timing
columns such as ``step_ms`` aside).

Resume: after each view's rows are in ``records.csv`` the parent appends the view's key and the CSV size to
``records.journal``. A rerun into the same folder with the same configuration (``config.json``; how it
is run, i.e. ``workers`` / ``executor`` / ``ray_address``, may differ) cuts ``records.csv`` back to the
last journalled size, which drops anything a kill left half written, and runs only the views not
journalled. Config files: :meth:`SweepConfig.from_file` (TOML or YAML); see
``docs/sweep_config_example.toml``.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from rotenv.agents.executors import EXECUTORS, run_tasks
from rotenv.agents.sweep_checks import (check_measured, check_registrations_reach_workers, config_diff,
                                        in_process_registrations, register_in_worker, served_identity)
from rotenv.agents.sweep_config import SweepConfig, View, view_label
from rotenv.errors import InvalidConfigError, TransportError
from rotenv.io.records import Journal, RecordWriter, check_output_dir, load_records, rows_from_info, write_json
from rotenv.pipeline.pipeline import PipelineConfig

KEY_COLUMNS = ("scene", "episode", "axis", "view")
#: columns that differ run to run (wall-clock); leave them out when comparing runs
TIMING_COLUMNS = ("step_ms",)


@dataclass(frozen=True)
class EpisodeTask:
    """The unit of work: one episode (scene, seed) and the views of it still to run."""

    cfg: SweepConfig
    scene: str
    episode: int
    seed: int
    views: tuple[View, ...]
    served: str = "{}"  # the run's served components (config.json "served", as JSON; "{}" for none)
    #: the in-process registrations the env needs, ``(family, Entry)``: a spawned worker registers them too
    registrations: tuple = ()
    #: where the views' GLB scenes and wrist pictures go (``--save-scenes``; :mod:`rotenv.agents.sweep_viz`); "" for none
    scene_dir: str = ""
    #: ``fn(env, info) -> {column: (n_slots,) array}``: extra per-object record columns (a module-level
    #: function, so it pickles to workers), e.g. the benchmark's pose errors; None for none
    object_columns: Callable | None = None


# -- records
def _js(d) -> str:
    return json.dumps(d, sort_keys=True, default=str)


def record_context(env, scene: str, episode: int, seed: int, view: View, served: str = "{}",
                   pipeline: PipelineConfig | None = None) -> dict:
    """The columns every record row of one view starts with: where it is in the plan (scene, episode, seed,
    axis, view, angles), which pipeline made it (``pipeline``, by default the env's as it resolved its
    settings) and every other setting of ``env`` that changes the numbers (:func:`env_settings_context`,
    ``served`` the run's served components), so that a report never pools runs that differ in one."""
    pipeline = env.pipeline_config if pipeline is None else pipeline
    r, p, y = view.rpy_deg
    ctx = {"scene": scene, "episode": episode, "seed": seed, "axis": view.axis, "view": view.label,
           "angle_deg": float(view.angle_deg), "roll_deg": r, "pitch_deg": p, "yaw_deg": y,
           "reconstructor": pipeline.reconstructor,
           "reconstructor_kwargs": json.dumps(pipeline.reconstructor_kwargs, sort_keys=True),
           "depth": pipeline.depth, "gar": bool(pipeline.gar), "gravity": pipeline.gravity,
           "pose_stage": str(pipeline.pose_stage or "")}
    ctx.update(env_settings_context(env, served))
    return ctx


def env_settings_context(env, served: str = "{}") -> dict:
    """The record columns of the settings, beyond the pipeline's name, that change an env's numbers
    (:data:`rotenv.reporting.grouping.SETTING_COLUMNS`): frames or simulation, the rotation protocol and its
    options, the image size, the visibility threshold, every component's options, and the identity of served
    components (``served``: :func:`served_identity` of the run as JSON; ``"{}"`` for none), and how a frame
    folder's masks were made (``masks``: ``frames.json``'s ``source.masks``; ``"{}"`` for simulation and for a
    source's own masks)."""
    pipe, st, src = env.pipeline_config, env.settings, env.source_settings
    return {"source": str(src.get("source", "")), "rotation_mode": str(src.get("rotation_mode", "")),
            "rotation_kwargs": _js(src.get("rotation_kwargs", {})),
            "render_profile": str(src.get("render_profile", "none")),
            "width": int(st.width), "height": int(st.height), "min_visible_pixels": int(st.min_visible_pixels),
            "depth_kwargs": _js(pipe.depth_kwargs), "pose_stage_kwargs": _js(pipe.pose_stage_kwargs),
            "gar_kwargs": _js(pipe.gar_kwargs), "gravity_kwargs": _js(pipe.gravity_kwargs),
            "masks": _js(src.get("masks", {})), "served": served}


def view_key(scene, episode, axis, view) -> tuple[str, str, str, str]:
    """A view's key in the plan, the journal and the records: ``(scene, episode, axis, view label)``."""
    return (str(scene), str(int(episode)), str(axis), str(view))


_WORKER_ENVS: dict = {}  # per process: one env per (scene, settings), reused across its episodes


def make_env(cfg: SweepConfig, scene: str):
    """The (unwrapped) env a sweep runs for ``scene`` (:meth:`SweepConfig.env_spec`), wall-clock timings recorded."""
    import gymnasium as gym

    env_id, kwargs = cfg.env_spec(scene)
    return gym.make(env_id, record_timings=True, **kwargs).unwrapped


def retry_later(env) -> bool:
    """Whether the env's last view failed in transit (a model server down, a timeout): an object of it, or of
    the reference view, failed with a :class:`~rotenv.errors.TransportError`; a resumed sweep runs it again."""
    views = (env.evaluator.view, env.last_view)
    return any(isinstance(o.failure, TransportError) for v in views if v is not None for o in v.objects)


def _env_key(cfg: SweepConfig, scene: str) -> tuple:
    return (scene, json.dumps(cfg.env_kwargs, sort_keys=True, default=str), cfg.max_rotation_deg)


def run_episode(task: EpisodeTask, emit: Callable, envs: dict | None = None) -> None:
    """The unit of work: reset on the episode's seed, run its views, ``emit((key, rows, retry))`` per view."""
    envs = _WORKER_ENVS if envs is None else envs
    cfg = task.cfg
    if task.registrations:
        register_in_worker(task.registrations)
    ek = _env_key(cfg, task.scene)
    env = envs.get(ek)
    if env is None:
        env = envs[ek] = make_env(cfg, task.scene)
    _, info0 = env.reset(seed=task.seed, options=cfg.reset_options(task.seed))
    if task.scene_dir:
        from rotenv.agents.sweep_viz import reference_stem, save_view, view_stem

        save_view(env, info0, Path(task.scene_dir), reference_stem(task.scene, task.episode))
    for v in task.views:
        _, _, _, _, info = env.step(np.radians(np.asarray(v.rpy_deg, dtype=np.float64)))
        if task.scene_dir:
            save_view(env, info, Path(task.scene_dir), view_stem(task.scene, task.episode, v.axis, v.label))
        ctx = record_context(env, task.scene, task.episode, task.seed, v, task.served)
        if "frame_id" in info:  # a frames sweep: which frame of the folder the episode is
            ctx["frame_id"] = str(info["frame_id"])
        rows = rows_from_info(info, ctx)
        if task.object_columns is not None:
            extra = task.object_columns(env, info)
            slots = [i for i, name in enumerate(info["object_names"]) if name]  # the rows' object slots
            for row, i in zip(rows, slots):
                row.update({k: float(v[i]) for k, v in extra.items()})
        emit((view_key(task.scene, task.episode, v.axis, v.label), rows, retry_later(env)))


# -- the journal of finished views (resume)
def sort_records(df, plan_keys: dict):
    """``df`` sorted in plan order (``plan_keys``: view key -> position), whatever order the rows arrived in."""
    if not len(df):
        return df
    keys = [view_key(*k) for k in df[list(KEY_COLUMNS)].itertuples(index=False)]
    order = np.array([plan_keys.get(k, len(plan_keys)) for k in keys])
    return df.iloc[np.argsort(order, kind="stable")].reset_index(drop=True)


def sweep_title(cfg: SweepConfig) -> str:
    title = "rotenv sweep: " + ", ".join(f"{k}={v}" for k, v in cfg.env_kwargs.items() if k != "scene")
    if len(cfg.scene_list) > 1 or cfg.scene_list != ("tabletop",):
        title += f" (scenes: {', '.join(cfg.scene_list)})"
    return title


def write_reports(df, out: Path, cfg: SweepConfig) -> tuple[Path, Path | None]:
    """A sweep's ``summary.md`` and ``icp_c.png`` (and ``grid_table.csv`` for combined rotations) from its records."""
    from rotenv.reporting.report import write_sweep_report

    return write_sweep_report(df, out, sweep_title(cfg))


def _check_same_sweep(cfg: SweepConfig, out: Path, cfg_path: Path, served: dict | None = None) -> None:
    """A folder that holds a sweep (``config.json``) may only be resumed with the same configuration, and with
    the same served components (their ``GET /info``) where both runs could ask the server."""
    if not cfg_path.exists():
        return
    old_dict = json.loads(cfg_path.read_text())
    old_served = old_dict.pop("served", None) or {}
    try:
        old = SweepConfig.from_dict(old_dict, source=str(cfg_path)).identity()
    except (InvalidConfigError, TypeError):
        old = old_dict
    if old != cfg.identity():
        raise InvalidConfigError(f"{out} holds a sweep with a different configuration ({cfg_path}); use another "
                                 f"--out or delete it. Differs (existing -> requested): {config_diff(old, cfg.identity())}")
    changed = {k: (old_served[k], v) for k, v in (served or {}).items()
               if v is not None and old_served.get(k) is not None and old_served[k] != v}
    if changed:
        diff = "; ".join(f"{k}: {config_diff(a, b)}" for k, (a, b) in changed.items())
        raise InvalidConfigError(f"{out} holds a sweep of another served component: the server now serves something "
                                 f"else than when the sweep began ({diff}); restart the server with the sweep's "
                                 f"component, or use another --out")


def _checked_envs(cfg: SweepConfig, executor: str, served: dict | None = None,
                  registrations: list | None = None) -> dict:
    """Build each scene's env here, in this process, so a bad env setting or scene is one clear error (not
    one per worker). Serial runs keep the envs (keyed as :func:`run_episode` looks them up); others close them.
    ``served`` (filled in): the identity of each served component (:func:`served_identity`); ``registrations``
    (filled in): the in-process registrations the envs use (:func:`in_process_registrations`)."""
    envs: dict = {}
    try:
        for sc in cfg.scene_list:
            env = make_env(cfg, sc)
            if registrations is not None:
                regs = in_process_registrations(env)
                try:
                    check_registrations_reach_workers(regs, executor)
                except BaseException:
                    env.close()
                    raise
                registrations.extend(r for r in regs if r not in registrations)
            if served is not None:
                for k, v in served_identity(env).items():
                    served[k] = v if served.get(k) is None else served[k]
            if cfg.frames is not None:  # a frames sweep: every seed must be a frame of the folder, checked now
                n = len(env.source.folder)
                bad = [k for k in cfg.seed_list if not 0 <= k < n]
                if bad:
                    env.close()
                    raise InvalidConfigError(f"frames sweep: seed(s) {bad[:5]} are not frames of {cfg.frames}, "
                                             f"which has {n} (frame indices 0..{n - 1}); check --seeds / "
                                             "--episodes / --seed")
                try:  # every frame of the sweep readable, plausible and wide enough before the first view
                    env.source.validate(cfg.seed_list)
                except BaseException:
                    env.close()
                    raise
            if EXECUTORS[executor].in_process:
                envs[_env_key(cfg, sc)] = env
            else:
                env.close()
    except BaseException:
        for env in envs.values():
            env.close()
        raise
    return envs


def _write_config(cfg_path: Path, cfg: SweepConfig, served: dict) -> None:
    """``config.json``: the sweep's configuration and, where it has served components, what they serve
    (``served``; one that could not be asked yet is filled in by the first run that can)."""
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        known = dict(old.get("served") or {})
        merged = {k: known[k] if known.get(k) is not None else served.get(k) for k in {*served, *known}}
        if merged != known:
            old["served"] = merged
            write_json(cfg_path, old)
        return
    d = cfg.to_dict()
    if served:
        d["served"] = served
    write_json(cfg_path, d)


def _check_rerun_path(rerun: str | Path | None) -> Path | None:
    if rerun is None:
        return None
    from rotenv.viz.rerun_log import import_rerun

    import_rerun("rotenv sweep --rerun")  # installed? before any view runs
    p = Path(rerun)
    if p.suffix != ".rrd" or p.is_dir():
        raise InvalidConfigError(f"--rerun {rerun}: expected a file name ending in .rrd (the recording to write)")
    return p


def run_sweep(cfg: SweepConfig, out_dir: str | Path, progress: bool = True, *, max_views: int | None = None,
              save_scenes: bool = False, rerun: str | Path | None = None,
              object_columns: Callable | None = None) -> dict:
    """Run (or resume) the sweep into ``out_dir``; returns the paths written.

    ``object_columns``: ``fn(env, info) -> {column: (n_slots,) array}``, extra per-object columns of every
    record row (see :class:`EpisodeTask`); a resumed sweep must pass the same.

    ``max_views``: run at most this many of the views still to do (in plan order), then write the results
    so far; a later call resumes. The run uses ``cfg.workers`` / ``cfg.executor`` / ``cfg.ray_address``.
    ``save_scenes``: also write each view's GLB scene and wrist picture into ``scenes/`` and third-person
    pictures of the worst views into ``worst_views/`` and ``summary.md`` (:mod:`rotenv.agents.sweep_viz`);
    ``rerun``: also write a rerun recording of the sweep there (implies ``save_scenes``; ``rotenv[rerun]``).
    """
    rerun_path = _check_rerun_path(rerun)
    save_scenes = save_scenes or rerun_path is not None
    out = check_output_dir(out_dir)
    cfg_path = out / "config.json"
    _check_same_sweep(cfg, out, cfg_path)
    executor = cfg.resolved_executor
    # every check before anything is written: a bad setting leaves no folder behind
    EXECUTORS[executor].check()  # e.g. Ray installed?
    served: dict = {}
    registrations: list = []
    envs = _checked_envs(cfg, executor, served, registrations)
    try:
        _check_same_sweep(cfg, out, cfg_path, served)  # a server that now serves another component
        out.mkdir(parents=True, exist_ok=True)
        _write_config(cfg_path, cfg, served)
        writer_csv = out / "records.csv"
        journal = Journal(out, writer_csv, KEY_COLUMNS, view_key)
        done = journal.recover()
        writer = RecordWriter(out)
        plan = cfg.plan()
        plan_keys = {view_key(sc, ep, v.axis, v.label): i for i, (sc, ep, _, v) in enumerate(plan)}
        todo = [p for p in plan if view_key(p[0], p[1], p[3].axis, p[3].label) not in done]
        if max_views is not None:
            todo = todo[: max(0, int(max_views))]
        run_served = json.loads(cfg_path.read_text()).get("served") or {}
        served_text = _js(run_served)  # "{}" for none (a column of text, never empty)
        scene_dir = str(out / "scenes") if save_scenes else ""
        tasks: list[EpisodeTask] = []
        for sc, ep, seed, v in todo:
            if tasks and (tasks[-1].scene, tasks[-1].episode) == (sc, ep):
                tasks[-1] = replace(tasks[-1], views=tasks[-1].views + (v,))
            else:
                tasks.append(EpisodeTask(cfg, sc, ep, seed, (v,), served_text, tuple(registrations), scene_dir,
                                         object_columns))
        n_done = sum(k in done for k in plan_keys)
        bar = tqdm(total=len(plan), initial=n_done, desc="sweep", unit="view", disable=not progress,
                   dynamic_ncols=True, smoothing=0.1)
        bar.set_postfix_str(f"{executor}, {cfg.workers} worker(s)" if executor != "serial" else "serial")

        def on_item(task: EpisodeTask, item) -> None:
            key, rows, retry = item
            writer.append(rows)
            # a view whose objects failed in transit (a model server down, a timeout) is run again on resume
            if retry:
                journal.commit_for_retry(key)
            else:
                journal.commit(key)

        try:
            run_tasks(run_episode, tasks, on_item, executor=executor, workers=cfg.workers, on_progress=bar.update,
                      serial_fn=lambda t, emit: run_episode(t, emit, envs), ray_address=cfg.ray_address)
        finally:
            bar.close()
    finally:
        for env in envs.values():
            env.close()
    df = load_records(writer.csv_path) if writer.csv_path.exists() and writer.csv_path.stat().st_size else None
    if df is None or not len(df):
        raise InvalidConfigError(f"no records in {out}: the sweep ran no view (max_views={max_views})")
    df = sort_records(df, plan_keys)
    df.to_parquet(writer.parquet_path, index=False)
    summary, plot = write_reports(df, out, cfg)
    paths = {"records_csv": writer.csv_path, "records_parquet": writer.parquet_path, "summary": summary,
             "plot": plot, "config": cfg_path, "journal": journal.path}
    if (out / "grid_table.csv").exists() and cfg.grid:
        paths["grid_table"] = out / "grid_table.csv"
    if save_scenes:
        from rotenv.agents.sweep_viz import SCENES_DIR, recorded_views, write_worst_views

        paths["scenes"] = out / SCENES_DIR
        if write_worst_views(df, out, cfg, make_env):
            paths["worst_views"] = out / "worst_views"
        if rerun_path is not None:
            from rotenv.viz.rerun_log import write_recording

            def position(key) -> int:
                return plan_keys.get(view_key(*key), len(plan_keys))

            paths["rerun"] = write_recording(recorded_views(df, position, out / SCENES_DIR), rerun_path)
    paths = {k: v for k, v in paths.items() if v is not None}
    check_measured(df, out, paths)
    return paths


def records_equal(a, b) -> bool:
    """Whether two runs' records agree, timing columns aside (for checks and tests)."""
    import pandas as pd

    a = a.drop(columns=[c for c in TIMING_COLUMNS if c in a])
    b = b.drop(columns=[c for c in TIMING_COLUMNS if c in b])
    try:
        pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), check_exact=True)
    except AssertionError:
        return False
    return True


__all__ = ["EpisodeTask", "check_measured", "config_diff", "KEY_COLUMNS", "SweepConfig", "TIMING_COLUMNS", "View", "make_env", "record_context",
           "records_equal", "retry_later", "run_episode", "run_sweep", "served_identity", "sort_records", "view_key",
           "view_label", "write_reports"]

