"""``rotenv score RESULTS --views DIR``: a method's output for exported views -> the records, summary and
plot a sweep writes (``docs/bop.md``).

RESULTS is either

* a BOP results CSV (pose-only methods), header ``scene_id,im_id,obj_id,score,R,t,time``, ``R`` 9 numbers
  row-wise and ``t`` 3 numbers in mm, space-separated (the BOP challenge format; of several rows for one
  object the highest ``score`` counts). The canonical mesh is the object's model (``models/``); or
* a rotenv reconstruction JSON (``.json``; methods that also reconstruct the shape)::

      {"format": "rotenv-recon-results/1",
       "results": [{"scene_id": 0, "im_id": 3, "obj_id": 5, "mesh": "meshes/000000_000003_5.ply",
                    "R": [9 numbers, row-wise], "t_m": [x, y, z], "s_m": 0.12}, ...]}

  with ``x_cam = s_m * R @ c + t_m`` for a canonical mesh point ``c`` (OpenCV camera frame, metres; rotenv's
  convention: canonical mesh bbox-centred, +Z up, inside [-0.5, 0.5]^3); ``mesh`` is relative to the JSON.

Scoring replays the exported sweep (same scenes, seeds, views, depth source and GAR settings, from
``rotenv_export.json``; the sweep's pose stage, if it had one, is not run: a method's layouts are scored as
given) with the imported layouts as stage 1, so the records come from the very code
a sweep runs (evaluation, GAR, record and summary writers). An object without a result for an image is
invalid with the reason ``reconstruction failed: ReconstructionFailed: no result for ...``. The replayed
reference poses are checked against the exported ``scene_gt.json`` (they must agree to 0.01 mm).
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from rotenv.errors import InvalidConfigError, InvalidOutputError
from rotenv.io import bop
from rotenv.agents import bop_eval
from rotenv.agents.bop_export import VIEWS_FILE, read_export
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed
from rotenv.io.records import RecordWriter, check_output_dir, load_records, rows_from_info, write_json

CSV_COLUMNS = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")
RECON_FORMAT = "rotenv-recon-results/1"


class ResultsFormatError(bop.BopFormatError):
    """A results file that cannot be read: names the file, the line or entry and the field."""


@dataclass(frozen=True)
class ImportedResult:
    """One imported result: rotation (camera <- model/canonical), translation (metres), and, for
    reconstruction results, the canonical mesh file and the scale (metres)."""

    R: np.ndarray
    t_m: np.ndarray
    score: float = 1.0
    mesh_path: Path | None = None
    s_m: float | None = None


def _numbers(text: str, n: int, path: Path, where: str, name: str) -> np.ndarray:
    try:
        a = np.array([float(x) for x in str(text).split()], dtype=np.float64)
    except ValueError:
        raise ResultsFormatError(f"{path}: {where}: field {name!r} = {text!r} is not {n} space-separated "
                                 "numbers") from None
    if a.shape != (n,):
        raise ResultsFormatError(f"{path}: {where}: field {name!r} has {a.size} numbers, expected {n}")
    return a


def read_bop_csv(path: str | Path) -> dict[tuple[int, int, int], ImportedResult]:
    """``(scene_id, im_id, obj_id) -> ImportedResult`` from a BOP results CSV (``t`` in mm -> metres)."""
    path = Path(path)
    out: dict[tuple[int, int, int], ImportedResult] = {}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in CSV_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ResultsFormatError(f"{path}: header lacks {', '.join(missing)}; a BOP results CSV has the header "
                                     f"{','.join(CSV_COLUMNS)} (got {reader.fieldnames})")
        for n, row in enumerate(reader, start=2):
            where = f"line {n}"
            try:
                key = (int(row["scene_id"]), int(row["im_id"]), int(row["obj_id"]))
                score = float(row["score"])
            except (TypeError, ValueError):
                raise ResultsFormatError(f"{path}: {where}: scene_id, im_id, obj_id must be integers and score a "
                                         f"number, got {row}") from None
            R = _numbers(row["R"], 9, path, where, "R").reshape(3, 3)
            t = _numbers(row["t"], 3, path, where, "t") / bop.MM_PER_M
            if key not in out or score > out[key].score:
                out[key] = ImportedResult(R, t, score)
    return out


def read_recon_json(path: str | Path) -> dict[tuple[int, int, int], ImportedResult]:
    """``(scene_id, im_id, obj_id) -> ImportedResult`` from a rotenv reconstruction-results JSON."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except ValueError as e:
        raise ResultsFormatError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or data.get("format") != RECON_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise ResultsFormatError(f"{path}: field 'format' is {got!r}, expected {RECON_FORMAT!r}")
    if not isinstance(data.get("results"), list):
        raise ResultsFormatError(f"{path}: field 'results' must be a list of per-object results")
    out = {}
    for j, e in enumerate(data["results"]):
        where = f"results[{j}]"
        for f in ("scene_id", "im_id", "obj_id", "mesh", "R", "t_m", "s_m"):
            if not isinstance(e, dict) or f not in e:
                raise ResultsFormatError(f"{path}: {where} has no field {f!r} (needs scene_id, im_id, obj_id, mesh, "
                                         "R, t_m, s_m)")
        R = np.asarray(e["R"], dtype=np.float64).reshape(-1)
        t = np.asarray(e["t_m"], dtype=np.float64).reshape(-1)
        if R.shape != (9,) or t.shape != (3,):
            raise ResultsFormatError(f"{path}: {where}: R needs 9 numbers and t_m 3, got {R.size} and {t.size}")
        mesh = (path.parent / str(e["mesh"])).resolve()
        if not mesh.is_file():
            raise ResultsFormatError(f"{path}: {where}: field 'mesh' names {mesh}, which does not exist")
        out[(int(e["scene_id"]), int(e["im_id"]), int(e["obj_id"]))] = ImportedResult(
            R.reshape(3, 3), t, float(e.get("score", 1.0)), mesh, float(e["s_m"]))
    return out


def read_results(path: str | Path) -> tuple[dict, str]:
    """The results table and its kind (``"bop_csv"`` or ``"recon_json"``), by the file's suffix."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"results file {path} not found (expected a BOP results .csv or a rotenv "
                                f"reconstruction-results .json)")
    if path.suffix.lower() == ".csv":
        return read_bop_csv(path), "bop_csv"
    if path.suffix.lower() == ".json":
        return read_recon_json(path), "recon_json"
    raise ResultsFormatError(f"{path}: unknown results format {path.suffix!r}; expected .csv (BOP results) or "
                             ".json (rotenv reconstruction results)")


class ImportedLayouts:
    """Stage 1 from a results file: per object of the current image (``select`` sets it), the imported layout.
    Pose-only results take the object's model as canonical mesh (model mm / (1000 s), s = its size)."""

    name = "imported"

    def __init__(self, table: dict, kind: str, results: Path, models: dict[int, bop.BopModel]) -> None:
        self.table, self.kind, self.results = table, kind, results
        self.models = models
        self._meshes: dict = {}
        self.scene_id = self.im_id = -1
        self.objects: list[dict] = []

    def select(self, scene_id: int, im_id: int, objects: list[dict]) -> None:
        self.scene_id, self.im_id, self.objects = scene_id, im_id, objects

    def _mesh(self, key, load) -> trimesh.Trimesh:
        m = self._meshes.get(key)
        if m is None:
            m = self._meshes[key] = load()
        return m

    def reconstruct(self, observation, i: int) -> ObjectRecon:
        o = self.objects[i]
        key = (self.scene_id, self.im_id, int(o["obj_id"]))
        r = self.table.get(key)
        if r is None:
            raise ReconstructionFailed(f"no result for scene_id={key[0]}, im_id={key[1]}, obj_id={key[2]} in "
                                       f"{self.results.name}")
        if self.kind == "bop_csv":
            s = float(o["scale_m"])
            model = self.models[key[2]]

            def load():
                m = model.mesh_m()
                m.vertices = np.asarray(m.vertices) / s
                return m

            return ObjectRecon(self._mesh(("model", key[2]), load), r.R, r.t_m, s)
        mesh = self._mesh(("file", r.mesh_path), lambda: trimesh.load(r.mesh_path, process=False, force="mesh"))
        return ObjectRecon(mesh, r.R, r.t_m, float(r.s_m))


def _check_reference(env, gt: list, scene_dir: Path) -> None:
    for i, (o, g) in enumerate(zip(env.last_truth, gt)):
        t_mm = np.asarray(g["cam_t_m2c"], dtype=np.float64)
        if np.abs(o.t_cam_obj * bop.MM_PER_M - t_mm).max() > 0.01:
            raise InvalidConfigError(f"{scene_dir / 'scene_gt.json'}: image 0 object {i} is at {t_mm.round(3)} mm, "
                                     f"but this rotenv's replay of the scene puts it at "
                                     f"{(o.t_cam_obj * 1e3).round(3)} mm; the views were exported by a different "
                                     "rotenv version or scene files")


def _image_width(views: Path, scene: dict) -> int:
    """The images' width (px): ``camera.json``, else the first depth image of the first scene."""
    if (views / "camera.json").is_file():
        return int(json.loads((views / "camera.json").read_text())["width"])
    import cv2

    d = views / scene["path"] / "depth"
    return int(bop._read_png(sorted(d.glob("*.png"))[0], cv2.IMREAD_UNCHANGED).shape[1])


def score_results(results: str | Path, views_dir: str | Path, out_dir: str | Path, progress: bool = True,
                  vsd: bool = True) -> dict:
    """Score ``results`` against the export in ``views_dir``; writes ``records.csv`` / ``records.parquet``,
    ``summary.md``, ``icp_c.png``, ``config.json``, ``score.json`` and ``bop_errors.csv`` (BOP's own pose
    errors per instance, :mod:`rotenv.agents.bop_eval`; their BOP 2019 recalls go into ``summary.md`` and
    ``score.json["bop19"]``; ``vsd=False`` skips VSD's depth renders) into ``out_dir``; returns their paths."""
    from tqdm.auto import tqdm

    from rotenv.agents.sweep import SweepConfig, make_env, record_context, sort_records, view_key, write_reports

    results, views = Path(results), Path(views_dir)
    table, kind = read_results(results)
    meta = read_export(views)
    out = check_output_dir(out_dir)
    if (out / "records.csv").exists() and not (out / "score.json").exists():
        raise InvalidOutputError(f"{out} holds records that `rotenv score` did not write; use another --out")
    models = bop.read_models(views / "models")
    cfg = SweepConfig.from_dict(meta["sweep"], source=str(views / "rotenv_export.json"))
    # a method's layouts are scored as given: the exported sweep's pose stage does not refine them
    cfg = replace(cfg, env_kwargs={k: v for k, v in cfg.env_kwargs.items() if k not in ("pose_stage", "pose_stage_kwargs")})
    env_kw = dict(cfg.env_kwargs, reconstructor="oracle", reconstructor_kwargs={})
    run_cfg = replace(cfg, env_kwargs=env_kw)
    label = {"results": results.name, "format": kind}
    score_cfg = replace(cfg, env_kwargs=dict(cfg.env_kwargs, reconstructor="imported", reconstructor_kwargs=label))
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("records.csv", "records.parquet"):
        (out / stale).unlink(missing_ok=True)
    writer = RecordWriter(out)
    views_plan = cfg.views()
    imported = ImportedLayouts(table, kind, results, models)
    envs: dict = {}
    bar = tqdm(total=len(meta["scenes"]) * len(views_plan), desc="score", unit="view", disable=not progress)
    used = set()
    try:
        for s in meta["scenes"]:
            scene_dir = views / s["path"]
            vmeta = bop._load_json(scene_dir / VIEWS_FILE, "the views and objects of this scene")
            gt = bop._load_json(scene_dir / "scene_gt.json", "per-image object poses")
            sid = int(s["scene_id"])
            env = envs.get(s["scene"])
            if env is None:
                env = envs[s["scene"]] = make_env(run_cfg, s["scene"])
                env.pipeline.reconstructor = imported  # stage 1 = the imported layouts
            imported.select(sid, 0, vmeta["objects"])
            env.reset(seed=int(s["seed"]))
            used.update((sid, 0, int(o["obj_id"])) for o in vmeta["objects"])
            _check_reference(env, gt["0"], scene_dir)
            for k, v in enumerate(views_plan, start=1):
                if vmeta["images"].get(str(k), {}).get("view") != v.label:
                    raise bop.BopFormatError(f"{scene_dir / VIEWS_FILE}: image {k} is not view {v.label} of the "
                                             "exported sweep (the file was edited?)")
                imported.select(sid, k, vmeta["objects"])
                _, _, _, _, info = env.step(np.radians(np.asarray(v.rpy_deg, dtype=np.float64)))
                context = record_context(env, s["scene"], int(s["episode"]), int(s["seed"]), v, pipeline=replace(
                    env.pipeline_config, reconstructor="imported", reconstructor_kwargs=label))
                writer.append(rows_from_info(info, context))
                used.update((sid, k, int(o["obj_id"])) for o in vmeta["objects"])
                bar.update()
    finally:
        bar.close()
        for env in envs.values():
            env.close()
    df = load_records(writer.csv_path)
    plan_keys = {view_key(sc, ep, v.axis, v.label): i for i, (sc, ep, _, v) in enumerate(cfg.plan())}
    df = sort_records(df, plan_keys)
    df.to_parquet(writer.parquet_path, index=False)
    summary, plot = write_reports(df, out, score_cfg)
    rows = bop_eval.bop_errors(table, views, meta["scenes"], vsd=vsd)
    bop_scores = bop_eval.bop19_scores(rows, models, _image_width(views, meta["scenes"][0]))
    bop_csv = bop_eval.write_errors_csv(rows, out / "bop_errors.csv")
    with Path(summary).open("a") as f:
        f.write(bop_eval.markdown(bop_scores))
    write_json(out / "config.json", score_cfg.to_dict())
    unused = sorted(set(table) - used)
    write_json(out / "score.json", {"results": str(results.resolve()), "format": kind, "views": str(views.resolve()),
                                    "n_results": len(table), "n_unused": len(unused),
                                    "unused_examples": [list(k) for k in unused[:10]], "bop19": bop_scores})
    paths = {"records_csv": writer.csv_path, "records_parquet": writer.parquet_path, "summary": summary,
             "plot": plot, "config": out / "config.json", "score": out / "score.json", "bop_errors": bop_csv}
    paths = {k: v for k, v in paths.items() if v is not None}
    _check_matched(df, table, unused, results, out, paths)
    return paths


def _check_matched(df, table: dict, unused: list, results: Path, out: Path, paths: dict) -> None:
    """Say loudly when a score measured less than it seems to: results that match no exported image and object
    (all: :class:`~rotenv.errors.NothingMeasuredError`; some: a warning), and no valid pair at all (with the
    reasons, as a sweep does)."""
    import warnings

    from rotenv.agents.sweep_checks import check_measured
    from rotenv.errors import NothingMeasuredError

    examples = ", ".join(f"(scene_id={a}, im_id={b}, obj_id={c})" for a, b, c in unused[:3])
    if table and len(unused) == len(table):
        raise NothingMeasuredError(f"none of the {len(table)} results in {results} matches an exported image and "
                                   f"object (e.g. {examples}): are they for this export? The records and "
                                   f"score.json are written to {out}", paths)
    if unused:
        warnings.warn(f"{len(unused)} of the {len(table)} results in {results} match no exported image and object "
                      f"(e.g. {examples}); they are not scored (score.json: unused_examples)", stacklevel=3)
    check_measured(df, out, paths, what="score")


__all__ = ["CSV_COLUMNS", "ImportedLayouts", "ImportedResult", "RECON_FORMAT", "ResultsFormatError",
           "read_bop_csv", "read_recon_json", "read_results", "score_results"]
