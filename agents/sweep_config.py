"""What a sweep computes: :class:`SweepConfig` (axes, step, grid of combined rotations, scenes, seeds, the env's
settings; how it runs), its plan of :class:`View` s, and config files (TOML, YAML, JSON; see
``docs/sweep_config_example.toml``).

A view's label is its rotation as text, e.g. ``roll=+10,pitch=-5,yaw=+0`` (degrees; applied as
``Rot = Rz(roll) Rx(pitch) Ry(yaw)``, see :mod:`rotenv.camera`).
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from rotenv import so3
from rotenv.agents.executors import EXECUTORS
from rotenv.camera import AXES, rot_from_action
from rotenv.config import check_int, check_list, check_number, prefixed
from rotenv.errors import InvalidConfigError


GRID_KEYS = ("axes", "step_deg", "roll", "pitch", "yaw", "views")


#: fields of SweepConfig that say how the sweep runs, not what it computes (not part of its identity)
RUN_FIELDS = ("workers", "executor", "ray_address")


#: env kwargs the sweep sets itself
_ENV_KWARGS_OWNED = ("max_rotation_deg", "record_timings", "render_mode", "render_view", "scene_dir")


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


def _env_kwarg_names(frames: bool = False) -> list[str]:
    """The env settings a sweep passes on: the Franka env's, or the frames env's for ``frames=...`` sweeps."""
    from rotenv.envs.frames import FRAMES_KWARGS
    from rotenv.envs.franka import FRANKA_KWARGS
    from rotenv.envs.settings import SETTINGS

    names = (FRAMES_KWARGS if frames else FRANKA_KWARGS) + SETTINGS
    return [n for n in names if n not in _ENV_KWARGS_OWNED + ("frames",)]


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
      frame ``seeds[i]`` (default: every frame), the env is ``rotenv/RecordedFrames-v0`` and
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
        axes = tuple(str(a) for a in check_list(self.axes, "axes"))
        bad = [a for a in axes if a not in AXES]
        if bad:
            raise InvalidConfigError(f"axes {list(axes)}: each must be one of {list(AXES)}")
        put("axes", axes)
        put("step_deg", check_number(self.step_deg, "step_deg"))
        if not self.step_deg > 0:
            raise InvalidConfigError(f"step_deg must be > 0, got {self.step_deg:g}")
        mr = tuple(check_number(x, "max_rotation_deg") for x in check_list(self.max_rotation_deg, "max_rotation_deg"))
        if len(mr) != 3 or not all(0 < x <= 90 for x in mr):
            raise InvalidConfigError(f"max_rotation_deg must be 3 values in (0, 90] for {AXES}, got {list(mr)}")
        put("max_rotation_deg", mr)
        put("seed", check_int(self.seed, "seed"))
        if self.seed < 0:
            raise InvalidConfigError(f"seed must be >= 0 (a scene seed), got {self.seed}")
        if self.episodes is not None:
            put("episodes", check_int(self.episodes, "episodes"))
            if self.episodes < 1:
                raise InvalidConfigError(f"episodes must be >= 1, got {self.episodes}")
        if self.seeds is not None:
            seeds = tuple(check_int(s, "seeds") for s in check_list(self.seeds, "seeds"))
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
            scenes = tuple(str(s) for s in check_list(self.scenes, "scenes"))
            if not scenes:
                raise InvalidConfigError("scenes is empty; give at least one scene name or path")
            if len(set(scenes)) != len(scenes):
                raise InvalidConfigError(f"scenes {list(scenes)} has duplicates")
            if "scene" in kw and (str(kw["scene"]),) != scenes:
                raise InvalidConfigError(f"env_kwargs scene={kw['scene']!r} disagrees with scenes {list(scenes)}; "
                                         "give the scenes in one place")
            put("scenes", scenes)
        put("env_kwargs", kw)
        put("grid", tuple(self._check_grid_entry(i, e) for i, e in enumerate(check_list(self.grid, "grid"))))
        if not self.axes and not self.grid:
            raise InvalidConfigError(f"nothing to sweep: axes is empty and there is no grid; give axes from "
                                     f"{list(AXES)} and/or grid entries")
        put("workers", check_int(self.workers, "workers"))
        if self.workers < 1:
            raise InvalidConfigError(f"workers must be >= 1, got {self.workers}")
        if self.executor not in ("auto", *EXECUTORS):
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
            for j, v in enumerate(check_list(e["views"], f"{where}.views")):
                v = tuple(check_number(x, f"{where}.views[{j}]") for x in check_list(v, f"{where}.views[{j}]"))
                if len(v) != 3:
                    raise InvalidConfigError(f"{where}.views[{j}]: expected [roll, pitch, yaw] in degrees, got {list(v)}")
                views.append(v)
            if not views:
                raise InvalidConfigError(f"{where}.views is empty")
            return {"views": tuple(views)}
        if "axes" in e:
            axes = tuple(str(a) for a in check_list(e["axes"], f"{where}.axes"))
            if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
                raise InvalidConfigError(f"{where}.axes {list(axes)}: distinct axes from {list(AXES)}")
            out["axes"] = axes
        elif "step_deg" in e:
            raise InvalidConfigError(f"{where}: step_deg needs axes = [...] (the axes it steps over)")
        if "step_deg" in e:
            out["step_deg"] = check_number(e["step_deg"], f"{where}.step_deg")
            if not out["step_deg"] > 0:
                raise InvalidConfigError(f"{where}.step_deg must be > 0, got {out['step_deg']:g}")
        for a in AXES:
            if a in e:
                if a in out.get("axes", ()):
                    raise InvalidConfigError(f"{where}: {a} is both in axes and listed; give it once")
                vals = e[a]
                vals = (vals,) if not hasattr(vals, "__iter__") or isinstance(vals, str) else vals
                vals = tuple(check_number(x, f"{where}.{a}") for x in check_list(vals, f"{where}.{a}"))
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

    def env_spec(self, scene: str) -> tuple[str, dict]:
        """``(Gymnasium id, kwargs)`` of the env that runs ``scene``: the Franka env on the scene, or for a
        frames sweep the frames env on its folder; with the sweep's env settings and action bounds."""
        import rotenv

        kw = {k: v for k, v in self.env_kwargs.items() if k != "scene"}
        if self.frames is not None:
            return rotenv.FRAMES_ENV_ID, dict(frames=self.frames, max_rotation_deg=self.max_rotation_deg, **kw)
        return rotenv.ENV_ID, dict(scene=scene, max_rotation_deg=self.max_rotation_deg, **kw)

    def reset_options(self, seed: int) -> dict | None:
        """``reset``'s options for an episode: in a frames sweep, episode seed k is frame k of the folder."""
        return {"frame": int(seed)} if self.frames is not None else None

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
        data.pop("served", None)  # a sweep's config.json records what its servers served: not a setting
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
            raise prefixed(e, source) from None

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


__all__ = ["GRID_KEYS", "RUN_FIELDS", "SweepConfig", "View", "view_label"]
