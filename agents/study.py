"""The study's evaluation on rotenv's own scenes: every pipeline the study compares that exists today, one
sweep each, pooled into the study-style report (Tables I-III, PDE triple, Figs. 5-6).

Pipelines, each one-stage and two-stage (the ``icp`` pose stage):

* ``geometric`` and ``prior_bias`` (alpha 0.5) on depth ``gt`` and ``sensor``;
* ``learned`` (rotenv's reconstructor trained on upright views) on depth ``gt`` and ``learned`` (its monocular
  depth network): the study's GTdep / MDE-dep comparison with learned models;
* ``learned`` with ``weights="augmented"`` (trained on the action box's rotations) on the same two depths.

GAR runs in every sweep, so each pipeline also yields its ``-GAR`` variant. MDE-side metrics are on
everywhere, so Table I shows the ground-truth floor next to the sensor model and the depth network. The
report adds the findings table (:mod:`rotenv.reporting.findings`) and the upright- vs augmented-training comparison.
"""
from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from rotenv.agents.sweep import SweepConfig, run_sweep
from rotenv.camera import AXES
from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.reporting.report import write_study_report
from rotenv.io.records import check_output_dir, load_records

#: (reconstructor, its kwargs, the depth sources it runs on)
PIPELINE_FAMILIES = (("geometric", {}, ("gt", "sensor")), ("prior_bias", {"alpha": 0.5}, ("gt", "sensor")),
                     ("learned", {}, ("gt", "learned")), ("learned", {"weights": "augmented"}, ("gt", "learned")))
POSE_STAGES = (None, "icp")
SUITES = ("study", "demo")


@dataclass(frozen=True)
class StudyConfig:
    episodes: int = 1
    step_deg: float = 10.0
    seed: int = 0
    width: int = 640
    height: int = 480
    num_objects: int | None = None
    env_kwargs: dict = field(default_factory=dict)  # extra env kwargs for every pipeline
    #: "study": every pipeline; "demo": one-stage GTdep-geometric, GTdep-learned and LEARNEDdep-learned
    suite: str = "study"

    def __post_init__(self) -> None:
        if self.suite not in SUITES:
            raise UnknownNameError("study suite", self.suite, SUITES)
        if self.episodes < 1 or not self.step_deg > 0:
            raise InvalidConfigError(f"study needs episodes >= 1 and step_deg > 0, got {self.episodes}, {self.step_deg}")
        # the study's sweeps keep SweepConfig's default bounds
        bounds = dict(zip(AXES, SweepConfig.__dataclass_fields__["max_rotation_deg"].default))
        short = [f"{ax} (+-{b:g})" for ax, b in bounds.items() if self.step_deg > b]
        if short:
            warnings.warn(f"study step_deg {self.step_deg:g} is larger than the bound of {', '.join(short)}: "
                          "those axes get the reference view only", stacklevel=3)

    def pipelines(self) -> list[tuple[str, dict]]:
        """(folder name, env kwargs) of each pipeline of :attr:`suite`."""
        plan = [(rec, kw, depth, stage) for (rec, kw, depths), stage in itertools.product(PIPELINE_FAMILIES, POSE_STAGES)
                for depth in depths]
        if self.suite == "demo":
            plan = [p for p in plan if p[3] is None and (p[:2] == ("geometric", {}) and p[2] == "gt"
                                                         or p[:2] == ("learned", {}))]
        out = []
        for rec, kw, depth, stage in plan:
            tag = f"-{kw['weights']}" if "weights" in kw else ""
            name = f"{depth}-{rec}{tag}" + ("-icp" if stage else "")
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
            print(f"[{cfg.suite} {k}/{len(plan)}] {name}", flush=True)
        sweep = SweepConfig(step_deg=cfg.step_deg, episodes=cfg.episodes, seed=cfg.seed, env_kwargs=env_kw)
        run_sweep(sweep, out / name, progress=progress)
        frames.append(load_records(out / name))
    paths = write_study_report(pd.concat(frames, ignore_index=True), out,
                               title=f"rotenv {cfg.suite}: {len(plan)} pipelines, {cfg.episodes} scene(s), "
                                     f"{cfg.step_deg:g} deg steps")
    if cfg.suite == "demo":  # the README's caption of the demo figure, from the numbers this run measured
        paths["caption"] = out / "caption.md"
        paths["caption"].write_text(demo_caption(pd.read_csv(paths["table2_layout"]), cfg.episodes) + "\n")
    return paths


def demo_caption(table2, episodes: int = 2) -> str:
    """The caption of the demo figure (README), with the ICP-C medians of ``table2`` (``table2_layout.csv``
    of ``rotenv demo``): the README states these numbers, and a test holds it to the demo's table."""
    icp = dict(zip(table2["pipeline"], table2["rot_icp_c_deg"]))
    return (f"*From `make demo` ({episodes} scenes, medians over rotated views): the reconstructor trained on upright "
            "views (orange) fails like the hand rule (blue): its layout follows the image, so ICP-C grows with the "
            f"angle ({icp['GTdep-learned']:.1f} deg); GAR pulls it back to {icp['GTdep-learned-GAR']:.1f} deg. On its "
            f"own monocular depth (green) it is worse ({icp['LEARNEDdep-learned']:.1f} deg) and GAR helps less "
            f"({icp['LEARNEDdep-learned-GAR']:.1f} deg).*")
