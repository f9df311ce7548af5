"""The study's evaluation on rotenv's own scenes: every pipeline the study compares that exists today, one
sweep each, pooled into the study-style report (Tables I-III, PDE triple, Figs. 5-6).

Pipelines: reconstructor (``geometric``, ``prior_bias`` alpha 0.5) x stage (one-stage, two-stage with the
``icp`` pose stage) x depth (``gt``, ``sensor``); GAR runs in every sweep, so each pipeline also yields its
``-GAR`` variant. MDE-side metrics are on everywhere, so Table I shows the ground-truth floor next to the
sensor model.
"""
from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.camera import AXES
from rotenv.errors import InvalidConfigError
from rotenv.report import write_study_report
from rotenv.results import check_output_dir, load_records

RECONSTRUCTORS = (("geometric", {}), ("prior_bias", {"alpha": 0.5}))
POSE_STAGES = (None, "icp")
DEPTHS = ("gt", "sensor")


@dataclass(frozen=True)
class StudyConfig:
    episodes: int = 1
    step_deg: float = 10.0
    seed: int = 0
    width: int = 640
    height: int = 480
    num_objects: int | None = None
    env_kwargs: dict = field(default_factory=dict)  # extra env kwargs for every pipeline

    def __post_init__(self) -> None:
        if self.episodes < 1 or not self.step_deg > 0:
            raise InvalidConfigError(f"study needs episodes >= 1 and step_deg > 0, got {self.episodes}, {self.step_deg}")
        # the study's sweeps keep SweepConfig's default bounds
        bounds = dict(zip(AXES, SweepConfig.__dataclass_fields__["max_rotation_deg"].default))
        short = [f"{ax} (+-{b:g})" for ax, b in bounds.items() if self.step_deg > b]
        if short:
            warnings.warn(f"study step_deg {self.step_deg:g} is larger than the bound of {', '.join(short)}: "
                          "those axes get the reference view only", stacklevel=3)

    def pipelines(self) -> list[tuple[str, dict]]:
        """(folder name, env kwargs) of each pipeline."""
        out = []
        for (rec, kw), stage, depth in itertools.product(RECONSTRUCTORS, POSE_STAGES, DEPTHS):
            name = f"{depth}-{rec}" + ("-icp" if stage else "")
            env_kw = {"reconstructor": rec, "reconstructor_kwargs": kw, "depth": depth, "gar": True,
                      "mde_metrics": True, "width": self.width, "height": self.height, **self.env_kwargs}
            if stage:
                env_kw["pose_stage"] = stage
            if self.num_objects is not None:
                env_kw["num_objects"] = self.num_objects
            out.append((name, env_kw))
        return out


def run_study(cfg: StudyConfig, out_dir: str | Path, progress: bool = True) -> dict:
    """Run (or resume) every pipeline's sweep under ``out_dir/<pipeline>/`` and write the pooled report."""
    import pandas as pd

    out = check_output_dir(out_dir)
    for name, _ in cfg.pipelines():
        check_output_dir(out / name)
    out.mkdir(parents=True, exist_ok=True)
    frames = []
    plan = cfg.pipelines()
    for k, (name, env_kw) in enumerate(plan, 1):
        if progress:
            print(f"[study {k}/{len(plan)}] {name}", flush=True)
        sweep = SweepConfig(step_deg=cfg.step_deg, episodes=cfg.episodes, seed=cfg.seed, env_kwargs=env_kw)
        run_sweep(sweep, out / name, progress=progress)
        frames.append(load_records(out / name))
    paths = write_study_report(pd.concat(frames, ignore_index=True), out,
                               title=f"rotenv study: {len(plan)} pipelines, {cfg.episodes} scene(s), "
                                     f"{cfg.step_deg:g} deg steps")
    return paths
