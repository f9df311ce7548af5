"""Weights on disk: safetensors files with their architecture in the metadata, checked at load.

A trained model is a folder: ``model.safetensors`` (tensors + metadata ``rotenv_family`` ("depth" or
"recon"), ``rotenv_arch`` (JSON: the constructor arguments) and ``rotenv_format``), ``model_card.json`` /
``model_card.md`` and ``loss.png``. The shipped models are such folders under ``rotenv/learned/weights/``
(``depth_upright``, ``recon_upright``, ``recon_augmented``), with their SHA-256 in ``SHA256SUMS`` there;
:func:`load_weights` refuses a shipped file whose checksum differs and any file safetensors cannot parse,
naming the file.

``weights=`` of the learned components takes a shipped name (``"upright"``, ``"augmented"``), a model folder
or a ``.safetensors`` path.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from rotenv.errors import RotenvInputError, UnknownNameError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
CHECKSUMS = WEIGHTS_DIR / "SHA256SUMS"
FORMAT = "1"
FILE = "model.safetensors"


class WeightsError(RotenvInputError):
    """A weights file is missing, corrupt, of the wrong model family or fails its checksum."""


def sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def shipped_checksums() -> dict[str, str]:
    """``{relative path: sha256}`` of the shipped weights (``SHA256SUMS``, ``sha256sum`` format)."""
    if not CHECKSUMS.is_file():
        return {}
    out = {}
    for line in CHECKSUMS.read_text().splitlines():
        if line.strip():
            digest, name = line.split(maxsplit=1)
            out[name.strip().lstrip("*")] = digest
    return out


def shipped_names(family: str) -> list[str]:
    """The shipped weight names of ``family`` (e.g. ``["upright"]`` for depth)."""
    return sorted(p.name.split("_", 1)[1] for p in WEIGHTS_DIR.glob(f"{family}_*") if (p / FILE).is_file())


def resolve(family: str, weights: str | Path) -> Path:
    """The ``model.safetensors`` path for a shipped name, a model folder or a file path."""
    name = str(weights)
    shipped = WEIGHTS_DIR / f"{family}_{name}" / FILE
    if "/" not in name and not name.endswith(".safetensors") and not Path(name).exists():
        if shipped.is_file():
            return shipped
        raise UnknownNameError(f"shipped {family} weights", name, shipped_names(family),
                               hint="or a model folder / .safetensors file written by `rotenv train`")
    path = Path(name).expanduser()
    if path.is_dir():
        path = path / FILE
    if not path.is_file():
        raise WeightsError(f"weights file {path} does not exist (expected a model folder written by "
                           f"`rotenv train {family}` holding {FILE}, or a shipped name: {shipped_names(family)})")
    return path


def save_weights(state_dict: dict, family: str, arch: dict[str, Any], path: str | Path) -> str:
    """Write ``state_dict`` (name -> CPU tensor) with its family and architecture; returns the SHA-256."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in state_dict.items()}
    save_file(tensors, str(path), metadata={"rotenv_family": family, "rotenv_arch": json.dumps(arch, sort_keys=True),
                                            "rotenv_format": FORMAT})
    return sha256(path)


def load_weights(family: str, weights: str | Path) -> tuple[dict, dict[str, Any], Path]:
    """``(state_dict, arch, path)`` for ``weights`` (see :func:`resolve`), verified: shipped files against
    ``SHA256SUMS``, every file by safetensors' parser and its ``rotenv_family``."""
    from safetensors import SafetensorError, safe_open

    path = resolve(family, weights)
    try:
        rel = path.resolve().relative_to(WEIGHTS_DIR).as_posix()
    except ValueError:
        rel = None
    if rel is not None:
        want = shipped_checksums().get(rel)
        if want is None:
            raise WeightsError(f"{path}: no checksum for it in {CHECKSUMS}; the shipped weights are incomplete")
        got = sha256(path)
        if got != want:
            raise WeightsError(f"{path}: SHA-256 {got[:12]}... does not match {want[:12]}... in {CHECKSUMS} (the "
                               f"file is corrupt or was replaced; reinstall rotenv or retrain with `rotenv train "
                               f"{family}`)")
    try:
        with safe_open(str(path), framework="pt") as f:  # one pass: the header, then the tensors
            meta = f.metadata() or {}
            state = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise WeightsError(f"{path}: not a readable safetensors file ({err})") from err
    if meta.get("rotenv_family") != family:
        raise WeightsError(f"{path}: holds {meta.get('rotenv_family')!r} weights, expected {family!r} (a file "
                           f"written by `rotenv train {family}`)")
    try:
        arch = json.loads(meta["rotenv_arch"])
    except (KeyError, json.JSONDecodeError) as err:
        raise WeightsError(f"{path}: its metadata has no valid 'rotenv_arch' ({err})") from err
    return state, arch, path


def write_checksums() -> Path:
    """Rewrite ``SHA256SUMS`` for every shipped ``model.safetensors`` (after retraining the shipped models)."""
    lines = [f"{sha256(p)}  {p.relative_to(WEIGHTS_DIR).as_posix()}" for p in sorted(WEIGHTS_DIR.glob(f"*/{FILE}"))]
    CHECKSUMS.write_text("\n".join(lines) + "\n")
    return CHECKSUMS


__all__ = ["CHECKSUMS", "WEIGHTS_DIR", "WeightsError", "load_weights", "resolve", "save_weights", "sha256",
           "shipped_checksums", "shipped_names", "write_checksums"]
