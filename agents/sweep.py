"""Scripted roll/pitch/yaw sweeps: each axis swept over its action bounds in fixed steps, per episode.

Rows go to ``records.csv`` as each step finishes (and ``records.parquet`` at the end); a rerun into the same
folder with the same configuration skips the steps already recorded, so a killed sweep resumes.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

import rotenv
from rotenv.camera import AXES
from rotenv.errors import InvalidConfigError
from rotenv.report import plot_icp_c, write_summary
from rotenv.results import RecordWriter, rows_from_info, write_json

KEY_COLUMNS = ("episode", "axis", "angle_deg")


@dataclass(frozen=True)
class SweepConfig:
    axes: tuple[str, ...] = AXES
    step_deg: float = 5.0
    episodes: int = 2
    seed: int = 0
    max_rotation_deg: tuple[float, float, float] = (30.0, 20.0, 20.0)
    env_kwargs: dict = field(default_factory=dict)  # reconstructor, depth, gar, ... (rotenv env kwargs)

    def __post_init__(self) -> None:
        bad = [a for a in self.axes if a not in AXES]
        if bad or not self.axes:
            raise InvalidConfigError(f"axes {list(self.axes)}: each must be one of {list(AXES)}")
        if not self.step_deg > 0:
            raise InvalidConfigError(f"step_deg must be > 0, got {self.step_deg}")
        if self.episodes < 1:
            raise InvalidConfigError(f"episodes must be >= 1, got {self.episodes}")

    def angles_deg(self, axis: str) -> np.ndarray:
        """Angles from -max to +max of the axis in ``step_deg`` steps, symmetric about and including 0."""
        lim = self.max_rotation_deg[AXES.index(axis)]
        k = int(np.floor(lim / self.step_deg + 1e-9))
        return np.arange(-k, k + 1) * self.step_deg


def _context(cfg: SweepConfig, episode: int, seed: int, axis: str, angle: float) -> dict:
    kw = cfg.env_kwargs
    action = np.zeros(3)
    action[AXES.index(axis)] = angle
    return {"episode": episode, "seed": seed, "axis": axis, "angle_deg": float(angle),
            "roll_deg": action[0], "pitch_deg": action[1], "yaw_deg": action[2],
            "scene": kw.get("scene", "tabletop"), "reconstructor": kw.get("reconstructor", "geometric"),
            "reconstructor_kwargs": json.dumps(kw.get("reconstructor_kwargs", {}) or {}, sort_keys=True),
            "depth": kw.get("depth", "gt"), "gar": bool(kw.get("gar", True))}


def run_sweep(cfg: SweepConfig, out_dir: str | Path, progress: bool = True) -> dict:
    """Run (or resume) the sweep into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "config.json"
    cfg_dict = json.loads(json.dumps(asdict(cfg), default=list))
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        if old != cfg_dict:
            raise InvalidConfigError(f"{out} holds a sweep with a different configuration ({cfg_path}); "
                                     f"use another --out or delete it. Existing: {old}; requested: {cfg_dict}")
    else:
        write_json(cfg_path, cfg_dict)
    writer = RecordWriter(out)
    done = writer.done_keys(KEY_COLUMNS)
    plan = [(ep, ax, float(a)) for ep in range(cfg.episodes) for ax in cfg.axes for a in cfg.angles_deg(ax)]
    todo = [p for p in plan if (str(p[0]), p[1], str(p[2])) not in done]
    env = gym.make(rotenv.ENV_ID, max_rotation_deg=cfg.max_rotation_deg, record_timings=True,
                   **cfg.env_kwargs).unwrapped
    bar = tqdm(total=len(plan), initial=len(plan) - len(todo), desc="sweep", unit="view", disable=not progress,
               dynamic_ncols=True)
    current_ep = None
    try:
        for ep, axis, angle in todo:
            seed = cfg.seed + ep
            if ep != current_ep:
                env.reset(seed=seed)
                current_ep = ep
            action = np.zeros(3)
            action[AXES.index(axis)] = np.radians(angle)
            _, _, _, _, info = env.step(action)
            writer.append(rows_from_info(info, _context(cfg, ep, seed, axis, angle)))
            bar.set_postfix(ep=ep, axis=axis, angle=f"{angle:+.0f}")
            bar.update(1)
    finally:
        bar.close()
        env.close()
    df = writer.close()
    summary = write_summary(df, out, title="rotenv sweep: " + ", ".join(f"{k}={v}" for k, v in cfg.env_kwargs.items()))
    plot = plot_icp_c(df, out)
    return {"records_csv": writer.csv_path, "records_parquet": writer.parquet_path, "summary": summary,
            "plot": plot, "config": cfg_path}
