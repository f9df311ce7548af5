"""``rotenv frames masks DIR``: instance masks (and the ``objects`` list) for the frames of a frame folder that
have none, from a segmenter (:data:`rotenv.registry.SEGMENTERS`; default ``geometric``, from the depth alone:
:func:`rotenv.segment.geometric.geometric_masks`).

A segmenter is built as ``SEGMENTERS.make(name, **options)`` and called per frame as ``segmenter(rgb, depth_m,
K)`` (uint8 (H, W, 3), metres (H, W), (3, 3)) -> (H, W) non-negative integer instance ids (0 background).

Per frame without objects (or every frame with ``overwrite``): the masks are computed, the edits of
``DIR/mask_edits.json`` applied, the mask PNG and the frame's ``objects`` (``object_1`` .. ``object_k``, mask
id k) written into the folder, and an overlay ``DIR/mask_review/<id>.png`` (each mask tinted and numbered over
the colour image) written to review them. The edits file, written by hand after a review, is applied by every
rerun (the ids are those of the overlay: deterministic for a frame and its settings)::

    {"<frame id>": {"drop": [3, 7], "merge": [[1, 2]]}}

``merge`` [a, b] gives mask b's pixels to mask a; ``drop`` removes masks; the rest are renumbered 1..k in
order. The segmenter and its settings (every option, defaults included) go into ``frames.json``
(``source.masks``: ``method``, ``settings``, ``edits``), so a run says how its masks were made.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np

from rotenv.config import config_from_kwargs
from rotenv.errors import InvalidConfigError
from rotenv.io.frames import INDEX_FILE, read_frame_folder
from rotenv.io.frame_images import FrameFolderError
from rotenv.registry import SEGMENTERS

EDITS_FILE = "mask_edits.json"
REVIEW_DIR = "mask_review"


def read_edits(root: Path) -> dict[str, dict]:
    """``DIR/mask_edits.json`` checked (``{}`` when there is none)."""
    path = root / EDITS_FILE
    if not path.is_file():
        return {}
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise FrameFolderError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(d, dict):
        raise FrameFolderError(f"{path}: expected {{\"<frame id>\": {{\"drop\": [...], \"merge\": [[a, b], ...]}}}}")
    for fid, e in d.items():
        if not isinstance(e, dict) or set(e) - {"drop", "merge"}:
            raise FrameFolderError(f"{path}[{fid!r}]: expected an object with 'drop' and / or 'merge', got {e!r:.80}")
        drop, merge = e.get("drop", []), e.get("merge", [])
        if not (isinstance(drop, list) and all(isinstance(k, int) and k > 0 for k in drop)):
            raise FrameFolderError(f"{path}[{fid!r}].drop: expected a list of mask ids >= 1, got {drop!r}")
        if not (isinstance(merge, list) and all(isinstance(p, list) and len(p) == 2 and all(isinstance(k, int) and k > 0
                                                                                            for k in p) for p in merge)):
            raise FrameFolderError(f"{path}[{fid!r}].merge: expected a list of [into, from] mask id pairs, got {merge!r}")
    return d


def apply_edits(instance: np.ndarray, edits: dict, where: str) -> np.ndarray:
    """``instance`` (H, W) with ``edits`` (``drop``, ``merge``) applied and renumbered 1..k in id order."""
    top = int(instance.max(initial=0))
    out = instance.copy()
    for a, b in edits.get("merge", []):
        if max(a, b) > top:
            raise FrameFolderError(f"{where}: merge [{a}, {b}]: the frame has masks 1..{top}")
        out[out == b] = a
    for k in edits.get("drop", []):
        if k > top:
            raise FrameFolderError(f"{where}: drop {k}: the frame has masks 1..{top}")
        out[out == k] = 0
    ids = np.unique(out[out > 0])
    lut = np.zeros(top + 1, dtype=np.int32)
    lut[ids] = np.arange(1, len(ids) + 1)
    return lut[out]


def overlay(rgb: np.ndarray, instance: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR: each mask tinted in its own colour and numbered at its centroid, the rest dimmed."""
    k = int(instance.max(initial=0))
    col = np.random.default_rng(7).integers(64, 256, (k + 1, 3))
    col[0] = 0
    bgr = rgb[..., ::-1].astype(np.float64)
    out = np.where(instance[..., None] > 0, 0.45 * bgr + 0.55 * col[instance], 0.5 * bgr).astype(np.uint8)
    for i in range(1, k + 1):
        v, u = np.nonzero(instance == i)
        if len(u):
            cv2.putText(out, str(i), (int(u.mean()) - 4, int(v.mean()) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                        (255, 255, 255), 1, cv2.LINE_AA)
    return out


def segmenter_settings(name: str, options: dict) -> dict:
    """Every option of segmenter ``name`` as it runs with the user's ``options`` (its defaults filled in;
    options an open-ended factory takes beyond its declared ones kept as given)."""
    schema = SEGMENTERS.options(name)
    known = {f.name for f in dataclasses.fields(schema)}
    full = config_from_kwargs(schema, {k: v for k, v in options.items() if k in known}, f"segmenter {name!r} options")
    return {**dataclasses.asdict(full), **{k: v for k, v in options.items() if k not in known}}


def _checked_instance(inst, shape: tuple[int, int], where: str) -> np.ndarray:
    inst = np.asarray(inst)
    if inst.shape != shape or not np.issubdtype(inst.dtype, np.integer) or (inst.size and inst.min() < 0):
        raise InvalidConfigError(f"{where}: a segmenter must return (H, W) = {shape} non-negative integer ids, got "
                                 f"shape {inst.shape}, dtype {inst.dtype}")
    if inst.size and inst.max() > np.iinfo(np.uint16).max:
        raise InvalidConfigError(f"{where}: mask id {int(inst.max())} does not fit a 16-bit mask PNG")
    return inst.astype(np.int32)


def make_frame_masks(root: str | Path, segmenter: str = "geometric", options: dict | None = None,
                     overwrite: bool = False) -> list[tuple[str, int]]:
    """Masks for the frames of the frame folder ``root`` without objects (all with ``overwrite``) from
    segmenter ``segmenter`` with ``options``, written into it; returns per frame done ``(frame id, number of
    masks)``. The segmenter's name and options are checked before the folder is read, the folder before the
    segmenter is built (a learned one loads its weights then)."""
    root = Path(root)
    options = dict(options or {})
    settings = segmenter_settings(segmenter, options)  # the name and options, before the folder and a model load
    folder = read_frame_folder(root)
    edits = read_edits(root)
    unknown = sorted(set(edits) - {e.frame_id for e in folder.entries})
    if unknown:
        raise FrameFolderError(f"{root / EDITS_FILE}: frame ids {unknown} are not in the folder (its frames: "
                               f"{[e.frame_id for e in folder.entries][:8]}...)")
    index = json.loads((root / INDEX_FILE).read_text())
    record = {"method": segmenter, "settings": json.loads(json.dumps(settings)), "edits": EDITS_FILE if edits else None}
    before = (index.get("source") or {}).get("masks")
    kept = [e.frame_id for e in folder.entries if e.objects and not overwrite]
    if len(kept) < len(folder.entries) and kept and before and {**before, "edits": None} != {**record, "edits": None}:
        # one record per folder: no second segmenter's masks beside the first's
        raise InvalidConfigError(f"{root}: frames {kept[:4]} have masks from segmenter {before.get('method')!r} with "
                                 f"other settings than {segmenter!r} {settings}; pass --overwrite (overwrite=True) "
                                 "to mask every frame with one segmenter")
    segment = SEGMENTERS.make(segmenter, **options)
    done = []
    for i, e in enumerate(folder.entries):
        if e.objects and not overwrite:
            continue
        fr = folder.load(i)
        inst = _checked_instance(segment(fr.rgb, fr.depth_m, fr.K), fr.depth_m.shape,
                                 f"segmenter {segmenter!r} on frame {e.frame_id!r}")
        inst = apply_edits(inst, edits.get(e.frame_id, {}), f"{root / EDITS_FILE}[{e.frame_id!r}]")
        if not cv2.imwrite(str(root / e.mask), inst.astype(np.uint16)):
            raise OSError(f"could not write {root / e.mask}")
        (root / REVIEW_DIR).mkdir(exist_ok=True)
        cv2.imwrite(str(root / REVIEW_DIR / Path(e.mask).name), overlay(fr.rgb, inst))
        index["frames"][i]["objects"] = [{"name": f"object_{k}", "kind": "", "symmetry": ""}
                                         for k in range(1, int(inst.max(initial=0)) + 1)]
        done.append((e.frame_id, int(inst.max(initial=0))))
    if done:
        index["source"] = dict(index.get("source") or {}, masks=record)
        (root / INDEX_FILE).write_text(json.dumps(index, indent=1))
    return done


__all__ = ["EDITS_FILE", "REVIEW_DIR", "apply_edits", "make_frame_masks", "overlay", "read_edits",
           "segmenter_settings"]
