"""Serve Meta's SAM 3D Objects to rotenv over HTTP (protocol rotenv-http/1; rotenv's docs/http.md).

Runs inside SAM 3D's own environment (conda, CUDA, pytorch3d) and does NOT import rotenv: that environment
pins its own torch / pytorch3d / kaolin stack, and rotenv's dependencies (MuJoCo, Gymnasium, open3d, ...)
have no business there. The protocol is small enough to speak with numpy and the standard library; this
file carries its own copy of the wire format (rotenv/remote/wire.py) and of the layout conversion.

Set-up (SAM 3D Objects' doc/setup.md, github facebookresearch/sam-3d-objects)::

    git clone https://github.com/facebookresearch/sam-3d-objects && cd sam-3d-objects
    conda env create -f environments/default.yml && conda activate sam3d-objects
    export PIP_EXTRA_INDEX_URL="https://pypi.ngc.nvidia.com https://download.pytorch.org/whl/cu121"
    pip install -e '.[dev]' && pip install -e '.[p3d]'
    export PIP_FIND_LINKS="https://nvidia-kaolin.s3.us-east-2.amazonaws.com/torch-2.5.1_cu121.html"
    pip install -e '.[inference]' && ./patching/hydra
    # checkpoints (gated: request access on huggingface.co/facebook/sam-3d-objects, then `hf auth login`)
    hf download --repo-type model --local-dir checkpoints/hf-download facebook/sam-3d-objects
    mv checkpoints/hf-download/checkpoints checkpoints/hf

    python /path/to/rotenv/examples/sam3d_server.py --sam3d-root . --config checkpoints/hf/pipeline.yaml --port 8765

and, where rotenv runs (the same machine, or through an SSH tunnel ``ssh -L 8765:127.0.0.1:8765 gpu-host``)::

    rotenv sweep --reconstructor http --reconstructor-kwargs '{"url": "http://127.0.0.1:8765", "timeout_s": 300}'

Per view, every requested object is one ``Inference(config)(image, mask, seed, pointmap)`` call
(notebook/inference.py of sam-3d-objects), with the view's point map (rotenv's depth source) passed in
PyTorch3D's camera frame (x left, y up, z forward: ``(-x, -y, z)`` of OpenCV) and NaN where invalid.

What comes back per object (``meta.objects[str(i)]``): rotenv's layout, converted here
(:func:`layout_from_sam3d`): ``obj{i}_R`` (3, 3), ``obj{i}_t`` (3,) metres, ``s`` and the canonical mesh
``obj{i}.ply`` with ``x_cam = s R c + t`` in OpenCV's camera frame, canonical +Z up, bbox-centred, largest
extent 1; and SAM 3D's raw layout under ``"sam3d"`` (``rotation_wxyz``, ``translation``, ``scale``,
PyTorch3D camera frame) for a client that wants to redo the conversion (rotenv's
``rotenv.recon.sam3d.layout_from_sam3d_output`` takes the same fields).

SAM 3D's output convention (notebook/inference.py ``make_scene`` and ``_fix_gaussian_alignment``):
``rotation`` (1, 4) a wxyz quaternion, ``translation`` (1, 3), ``scale`` (1, 3) isotropic, composed with row
vectors in PyTorch3D's camera frame, ``p = (scale * p_local) @ R(q) + translation``; ``p_local`` is Z-up,
and the ``glb`` mesh is exported Y-up by ``to_glb`` (``sam3d_objects/model/backbone/tdfy_dit/utils/postprocessing_utils.py``):
``glb = p_local @ M`` with ``M = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]`` (row vectors), so ``p_local = glb @ M.T``.
"""
from __future__ import annotations

import argparse
import io
import json
import math
import sys
import threading
import traceback
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

PROTOCOL = "rotenv-http/1"
#: SAM 3D's local (Z-up) frame -> its glb's Y-up frame, row vectors as ``to_glb`` writes it: glb = local @ M_LOCAL_TO_GLB
M_LOCAL_TO_GLB = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: PyTorch3D camera <-> OpenCV camera (its own inverse)
F_P3D_CV = np.diag([-1.0, -1.0, 1.0])


# -- the wire format: a ZIP of meta.json, NAME.npy arrays and NAME.ply meshes (rotenv/remote/wire.py)
def read_message(data: bytes) -> tuple[dict, dict]:
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        meta = json.loads(z.read("meta.json").decode("utf-8"))
        arrays = {n[:-4]: np.lib.format.read_array(io.BytesIO(z.read(n)), allow_pickle=False)
                  for n in z.namelist() if n.endswith(".npy")}
    return meta, arrays


def _ply_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i4")
    head = ("ply\nformat binary_little_endian 1.0\n"
            f"element vertex {len(v)}\nproperty double x\nproperty double y\nproperty double z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    rec = np.empty(len(f), dtype=[("n", "u1"), ("idx", "<i4", (3,))])
    rec["n"], rec["idx"] = 3, f
    return head + v.tobytes() + rec.tobytes()


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write_message(meta: dict, arrays: dict, meshes: dict) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as z:
        z.writestr("meta.json", json.dumps(_clean(meta), allow_nan=False))
        for name, a in arrays.items():
            b = io.BytesIO()
            np.lib.format.write_array(b, np.asarray(a), allow_pickle=False)
            z.writestr(f"{name}.npy", b.getvalue())
        for name, (v, f) in meshes.items():
            z.writestr(f"{name}.ply", _ply_bytes(v, f))
    return buf.getvalue()


# -- SAM 3D's output -> rotenv's layout
def _numpy(x) -> np.ndarray:
    if hasattr(x, "detach"):  # a torch tensor
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a unit wxyz quaternion (Hamilton; as pytorch3d.transforms.quaternion_to_matrix)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _glb_arrays(glb) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(glb, "dump") and not hasattr(glb, "faces"):  # a trimesh.Scene: one mesh of it all
        glb = glb.dump(concatenate=True)
    return np.asarray(glb.vertices, dtype=np.float64), np.asarray(glb.faces, dtype=np.int64)


def layout_from_sam3d(output: dict):
    """``(canonical_vertices (V, 3), faces (F, 3), R (3, 3), t (3,), s)`` in rotenv's convention (OpenCV
    camera frame, column vectors, ``x = s R c + t``, canonical +Z up, bbox-centred, largest extent 1) from
    SAM 3D's output dict (``rotation``, ``translation``, ``scale``, ``glb``)."""
    q = _numpy(output["rotation"]).reshape(4)
    t_p3d = _numpy(output["translation"]).reshape(3)
    scale = _numpy(output["scale"]).reshape(3)
    if not np.allclose(scale, scale[0], rtol=1e-6):
        raise ValueError(f"SAM 3D scale {scale.tolist()} is not isotropic")
    s = float(scale[0])
    glb_v, faces = _glb_arrays(output["glb"])
    local = glb_v @ M_LOCAL_TO_GLB.T  # M is a rotation: its inverse is its transpose
    R_q = quat_wxyz_to_matrix(q)
    lo, hi = local.min(axis=0), local.max(axis=0)
    centre, ext = (lo + hi) / 2, float((hi - lo).max())
    canon = (local - centre) / ext
    # p_p3d = (s * local) @ R_q + t  ->  x_cv = F p_p3d = s ext (F R_q^T) c + F (s R_q^T centre + t)
    R = F_P3D_CV @ R_q.T
    t = F_P3D_CV @ (s * centre @ R_q + t_p3d)
    return canon, faces, R, t, s * ext, {"rotation_wxyz": q.tolist(), "translation": t_p3d.tolist(),
                                         "scale": scale.tolist()}


def pointmap_p3d(points_cam: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """rotenv's point map (OpenCV camera, metres) as SAM 3D wants it: PyTorch3D's camera, NaN where invalid."""
    p = np.asarray(points_cam, dtype=np.float32) * np.array([-1.0, -1.0, 1.0], dtype=np.float32)
    p[~np.asarray(valid, dtype=bool)] = np.nan
    return p


# -- the server
class Sam3dServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, inference, host: str = "127.0.0.1", port: int = 8765, seed: int = 42,
                 to_tensor=None) -> None:
        self.inference, self.seed = inference, seed
        self.to_tensor = to_tensor or (lambda a: a)
        self.lock = threading.Lock()
        super().__init__((host, port), _Handler)

    @property
    def url(self) -> str:
        return f"http://{self.server_address[0]}:{self.server_address[1]}"

    def reconstruct(self, meta: dict, arrays: dict) -> bytes:
        rgb, instance = arrays["rgb"], arrays["instance"]
        pointmap = self.to_tensor(pointmap_p3d(arrays["points_cam"], arrays["valid"]))
        objects, out_arrays, meshes = {}, {}, {}
        for i in meta["indices"]:
            try:
                with self.lock:  # one GPU model: one call at a time
                    output = self.inference(rgb, instance == i + 1, seed=self.seed, pointmap=pointmap)
                canon, faces, R, t, s, raw = layout_from_sam3d(output)
                objects[str(i)] = {"s": s, "sam3d": raw}
                out_arrays[f"obj{i}_R"], out_arrays[f"obj{i}_t"] = R, t
                meshes[f"obj{i}"] = (canon, faces)
            except Exception as e:  # noqa: BLE001 - marks this object invalid in rotenv, with the reason
                objects[str(i)] = {"error": f"{type(e).__name__}: {e}"}
        return write_message({"objects": objects}, out_arrays, meshes)


class _Handler(BaseHTTPRequestHandler):
    server: Sam3dServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):  # noqa: A002
        pass

    def _send(self, code: int, body: bytes, ctype: str) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def do_GET(self) -> None:  # noqa: N802
        if self.path.rstrip("/") != "/info":
            self._send(404, b'{"error": "try GET /info"}', "application/json")
            return
        info = {"protocol": PROTOCOL, "family": "reconstructor", "name": "sam3d", "options": {"seed": self.server.seed},
                "uses_privileged": False, "batched": True}
        self._send(200, json.dumps(info).encode(), "application/json")

    def do_POST(self) -> None:  # noqa: N802
        body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
        if self.path.rstrip("/") != "/reconstruct":
            self._send(404, b'{"error": "POST /reconstruct"}', "application/json")
            return
        try:
            meta, arrays = read_message(body)
        except Exception as e:  # noqa: BLE001
            self._send(400, json.dumps({"error": f"malformed request: {e}"}).encode(), "application/json")
            return
        try:
            out = self.server.reconstruct(meta, arrays)
        except Exception as e:  # noqa: BLE001
            self._send(500, json.dumps({"error": f"{type(e).__name__}: {e}",
                                        "traceback": traceback.format_exc(limit=5)}).encode(), "application/json")
            return
        self._send(200, out, "application/zip")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Serve SAM 3D Objects to rotenv (rotenv-http/1).")
    p.add_argument("--sam3d-root", required=True, help="the sam-3d-objects checkout (its notebook/ has inference.py)")
    p.add_argument("--config", default="checkpoints/hf/pipeline.yaml", help="pipeline.yaml of the checkpoint")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8765)
    p.add_argument("--seed", type=int, default=42, help="SAM 3D's sampling seed (the same for every call)")
    p.add_argument("--compile", action="store_true", help="torch.compile the model (slow start, faster calls)")
    a = p.parse_args(argv)
    root = Path(a.sam3d_root).resolve()
    sys.path.insert(0, str(root / "notebook"))
    import torch
    from inference import Inference  # sam-3d-objects/notebook/inference.py

    config = Path(a.config) if Path(a.config).is_absolute() else root / a.config
    if not config.is_file():
        p.error(f"--config {config}: no such file (download the checkpoints, see this file's docstring)")
    inference = Inference(str(config), compile=a.compile)
    server = Sam3dServer(inference, a.host, a.port, a.seed, to_tensor=lambda x: torch.from_numpy(x).cuda())
    print(f"SAM 3D Objects at {server.url} (rotenv: reconstructor='http', url={server.url}); Ctrl-C stops",
          flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
