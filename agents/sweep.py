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

import inspect
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from rotenv.agents.executors import EXECUTORS, import_ray, run_tasks
from rotenv import so3
from rotenv.camera import AXES, rot_from_action
from rotenv.errors import InvalidConfigError
from rotenv.remote.client import is_transport_error
from rotenv.results import Journal, RecordWriter, check_output_dir, load_records, rows_from_info, write_json

KEY_COLUMNS = ("scene", "episode", "axis", "view")
#: columns that differ run to run (wall-clock); leave them out when comparing runs
TIMING_COLUMNS = ("step_ms",)
GRID_KEYS = ("axes", "step_deg", "roll", "pitch", "yaw", "views")
#: fields of SweepConfig that say how the sweep runs, not what it computes (not part of its identity)
RUN_FIELDS = ("workers", "executor", "ray_address")
#: env kwargs the sweep sets itself
_ENV_KWARGS_OWNED = ("max_rotation_deg", "record_timings", "render_mode")


def _fmt(x: float) -> str:
    x = round(float(x), 6) + 0.0  # -0 -> +0; float noise of arange * step
    return f"{x:+g}"


def view_label(rpy_deg) -> str:
    """``roll=+10,pitch=-5,yaw=+0``: the text form of a rotation in degrees (a view's id)."""
    return ",".join(f"{a}={_fmt(v)}" for a, v in zip(AXES, rpy_deg))


@dataclass(frozen=True)
class View:
    """One camera rotation of the plan. ``rpy_deg`` is the action in degrees (roll, pitch, yaw)."""

    axis: str
    rpy_deg: tuple[float, float, float]
    angle_deg: float

    @property
    def label(self) -> str:
        return view_label(self.rpy_deg)


@dataclass(frozen=True)
class EpisodeTask:
    """The unit of work: one episode (scene, seed) and the views of it still to run."""

    cfg: "SweepConfig"
    scene: str
    episode: int
    seed: int
    views: tuple[View, ...]


def _env_kwarg_names(frames: bool = False) -> list[str]:
    """The env settings a sweep passes on: the Franka env's, or the frame env's for ``frames=...`` sweeps."""
    if frames:
        from rotenv.frames_env import FrameRotationEnv as env_cls
    else:
        from rotenv.env import FrankaWristRotationEnv as env_cls

    names = [p for p in inspect.signature(env_cls.__init__).parameters if p != "self"]
    return [n for n in names if n not in _ENV_KWARGS_OWNED + ("frames",)]


def _num(x, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)) or not math.isfinite(x):
        raise InvalidConfigError(f"{what}: expected a finite number, got {x!r}")
    return float(x)


def _int(x, what: str) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise InvalidConfigError(f"{what}: expected an integer, got {x!r}")
    return int(x)


def _seq(x, what: str) -> tuple:
    if isinstance(x, (str, bytes, Mapping)) or not hasattr(x, "__iter__"):
        raise InvalidConfigError(f"{what}: expected a list, got {x!r}")
    return tuple(x)


def _angles_over(lim: float, step: float) -> np.ndarray:
    k = int(np.floor(lim / step + 1e-9))
    return np.arange(-k, k + 1) * step


@dataclass(frozen=True)
class SweepConfig:
    """What a sweep computes, and how it runs.

    * ``axes``: single-axis sweeps, each axis from -max to +max of ``max_rotation_deg`` in ``step_deg``
      steps (may be empty when ``grid`` is given).
    * ``grid``: combined rotations, a list of entries, each one of
      ``{"axes": ["roll", "pitch"], "step_deg": 10}`` (product of those axes' full ranges; ``step_deg``
      defaults to the top-level one), ``{"roll": [-10, 10], "pitch": [-5, 0, 5]}`` (product of the listed
      angles; axes not named stay at 0; may be combined with ``axes`` for the other axes), or
      ``{"views": [[10, -5, 0], [20, 10, 5]]}`` (explicit (roll, pitch, yaw) in degrees). Duplicate
      grid views are run once.
    * ``scenes``: scene names or paths (default: ``env_kwargs["scene"]`` or ``["tabletop"]``); every
      scene runs every seed.
    * ``seeds``: explicit episode seeds; or ``episodes`` (default 2) seeds ``seed, seed+1, ...``.
      Episode ``i`` of a scene uses seed ``seeds[i]``.
    * ``env_kwargs``: keyword arguments of the env (reconstructor, depth, gar, width, ...).
    * ``frames``: a frame folder (``docs/frames.md``) to sweep instead of simulated scenes: episode ``i`` is
      frame ``seeds[i]`` (default: every frame), the env is :class:`rotenv.frames_env.FrameRotationEnv` and
      ``env_kwargs`` are its settings; ``scenes`` is the folder.
    * ``workers`` / ``executor`` (``auto``: ``serial`` for 1 worker, else ``process``; or ``ray``) /
      ``ray_address``: how it runs; not part of the sweep's identity (a sweep may be resumed with others).
    """

    axes: tuple[str, ...] = AXES
    step_deg: float = 5.0
    episodes: int | None = None
    seed: int = 0
    max_rotation_deg: tuple[float, float, float] = (30.0, 20.0, 20.0)
    env_kwargs: dict = field(default_factory=dict)  # reconstructor, depth, gar, ... (rotenv env kwargs)
    scenes: tuple[str, ...] | None = None
    seeds: tuple[int, ...] | None = None
    grid: tuple[dict, ...] = ()
    workers: int = 1
    executor: str = "auto"
    ray_address: str | None = None
    frames: str | None = None

    def __post_init__(self) -> None:
        put = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731 (frozen)
        if self.frames is not None:
            if not isinstance(self.frames, (str, Path)):
                raise InvalidConfigError(f"frames must be the path of a frame folder, got {self.frames!r}")
            put("frames", str(self.frames))
            if self.scenes is not None and tuple(self.scenes) != (self.frames,):
                raise InvalidConfigError(f"a frames sweep runs the frame folder {self.frames}; scenes "
                                         f"{list(self.scenes)} cannot be given as well")
        axes = tuple(str(a) for a in _seq(self.axes, "axes"))
        bad = [a for a in axes if a not in AXES]
        if bad:
            raise InvalidConfigError(f"axes {list(axes)}: each must be one of {list(AXES)}")
        put("axes", axes)
        put("step_deg", _num(self.step_deg, "step_deg"))
        if not self.step_deg > 0:
            raise InvalidConfigError(f"step_deg must be > 0, got {self.step_deg:g}")
        mr = tuple(_num(x, "max_rotation_deg") for x in _seq(self.max_rotation_deg, "max_rotation_deg"))
        if len(mr) != 3 or not all(0 < x <= 90 for x in mr):
            raise InvalidConfigError(f"max_rotation_deg must be 3 values in (0, 90] for {AXES}, got {list(mr)}")
        put("max_rotation_deg", mr)
        put("seed", _int(self.seed, "seed"))
        if self.seed < 0:
            raise InvalidConfigError(f"seed must be >= 0 (a scene seed), got {self.seed}")
        if self.episodes is not None:
            put("episodes", _int(self.episodes, "episodes"))
            if self.episodes < 1:
                raise InvalidConfigError(f"episodes must be >= 1, got {self.episodes}")
        if self.seeds is not None:
            seeds = tuple(_int(s, "seeds") for s in _seq(self.seeds, "seeds"))
            if not seeds:
                raise InvalidConfigError("seeds is empty; give at least one seed (or leave it out and use episodes)")
            if len(set(seeds)) != len(seeds):
                raise InvalidConfigError(f"seeds {list(seeds)} has duplicates")
            if min(seeds) < 0:
                raise InvalidConfigError(f"seeds {list(seeds)}: scene seeds must be >= 0")
            if self.episodes is not None and self.episodes != len(seeds):
                raise InvalidConfigError(f"episodes={self.episodes} but {len(seeds)} seeds {list(seeds)}; give one "
                                         "of them (episodes = len(seeds))")
            if self.seed != 0:
                raise InvalidConfigError(f"seed={self.seed} and seeds {list(seeds)} both given; give one of them")
            put("seeds", seeds)
        if not isinstance(self.env_kwargs, Mapping):
            raise InvalidConfigError(f"env_kwargs must be a mapping, got {self.env_kwargs!r}")
        kw = dict(self.env_kwargs)
        allowed = _env_kwarg_names(self.frames is not None)
        unknown = sorted(set(kw) - set(allowed))
        if unknown:
            hint = " (max_rotation_deg is a top-level sweep setting)" if "max_rotation_deg" in unknown else ""
            raise InvalidConfigError(f"unknown env setting(s) {', '.join(map(repr, unknown))}{hint}; "
                                     f"allowed: {', '.join(sorted(allowed))}")
        if kw.get("control", "camera") != "camera":
            raise InvalidConfigError(f"a sweep drives the camera rotation: env control must be 'camera', got "
                                     f"{kw['control']!r} (replay arm trajectories with `rotenv replay`)")
        if self.scenes is not None:
            scenes = tuple(str(s) for s in _seq(self.scenes, "scenes"))
            if not scenes:
                raise InvalidConfigError("scenes is empty; give at least one scene name or path")
            if len(set(scenes)) != len(scenes):
                raise InvalidConfigError(f"scenes {list(scenes)} has duplicates")
            if "scene" in kw and (str(kw["scene"]),) != scenes:
                raise InvalidConfigError(f"env_kwargs scene={kw['scene']!r} disagrees with scenes {list(scenes)}; "
                                         "give the scenes in one place")
            put("scenes", scenes)
        put("env_kwargs", kw)
        put("grid", tuple(self._check_grid_entry(i, e) for i, e in enumerate(_seq(self.grid, "grid"))))
        if not self.axes and not self.grid:
            raise InvalidConfigError(f"nothing to sweep: axes is empty and there is no grid; give axes from "
                                     f"{list(AXES)} and/or grid entries")
        put("workers", _int(self.workers, "workers"))
        if self.workers < 1:
            raise InvalidConfigError(f"workers must be >= 1, got {self.workers}")
        if self.executor not in ("auto",) + EXECUTORS:
            raise InvalidConfigError(f"unknown executor {self.executor!r}; known executors: auto, "
                                     f"{', '.join(EXECUTORS)}")
        if self.ray_address is not None and not isinstance(self.ray_address, str):
            raise InvalidConfigError(f"ray_address must be a string like 'ray://host:10001' or 'auto', got "
                                     f"{self.ray_address!r}")
        self.views()  # angles within the bounds

    def _check_grid_entry(self, i: int, e) -> dict:
        where = f"grid[{i}]"
        if not isinstance(e, Mapping):
            raise InvalidConfigError(f"{where}: expected a table like {{roll = [-10, 10], pitch = [-5, 5]}}, got {e!r}")
        unknown = sorted(set(e) - set(GRID_KEYS))
        if unknown:
            raise InvalidConfigError(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}; allowed: "
                                     f"{', '.join(GRID_KEYS)}")
        out: dict[str, Any] = {}
        if "views" in e:
            if set(e) != {"views"}:
                raise InvalidConfigError(f"{where}: 'views' lists whole rotations; it cannot be combined with "
                                         f"{sorted(set(e) - {'views'})}")
            views = []
            for j, v in enumerate(_seq(e["views"], f"{where}.views")):
                v = tuple(_num(x, f"{where}.views[{j}]") for x in _seq(v, f"{where}.views[{j}]"))
                if len(v) != 3:
                    raise InvalidConfigError(f"{where}.views[{j}]: expected [roll, pitch, yaw] in degrees, got {list(v)}")
                views.append(v)
            if not views:
                raise InvalidConfigError(f"{where}.views is empty")
            return {"views": tuple(views)}
        if "axes" in e:
            axes = tuple(str(a) for a in _seq(e["axes"], f"{where}.axes"))
            if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
                raise InvalidConfigError(f"{where}.axes {list(axes)}: distinct axes from {list(AXES)}")
            out["axes"] = axes
        elif "step_deg" in e:
            raise InvalidConfigError(f"{where}: step_deg needs axes = [...] (the axes it steps over)")
        if "step_deg" in e:
            out["step_deg"] = _num(e["step_deg"], f"{where}.step_deg")
            if not out["step_deg"] > 0:
                raise InvalidConfigError(f"{where}.step_deg must be > 0, got {out['step_deg']:g}")
        for a in AXES:
            if a in e:
                if a in out.get("axes", ()):
                    raise InvalidConfigError(f"{where}: {a} is both in axes and listed; give it once")
                vals = e[a]
                vals = (vals,) if not hasattr(vals, "__iter__") or isinstance(vals, str) else vals
                vals = tuple(_num(x, f"{where}.{a}") for x in _seq(vals, f"{where}.{a}"))
                if not vals:
                    raise InvalidConfigError(f"{where}.{a} is empty")
                out[a] = vals
        if not out.get("axes") and not any(a in out for a in AXES):
            raise InvalidConfigError(f"{where}: give views = [[r, p, y], ...], axes = [...], or angle lists "
                                     f"for some of {list(AXES)}")
        return out

    # -- the plan
    @property
    def scene_list(self) -> tuple[str, ...]:
        if self.frames is not None:
            return (self.frames,)
        return self.scenes if self.scenes is not None else (str(self.env_kwargs.get("scene", "tabletop")),)

    @property
    def seed_list(self) -> tuple[int, ...]:
        if self.seeds is not None:
            return self.seeds
        if self.frames is not None and self.episodes is None:  # every frame of the folder
            from rotenv.io.frames import read_frame_folder

            return tuple(range(self.seed, len(read_frame_folder(self.frames))))
        return tuple(self.seed + i for i in range(2 if self.episodes is None else self.episodes))

    @property
    def resolved_executor(self) -> str:
        if self.executor == "auto":
            return "serial" if self.workers == 1 else "process"
        return self.executor

    def angles_deg(self, axis: str) -> np.ndarray:
        """Angles from -max to +max of the axis in ``step_deg`` steps, symmetric about and including 0."""
        return _angles_over(self.max_rotation_deg[AXES.index(axis)], self.step_deg)

    def _grid_views(self, i: int, e: dict) -> list[tuple[float, float, float]]:
        if "views" in e:
            return [tuple(v) for v in e["views"]]
        step = e.get("step_deg", self.step_deg)
        lists = []
        for k, a in enumerate(AXES):
            if a in e.get("axes", ()):
                lists.append(_angles_over(self.max_rotation_deg[k], step).tolist())
            else:
                lists.append(list(e.get(a, (0.0,))))
        return [(r, p, y) for r in lists[0] for p in lists[1] for y in lists[2]]

    def views(self) -> list[View]:
        """The views of one episode, in plan order: single-axis sweeps (in ``axes`` order), then the grid."""
        out = []
        for axis in self.axes:
            for a in self.angles_deg(axis):
                rpy = [0.0, 0.0, 0.0]
                rpy[AXES.index(axis)] = float(a)
                out.append(View(axis, tuple(rpy), float(a)))
        seen = set()
        lim = np.asarray(self.max_rotation_deg)
        for i, e in enumerate(self.grid):
            for rpy in self._grid_views(i, e):
                rpy = tuple(float(x) for x in rpy)
                if np.any(np.abs(rpy) > lim + 1e-9):
                    raise InvalidConfigError(f"grid[{i}]: view {view_label(rpy)} is outside max_rotation_deg "
                                             f"+-{list(self.max_rotation_deg)} for {list(AXES)}; widen max_rotation_deg")
                lab = view_label(rpy)
                if lab in seen:
                    continue
                seen.add(lab)
                ang = so3.angle_deg(rot_from_action(np.radians(rpy)))
                out.append(View("grid", rpy, round(ang, 9)))
        return out

    def plan(self) -> list[tuple[str, int, int, View]]:
        """Every view of the sweep, ``(scene, episode, seed, view)``, in the order records are sorted."""
        views = self.views()
        return [(sc, ep, seed, v) for sc in self.scene_list for ep, seed in enumerate(self.seed_list) for v in views]

    # -- config files
    def to_dict(self) -> dict:
        """The config in the file schema (what :meth:`from_dict` / :meth:`from_file` read), JSON-ready."""
        d = json.loads(json.dumps(asdict(self), default=list))
        d["env"] = {k: v for k, v in d.pop("env_kwargs").items() if k != "scene"}
        d["scenes"] = list(self.scene_list)
        if self.frames is not None:
            d.pop("scenes")
        return {k: v for k, v in d.items() if v is not None}

    def identity(self) -> dict:
        """What the sweep computes (its records): a resumed sweep must have the same identity."""
        d = self.to_dict()
        for k in RUN_FIELDS:
            d.pop(k, None)
        for k in ("episodes", "seed"):  # as seeds
            d.pop(k, None)
        d["seeds"] = list(self.seed_list)
        return d

    @classmethod
    def allowed_keys(cls) -> list[str]:
        return sorted([f.name for f in fields(cls) if f.name != "env_kwargs"] + ["env"])

    @classmethod
    def from_dict(cls, data: Mapping, overrides: Mapping | None = None, source: str = "sweep config") -> "SweepConfig":
        """A config from a mapping in the file schema (top-level fields, ``env`` table of env kwargs).
        ``overrides`` (same schema) replace top-level keys and are merged into ``env``."""
        if not isinstance(data, Mapping):
            raise InvalidConfigError(f"{source}: expected a table of settings at the top level, got {type(data).__name__}")
        data = dict(data)
        if overrides:
            ov = dict(overrides)
            # explicit seeds and a count + first seed are two spellings of one setting: an override of
            # either replaces the file's, whichever spelling the file used
            if "seeds" in ov:
                data.pop("episodes", None), data.pop("seed", None)
            elif "episodes" in ov or "seed" in ov:
                data.pop("seeds", None)
            if "env" in ov:
                data["env"] = {**dict(data.get("env") or {}), **dict(ov.pop("env"))}
            data.update(ov)
        allowed = cls.allowed_keys()
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            hint = (" (env settings go in the [env] table)"
                if set(unknown) & set(_env_kwarg_names(data.get("frames") is not None)) else "")
            raise InvalidConfigError(f"{source}: unknown key(s) {', '.join(map(repr, unknown))}{hint}; allowed: "
                                     f"{', '.join(allowed)}")
        env = data.pop("env", None) or {}
        if not isinstance(env, Mapping):
            raise InvalidConfigError(f"{source}: env must be a table of env settings, got {env!r}")
        if "scene" in env:
            raise InvalidConfigError(f"{source}: give scenes = [...] at the top level, not env.scene")
        try:
            return cls(env_kwargs=dict(env), **data)
        except InvalidConfigError as e:
            raise InvalidConfigError(f"{source}: {e}") from None

    @classmethod
    def from_file(cls, path: str | Path, overrides: Mapping | None = None) -> "SweepConfig":
        """Read a TOML (``.toml``), YAML (``.yaml`` / ``.yml``, needs pyyaml) or JSON config file."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"sweep config file {path} not found")
        suffix = path.suffix.lower()
        text = path.read_text()
        if suffix == ".toml":
            import tomllib

            try:
                data = tomllib.loads(text)
            except tomllib.TOMLDecodeError as e:
                raise InvalidConfigError(f"{path}: not valid TOML: {e}") from None
        elif suffix in (".yaml", ".yml"):
            try:
                import yaml
            except ImportError:
                raise InvalidConfigError(f"{path}: reading YAML needs pyyaml, which is not installed: "
                                         "pip install pyyaml (or write the config as TOML)") from None
            try:
                data = yaml.safe_load(text)
            except yaml.YAMLError as e:
                raise InvalidConfigError(f"{path}: not valid YAML: {e}") from None
        elif suffix == ".json":
            try:
                data = json.loads(text)
            except json.JSONDecodeError as e:
                raise InvalidConfigError(f"{path}: not valid JSON: {e}") from None
        else:
            raise InvalidConfigError(f"{path}: unknown config format {suffix!r}; expected .toml, .yaml, .yml or .json")
        return cls.from_dict(data if data is not None else {}, overrides, source=str(path))


# -- records
def _context(cfg: SweepConfig, scene: str, episode: int, seed: int, view: View) -> dict:
    kw = cfg.env_kwargs
    r, p, y = view.rpy_deg
    return {"scene": scene, "episode": episode, "seed": seed, "axis": view.axis, "view": view.label,
            "angle_deg": float(view.angle_deg), "roll_deg": r, "pitch_deg": p, "yaw_deg": y,
            "reconstructor": kw.get("reconstructor", "geometric"),
            "reconstructor_kwargs": json.dumps(kw.get("reconstructor_kwargs", {}) or {}, sort_keys=True),
            "depth": kw.get("depth", "gt"), "gar": bool(kw.get("gar", True)), "gravity": kw.get("gravity", "gt"),
            "pose_stage": str(kw.get("pose_stage") or "")}


def _key(scene, episode, axis, view) -> tuple[str, str, str, str]:
    return (str(scene), str(int(episode)), str(axis), str(view))


_WORKER_ENVS: dict = {}  # per process: one env per (scene, settings), reused across its episodes


def _make_env(cfg: SweepConfig, scene: str):
    import gymnasium as gym

    import rotenv

    kw = {k: v for k, v in cfg.env_kwargs.items() if k != "scene"}
    if cfg.frames is not None:
        from rotenv.frames_env import FrameRotationEnv

        return FrameRotationEnv(cfg.frames, max_rotation_deg=cfg.max_rotation_deg, record_timings=True, **kw)
    return gym.make(rotenv.ENV_ID, scene=scene, max_rotation_deg=cfg.max_rotation_deg, record_timings=True,
                    **kw).unwrapped


def run_episode(task: EpisodeTask, emit: Callable, envs: dict | None = None) -> None:
    """The unit of work: reset on the episode's seed, run its views, ``emit((key, rows))`` per view."""
    envs = _WORKER_ENVS if envs is None else envs
    cfg = task.cfg
    ek = (task.scene, json.dumps(cfg.env_kwargs, sort_keys=True, default=str), cfg.max_rotation_deg)
    env = envs.get(ek)
    if env is None:
        env = envs[ek] = _make_env(cfg, task.scene)
    # a frames sweep: episode seed k is frame k of the folder
    env.reset(seed=task.seed, options={"frame": task.seed} if cfg.frames is not None else None)
    for v in task.views:
        _, _, _, _, info = env.step(np.radians(np.asarray(v.rpy_deg, dtype=np.float64)))
        rows = rows_from_info(info, _context(cfg, task.scene, task.episode, task.seed, v))
        emit((_key(task.scene, task.episode, v.axis, v.label), rows))


# -- the journal of finished views (resume)
def _sorted_records(df, plan_keys: dict):
    if not len(df):
        return df
    keys = [_key(*k) for k in df[list(KEY_COLUMNS)].itertuples(index=False)]
    order = np.array([plan_keys.get(k, len(plan_keys)) for k in keys])
    return df.iloc[np.argsort(order, kind="stable")].reset_index(drop=True)


def _write_reports(df, out: Path, cfg: SweepConfig) -> tuple[Path, Path | None]:
    from rotenv.report import _md, plot_icp_c, write_summary

    title = "rotenv sweep: " + ", ".join(f"{k}={v}" for k, v in cfg.env_kwargs.items() if k != "scene")
    if len(cfg.scene_list) > 1 or cfg.scene_list != ("tabletop",):
        title += f" (scenes: {', '.join(cfg.scene_list)})"
    single = df[df["axis"].isin(AXES)] if len(df) else df
    summary, plot = out / "summary.md", None
    if len(single):
        summary = write_summary(single, out, title=title)
        plot = plot_icp_c(single, out)
    else:
        summary.write_text(f"# {title}\n\nNo single-axis views in this sweep.\n")
    grid = df[df["axis"] == "grid"] if len(df) else df
    if len(grid):
        v = grid[grid["valid"]]
        cols = [c for c in ("icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift") if c in v]
        tab = v.groupby("view", sort=False)[cols].median()
        tab.insert(0, "angle_deg", grid.groupby("view", sort=False)["angle_deg"].first())
        tab["valid_pairs"] = v.groupby("view", sort=False).size()
        tab = tab.reindex(grid["view"].unique())
        tab["valid_pairs"] = tab["valid_pairs"].fillna(0).astype(int)
        tab.reset_index().to_csv(out / "grid_table.csv", index=False)
        with summary.open("a") as f:
            f.write("\n## Combined rotations (grid; medians over valid object pairs)\n\n"
                    + _md(tab.reset_index()) + "\n")
    return summary, plot


def _check_same_sweep(cfg: SweepConfig, out: Path, cfg_path: Path) -> None:
    """A folder that holds a sweep (``config.json``) may only be resumed with the same configuration."""
    if not cfg_path.exists():
        return
    old_dict = json.loads(cfg_path.read_text())
    try:
        old = SweepConfig.from_dict(old_dict, source=str(cfg_path)).identity()
    except (InvalidConfigError, TypeError):
        old = old_dict
    if old != cfg.identity():
        raise InvalidConfigError(f"{out} holds a sweep with a different configuration ({cfg_path}); "
                                 f"use another --out or delete it. Existing: {old}; requested: {cfg.identity()}")


def _checked_envs(cfg: SweepConfig, executor: str) -> dict:
    """Build each scene's env here, in this process, so a bad env setting or scene is one clear error (not
    one per worker). Serial runs keep the envs (keyed as :func:`run_episode` looks them up); others close them."""
    envs: dict = {}
    try:
        for sc in cfg.scene_list:
            env = _make_env(cfg, sc)
            if cfg.frames is not None:  # a frames sweep: every seed must be a frame of the folder, checked now
                n = len(env.folder)
                bad = [k for k in cfg.seed_list if not 0 <= k < n]
                if bad:
                    env.close()
                    raise InvalidConfigError(f"frames sweep: seed(s) {bad[:5]} are not frames of {cfg.frames}, "
                                             f"which has {n} (frame indices 0..{n - 1}); check --seeds / "
                                             "--episodes / --seed")
            if executor == "serial":
                envs[(sc, json.dumps(cfg.env_kwargs, sort_keys=True, default=str), cfg.max_rotation_deg)] = env
            else:
                env.close()
    except BaseException:
        for env in envs.values():
            env.close()
        raise
    return envs


def run_sweep(cfg: SweepConfig, out_dir: str | Path, progress: bool = True, *, max_views: int | None = None) -> dict:
    """Run (or resume) the sweep into ``out_dir``; returns the paths written.

    ``max_views``: run at most this many of the views still to do (in plan order), then write the results
    so far; a later call resumes. The run uses ``cfg.workers`` / ``cfg.executor`` / ``cfg.ray_address``.
    """
    out = check_output_dir(out_dir)
    cfg_path = out / "config.json"
    _check_same_sweep(cfg, out, cfg_path)
    executor = cfg.resolved_executor
    # every check before anything is written: a bad setting leaves no folder behind
    if executor == "ray":
        import_ray()  # Ray installed?
    envs = _checked_envs(cfg, executor)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not cfg_path.exists():
            write_json(cfg_path, cfg.to_dict())
        writer_csv = out / "records.csv"
        journal = Journal(out, writer_csv, KEY_COLUMNS, _key)
        done = journal.recover()
        writer = RecordWriter(out)
        plan = cfg.plan()
        plan_keys = {_key(sc, ep, v.axis, v.label): i for i, (sc, ep, _, v) in enumerate(plan)}
        todo = [p for p in plan if _key(p[0], p[1], p[3].axis, p[3].label) not in done]
        if max_views is not None:
            todo = todo[: max(0, int(max_views))]
        tasks: list[EpisodeTask] = []
        for sc, ep, seed, v in todo:
            if tasks and (tasks[-1].scene, tasks[-1].episode) == (sc, ep):
                tasks[-1] = EpisodeTask(cfg, sc, ep, seed, tasks[-1].views + (v,))
            else:
                tasks.append(EpisodeTask(cfg, sc, ep, seed, (v,)))
        n_done = sum(k in done for k in plan_keys)
        bar = tqdm(total=len(plan), initial=n_done, desc="sweep", unit="view", disable=not progress,
                   dynamic_ncols=True, smoothing=0.1)
        bar.set_postfix_str(f"{executor}, {cfg.workers} worker(s)" if executor != "serial" else "serial")

        def on_item(task: EpisodeTask, item) -> None:
            key, rows = item
            writer.append(rows)
            # a view whose objects failed in transit (a model server down, a timeout) is run again on resume
            if any(is_transport_error(r["error"]) for r in rows):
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
    df = _sorted_records(df, plan_keys)
    df.to_parquet(writer.parquet_path, index=False)
    summary, plot = _write_reports(df, out, cfg)
    paths = {"records_csv": writer.csv_path, "records_parquet": writer.parquet_path, "summary": summary,
             "plot": plot, "config": cfg_path, "journal": journal.path}
    if (out / "grid_table.csv").exists() and cfg.grid:
        paths["grid_table"] = out / "grid_table.csv"
    return {k: v for k, v in paths.items() if v is not None}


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


__all__ = ["SweepConfig", "View", "EpisodeTask", "Journal", "run_sweep", "run_episode", "view_label",
           "records_equal", "KEY_COLUMNS", "TIMING_COLUMNS"]

