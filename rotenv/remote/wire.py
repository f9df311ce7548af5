"""The wire format of ``rotenv serve`` (protocol ``rotenv-http/1``, see ``docs/http.md``): one ZIP archive
per request and per response.

An archive holds ``meta.json`` (UTF-8 JSON: scalars, names, lists), one ``NAME.npy`` per array (NumPy's
``.npy`` format, so ``numpy.load`` of the whole archive reads it as an NPZ) and one ``NAME.ply`` per mesh
(binary little-endian PLY with ``double`` vertex coordinates, so a mesh round-trips bit for bit). Members are
stored uncompressed (localhost traffic; compression would cost more time than it saves).

Only numpy, the standard library and trimesh are used here, so a server in another environment can
speak the protocol by copying this file (``examples/sam3d_server.py`` does that without rotenv).
"""
from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from rotenv.errors import RotenvInputError

PROTOCOL = "rotenv-http/1"
CONTENT_TYPE = "application/zip"


class WireFormatError(RotenvInputError):
    """An archive that is not a valid ``rotenv-http/1`` message (not a ZIP, no meta.json, bad member)."""


@dataclass
class Message:
    """One request or response: JSON metadata, named arrays, named meshes (``(vertices (V, 3) float64,
    faces (F, 3) int64)``)."""

    meta: dict = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    meshes: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def array(self, name: str, shape: tuple | None = None, dtype=None) -> np.ndarray:
        """Member ``name``; :class:`WireFormatError` naming it when missing or of the wrong shape (``-1`` in
        ``shape`` matches any length)."""
        if name not in self.arrays:
            raise WireFormatError(f"the message has no array {name!r} (it has {sorted(self.arrays) or 'none'})")
        a = self.arrays[name]
        if shape is not None and (a.ndim != len(shape) or any(s not in (-1, n) for s, n in zip(shape, a.shape))):
            raise WireFormatError(f"array {name!r} has shape {a.shape}, expected {shape}")
        return a if dtype is None else a.astype(dtype, copy=False)


def _ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    # hand-written: trimesh's PLY exporter writes float32 vertices, which would not round-trip exactly
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i4")
    head = ("ply\nformat binary_little_endian 1.0\ncomment rotenv-http/1\n"
            f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    rec = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    rec["n"], rec["idx"] = 3, f
    return head + v.tobytes() + rec.tobytes()


def mesh_from_ply(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of a PLY mesh (any PLY trimesh reads, e.g. the
    double-precision ones :func:`encode` writes, or a model exported elsewhere)."""
    import trimesh

    try:
        m = trimesh.load(io.BytesIO(data), file_type="ply", process=False, force="mesh")
    except Exception as e:  # noqa: BLE001 - any parse failure is a malformed message
        raise WireFormatError(f"not a readable PLY mesh ({type(e).__name__}: {e})") from None
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _json_safe(x):
    """JSON has no NaN / inf: they travel as null (and as such make the receiver's check fail)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Mapping):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, np.generic):
        return _json_safe(x.item())
    return x


def encode(msg: Message) -> bytes:
    """The ZIP bytes of ``msg``."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as z:
        z.writestr("meta.json", json.dumps(_json_safe(msg.meta), allow_nan=False))
        for name, a in msg.arrays.items():
            b = io.BytesIO()
            np.lib.format.write_array(b, np.asarray(a), allow_pickle=False)
            z.writestr(f"{name}.npy", b.getvalue())
        for name, (v, f) in msg.meshes.items():
            z.writestr(f"{name}.ply", _ply_bytes(v, f))
    return buf.getvalue()


def decode(data: bytes) -> Message:
    """A :class:`Message` from ZIP bytes; :class:`WireFormatError` saying what is wrong otherwise."""
    try:
        z = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        head = data[:60].decode("utf-8", "replace")
        raise WireFormatError(f"not a {PROTOCOL} archive (a ZIP); {len(data)} bytes starting {head!r}") from None
    with z:
        names = z.namelist()
        if "meta.json" not in names:
            raise WireFormatError(f"the archive has no meta.json (it holds {names[:10]})")
        try:
            meta = json.loads(z.read("meta.json").decode("utf-8"))
        except (ValueError, UnicodeDecodeError) as e:
            raise WireFormatError(f"meta.json is not valid JSON ({e})") from None
        if not isinstance(meta, dict):
            raise WireFormatError(f"meta.json must hold a JSON object, got {type(meta).__name__}")
        msg = Message(meta)
        for n in names:
            stem, _, ext = n.rpartition(".")
            if ext == "npy":
                try:
                    msg.arrays[stem] = np.lib.format.read_array(io.BytesIO(z.read(n)), allow_pickle=False)
                except (ValueError, OSError) as e:
                    raise WireFormatError(f"member {n} is not a readable .npy array ({e})") from None
            elif ext == "ply":
                try:
                    msg.meshes[stem] = mesh_from_ply(z.read(n))
                except WireFormatError as e:
                    raise WireFormatError(f"member {n}: {e}") from None
    return msg


__all__ = ["CONTENT_TYPE", "Message", "PROTOCOL", "WireFormatError", "decode", "encode", "mesh_from_ply"]
