"""The benchmark protocol ``rotenv-bench/1``: which scenes, views, image and renderer a score card is made on,
and its fingerprint (two cards compare only when their fingerprints match).

* **Scenes**: the reserved block of scene seeds :data:`RESERVED_SEEDS` (``900_000 .. 900_099`` on the
  ``tabletop`` scene). Nothing else in rotenv uses a seed inside it: not the tests, demos, docs, scripts nor
  training (training scenes have seeds >= 1,000,000, :data:`rotenv.learned.data.MIN_TRAIN_SEED`); a test
  checks every file of the repository. The full protocol runs all 100, ``--quick`` the first 20.
* **Views**: the study's single-axis sweeps (roll +-30, pitch +-20, yaw +-20 deg in 5 deg steps, the
  reference view 0 included on every axis) and the 8 corners of the action box (+-30, +-20, +-20 deg):
  39 views per scene.
* **Image and renderer**: 640x480 (the D435 colour mode), ``rotation_mode="camera"`` (the camera re-renders
  each view), ``render_profile="fast"``.
* **Depth**: the pipeline's own depth source (``gt``, ``sensor``, ``learned``, ...) is part of the pipeline a
  card scores, and the card names it; the protocol fixes everything else.

The fingerprint is the SHA-256 of the protocol's fields (seeds, angles, resolution, renderer settings) and of
the scene and robot asset files (:func:`asset_files`), so a card made on edited assets does not pair with one
made on the originals.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from rotenv.agents.sweep_config import SweepConfig
from rotenv.errors import InvalidConfigError

#: the protocol's name and version: a change to anything the fingerprint covers is a new version
PROTOCOL = "rotenv-bench/1"
#: the reserved block of scene seeds (first, count); used by nothing but the benchmark
RESERVED_FIRST_SEED = 900_000
RESERVED_COUNT = 100
RESERVED_SEEDS = range(RESERVED_FIRST_SEED, RESERVED_FIRST_SEED + RESERVED_COUNT)
#: scenes of the --quick variant: the first of the block
QUICK_COUNT = 20
VARIANTS = ("full", "quick")


@dataclass(frozen=True)
class BenchProtocol:
    """One variant of ``rotenv-bench/1``: what a card is computed on (never how it runs).

    Attributes:
        variant: ``"full"`` (100 scenes) or ``"quick"`` (the first 20).
        scene: the scene every episode builds (``scenes/<scene>``).
        seeds: the scene seeds, a prefix of :data:`RESERVED_SEEDS`.
        step_deg: angle step of the single-axis sweeps.
        max_rotation_deg: (roll, pitch, yaw) bounds of the sweeps and of the corners.
        width, height: image size in pixels.
        rotation_mode, render_profile: how views are made (re-rendered camera, MuJoCo's fast profile).
    """

    variant: str = "full"
    scene: str = "tabletop"
    seeds: tuple[int, ...] = tuple(RESERVED_SEEDS)
    step_deg: float = 5.0
    max_rotation_deg: tuple[float, float, float] = (30.0, 20.0, 20.0)
    width: int = 640
    height: int = 480
    rotation_mode: str = "camera"
    render_profile: str = "fast"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise InvalidConfigError(f"benchmark variant {self.variant!r}: expected one of {', '.join(VARIANTS)}")
        bad = [s for s in self.seeds if s not in RESERVED_SEEDS]
        if bad or not self.seeds:
            raise InvalidConfigError(f"benchmark seeds must lie in the reserved block {RESERVED_SEEDS.start}.."
                                     f"{RESERVED_SEEDS.stop - 1}, got {list(bad or self.seeds)[:5]}")

    @classmethod
    def make(cls, quick: bool = False) -> "BenchProtocol":
        """The full protocol, or the ``--quick`` one (the first :data:`QUICK_COUNT` scenes)."""
        if quick:
            return cls(variant="quick", seeds=tuple(RESERVED_SEEDS)[:QUICK_COUNT])
        return cls()

    @property
    def name(self) -> str:
        return PROTOCOL if self.variant == "full" else f"{PROTOCOL} (quick)"

    def corners_deg(self) -> tuple[tuple[float, float, float], ...]:
        """The 8 corners of the action box, (roll, pitch, yaw) in degrees."""
        r, p, y = self.max_rotation_deg
        return tuple((sr * r, sp * p, sy * y) for sr in (-1, 1) for sp in (-1, 1) for sy in (-1, 1))

    def pipeline_env_kwargs(self, pipeline: dict) -> dict:
        """The env settings of a run: the pipeline's (reconstructor, depth, pose stage, GAR, their options)
        with the protocol's image and renderer; a pipeline that sets one of those is refused."""
        fixed = {"width": self.width, "height": self.height, "rotation_mode": self.rotation_mode,
                 "render_profile": self.render_profile}
        owned = {"scene", "num_objects", "rotation_kwargs", "max_rotation_deg", *fixed}
        clash = sorted(k for k in pipeline if k in owned and pipeline[k] != fixed.get(k, object()))
        if clash:
            raise InvalidConfigError(f"{self.name} fixes {', '.join(clash)} (image {self.width}x{self.height}, "
                                     f"rotation_mode {self.rotation_mode}, render_profile {self.render_profile}, "
                                     f"scene {self.scene}); a benchmark pipeline sets only its components")
        kw = {k: v for k, v in pipeline.items() if k not in fixed}
        kw.setdefault("gar", True)  # a card reports with and without GAR: each row holds both
        if not kw["gar"]:
            raise InvalidConfigError("a benchmark card reports every figure with and without GAR; run it with GAR "
                                     "on (--gar); the records keep the figures before GAR as well")
        return {**kw, **fixed}

    def sweep_config(self, pipeline: dict, workers: int = 1, executor: str = "auto") -> SweepConfig:
        """The sweep that runs the protocol for ``pipeline`` (env settings; see :meth:`pipeline_env_kwargs`)."""
        return SweepConfig(axes=("roll", "pitch", "yaw"), step_deg=self.step_deg, seeds=self.seeds,
                           max_rotation_deg=self.max_rotation_deg, scenes=(self.scene,),
                           grid=({"views": [list(c) for c in self.corners_deg()]},),
                           env_kwargs=self.pipeline_env_kwargs(pipeline), workers=workers, executor=executor)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["protocol"] = PROTOCOL
        return json.loads(json.dumps(d))

    def fingerprint(self) -> str:
        """``sha256:<hex>`` of the protocol's fields and the bytes of every asset file (:func:`asset_files`)."""
        h = hashlib.sha256()
        h.update(json.dumps(self.to_dict(), sort_keys=True).encode())
        for rel, path in asset_files():
            h.update(rel.encode() + b"\0")
            h.update(hashlib.sha256(path.read_bytes()).digest())
        return "sha256:" + h.hexdigest()


def asset_files() -> list[tuple[str, Path]]:
    """The scene and robot files a simulated episode reads, ``(name relative to the package, path)``, sorted:
    everything under ``scenes/`` and ``robots/`` except Python files, Markdown and recorded trajectories."""
    import rotenv.robots
    import rotenv.scenes

    out = []
    for pkg in (rotenv.robots, rotenv.scenes):
        root = Path(pkg.__file__).resolve().parent
        for p in sorted(root.rglob("*")):
            rel = p.relative_to(root)
            if (p.is_file() and p.suffix not in (".py", ".pyc", ".md") and "__pycache__" not in rel.parts
                    and "trajectories" not in rel.parts):
                out.append((f"{root.name}/{rel.as_posix()}", p))
    if not out:
        raise InvalidConfigError("no scene or robot asset files found to fingerprint (is rotenv installed with "
                                 "its robots/ and scenes/?)")
    return out


__all__ = ["BenchProtocol", "PROTOCOL", "QUICK_COUNT", "RESERVED_SEEDS", "VARIANTS", "asset_files"]
