"""``rotenv benchmark``: run the protocol ``rotenv-bench/1`` (:mod:`rotenv.agents.benchmark_protocol`) for one
pipeline and write its score card.

The run is a sweep (:func:`rotenv.agents.sweep.run_sweep` on :meth:`BenchProtocol.sweep_config`, so it is
resumable and runs on any number of workers) whose records carry BOP's pose errors
(:mod:`rotenv.agents.benchmark_pose`), then a seeded fixed-budget worst-case search
(:mod:`rotenv.agents.search`) on the protocol's first scene. Into ``out_dir``:

* ``sweep/``: the sweep (``config.json``, ``records.parquet``, ...); ``search/``: the search (``worst.json``);
* ``card.json`` (schema ``rotenv-card/1``, ``docs/benchmark.md``), ``card.md`` and ``card.png``.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from rotenv.agents.benchmark_card import CARD_SCHEMA, card_figures
from rotenv.agents.benchmark_pose import POSE_COLUMNS, pose_error_columns
from rotenv.agents.benchmark_protocol import BenchProtocol
from rotenv.errors import InvalidConfigError
from rotenv.io.records import check_output_dir, load_records, write_json

#: the worst-case search: evaluations, optimiser seed, the metric it maximises (mean ICP-C over valid objects)
SEARCH_BUDGET = 16
SEARCH_SEED = 0
SEARCH_METRIC = "icp_c_deg"

#: the pipeline settings a card names (its identity besides the protocol)
PIPELINE_KEYS = ("reconstructor", "reconstructor_kwargs", "depth", "depth_kwargs", "pose_stage", "pose_stage_kwargs",
                 "gar", "gar_kwargs", "gravity", "gravity_kwargs")


@dataclass(frozen=True)
class BenchmarkRun:
    """One card's run: the protocol, the pipeline (env settings: components and their options), how it runs."""

    protocol: BenchProtocol
    pipeline: dict
    workers: int = 1
    search_budget: int = SEARCH_BUDGET
    label: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.pipeline, dict):
            raise InvalidConfigError(f"pipeline must be a mapping of env settings, got {self.pipeline!r}")
        self.protocol.sweep_config(self.pipeline)  # every setting checked before anything runs

    @property
    def name(self) -> str:
        """The card's label: given, or the components and their non-default options."""
        if self.label:
            return self.label
        p = self.pipeline
        parts = [f"{p.get('depth', 'gt')} depth", str(p.get("reconstructor", "geometric"))]
        if p.get("reconstructor_kwargs"):
            parts[-1] += " " + json.dumps(p["reconstructor_kwargs"], sort_keys=True)
        if p.get("depth_kwargs"):
            parts[0] += " " + json.dumps(p["depth_kwargs"], sort_keys=True)
        if p.get("pose_stage"):
            parts.append(f"+ {p['pose_stage']}")
        if p.get("gar_kwargs"):
            parts.append("GAR " + json.dumps(p["gar_kwargs"], sort_keys=True))
        return " ".join(parts)


def _git(root: Path, *args: str) -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def provenance(env, served: dict, workers: int = 1) -> dict:
    """What made a card: rotenv's version and commit (``git_dirty`` when its code or assets had uncommitted changes),
    each component's name and options, the weights' SHA-256, what served components' ``GET /info`` said
    (``served``, from the sweep's ``config.json``), the machine, the threads of a learned forward pass (in
    the sweep's processes and in this one, which runs the search: a forward pass's last float32 bit may
    depend on them, :func:`rotenv.threads.pool`) and the date (UTC)."""
    import rotenv
    from rotenv import threads
    from rotenv.agents.executors import worker_env
    from rotenv.learned.weights import sha256

    root = Path(rotenv.__file__).resolve().parent
    commit = _git(root, "rev-parse", "HEAD")
    # uncommitted changes to the code and assets (not to cards or docs, which a card run itself may rewrite)
    status = (_git(root, "status", "--porcelain", "--untracked-files=no", "--", ":/rotenv", ":/agents", ":/robots",
                   ":/scenes", ":/pyproject.toml") if commit else None)
    pipe = env.pipeline
    weights = {}
    for role, comp in (("depth", pipe.depth_source), ("reconstructor", pipe.reconstructor),
                       ("pose_stage", pipe.pose_stage)):
        path = getattr(comp, "weights_path", None)
        if path is not None and Path(path).is_file():
            full = Path(path).resolve()
            shown = full.relative_to(root).as_posix() if root in full.parents else str(full)  # shipped: in rotenv/
            weights[role] = {"path": shown, "sha256": sha256(path)}
    pc = env.pipeline_config
    components = {"depth": {"name": pc.depth, "options": pc.depth_kwargs},
                  "reconstructor": {"name": pc.reconstructor, "options": pc.reconstructor_kwargs},
                  "pose_stage": {"name": pc.pose_stage, "options": pc.pose_stage_kwargs} if pc.pose_stage else None,
                  "gar": {"on": bool(pc.gar), "options": pc.gar_kwargs},
                  "gravity": {"name": pc.gravity, "options": pc.gravity_kwargs}}
    return {"rotenv_version": rotenv.__version__, "git_commit": commit,
            "git_dirty": None if status is None else bool(status),
            "components": json.loads(json.dumps(components, default=str)), "weights": weights, "served": served,
            "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                        "cpus": os.cpu_count(), "python": platform.python_version(),
                        "forward_threads": {"sweep": threads.share(worker_env(workers)), "search": threads.share()}},
            "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}


def _search(run: BenchmarkRun, out: Path, progress: bool) -> dict:
    """The seeded fixed-budget worst-case search on the protocol's first scene (reused when ``out`` holds
    one of the same configuration)."""
    from rotenv.agents.search import SearchConfig, run_search

    p = run.protocol
    env_kw = {**p.pipeline_env_kwargs(run.pipeline), "scene": p.scene}
    cfg = SearchConfig(budget=run.search_budget, metric=SEARCH_METRIC, seed=SEARCH_SEED, episode_seed=p.seeds[0],
                       env_kwargs=env_kw, random_baseline=False)
    worst = out / "worst.json"
    want = json.loads(json.dumps(asdict(cfg), default=list))
    if worst.is_file():
        old = json.loads(worst.read_text())
        if old.get("config") == want:
            return old
    t0 = time.perf_counter()
    res = run_search(cfg, out, progress=progress)
    s = dict(res.summary)
    s["wall_s"] = time.perf_counter() - t0
    write_json(worst, s)
    return s


def _worst_case(s: dict) -> dict:
    keys = ("metric", "roll_deg", "pitch_deg", "yaw_deg", "value", "n_valid", "budget", "seed", "episode_seed",
            "scene", "found_by", "env_steps")
    return {k: s.get(k) for k in keys}


def run_benchmark(run: BenchmarkRun, out_dir: str | Path, progress: bool = True) -> dict:
    """Run (or resume) the protocol for ``run.pipeline`` into ``out_dir`` and write the card; returns the paths
    written (``card_json``, ``card_md``, ``card_png``, the sweep's and the search's)."""
    from rotenv.agents.benchmark_report import write_card_md, write_card_png
    from rotenv.agents.sweep import make_env, run_sweep

    out = check_output_dir(out_dir)
    card_path = out / "card.json"
    if card_path.is_file():
        old = json.loads(card_path.read_text())
        if old.get("protocol", {}).get("fingerprint") != run.protocol.fingerprint():
            raise InvalidConfigError(f"{out} holds a card on another protocol ({old.get('protocol', {}).get('name')}, "
                                     f"{old.get('protocol', {}).get('fingerprint')}); use another --out")
    cfg = run.protocol.sweep_config(run.pipeline, workers=run.workers)
    t0 = time.perf_counter()
    paths = run_sweep(cfg, out / "sweep", progress=progress, object_columns=pose_error_columns)
    sweep_s = time.perf_counter() - t0
    df = load_records(paths["records_parquet"])
    missing = [c for c in POSE_COLUMNS if c not in df]
    if missing:
        raise InvalidConfigError(f"{out / 'sweep'}: records without the pose-error columns {missing}; the folder "
                                 "holds a plain sweep, not a benchmark's: use another --out")
    t1 = time.perf_counter()
    search = _search(run, out / "search", progress)
    search_s = time.perf_counter() - t1
    served = json.loads(Path(paths["config"]).read_text()).get("served") or {}
    env = make_env(cfg, run.protocol.scene)
    try:
        prov = provenance(env, served, run.workers)
        pc = env.pipeline_config  # every setting as the env resolved it, defaults included
        pipeline = json.loads(json.dumps({k: getattr(pc, k) for k in PIPELINE_KEYS}, default=str))
    finally:
        env.close()
    p = run.protocol
    card = {"schema": CARD_SCHEMA, "label": run.name,
            "protocol": {"name": p.name, "fingerprint": p.fingerprint(), **p.to_dict(),
                         "views_per_scene": len(cfg.views())},
            "pipeline": pipeline,
            **card_figures(df, float(p.width)),
            "worst_case": _worst_case(search),
            "provenance": prov}
    card["time"].update({"sweep_wall_s_this_run": sweep_s, "search_wall_s_this_run": search_s,
                         "workers": run.workers})
    write_json(card_path, card)
    md = write_card_md(card, out / "card.md")
    png = write_card_png(card, out / "card.png")
    return {"card_json": card_path, "card_md": md, "card_png": png, "sweep": out / "sweep",
            "search": out / "search" / "worst.json"}


def read_card(path: str | Path) -> dict:
    """A ``card.json`` (or the folder holding it), checked against the schema (:func:`validate_card`)."""
    from rotenv.agents.benchmark_schema import validate_card

    p = Path(path)
    p = p / "card.json" if p.is_dir() else p
    if not p.is_file():
        raise FileNotFoundError(f"score card {p} not found (expected a card.json written by `rotenv benchmark`, or "
                                "its folder)")
    try:
        card = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise InvalidConfigError(f"{p}: not valid JSON: {e}") from None
    validate_card(card, str(p))
    return card


__all__ = ["BenchmarkRun", "PIPELINE_KEYS", "SEARCH_BUDGET", "provenance", "read_card", "run_benchmark"]
