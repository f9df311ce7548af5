"""examples/sam3d_server.py, the SAM 3D Objects server that runs in SAM 3D's own environment, checked here
with an Inference stand-in that returns SAM 3D's output format (sam-3d-objects notebook/inference.py:
``rotation`` (1, 4) wxyz, ``translation`` (1, 3), ``scale`` (1, 3) torch tensors, ``glb`` a Y-up trimesh,
``p = (scale * p_local) @ R(q) + translation`` in PyTorch3D's camera frame) made from the simulator's truth,
through real HTTP to rotenv's client; and its conversion against rotenv's ``layout_from_sam3d_output``."""
from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from helpers import axis_action, make_env, to_sam3d_output
from rotenv.observation import Observation
from rotenv.recon.http import HttpReconstructor
from rotenv.recon.sam3d import layout_from_sam3d_output
from rotenv.remote.client import HttpClientConfig


EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "sam3d_server.py"
F = np.diag([-1.0, -1.0, 1.0])        # OpenCV <-> PyTorch3D camera
M = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # SAM 3D's to_glb: glb = local @ M (row vectors)


def _load_example():
    spec = importlib.util.spec_from_file_location("sam3d_server_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_example_does_not_import_rotenv():
    tree = ast.parse(EXAMPLE.read_text())
    names = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not any(str(m).split(".")[0] == "rotenv" for m in names), names


class FakeSam3d:
    """``Inference(config)(image, mask, seed, pointmap)``'s output for the object under ``mask``, built
    from the truth in SAM 3D's convention; its local frame is scaled and offset (``k``, ``c0``) as SAM 3D's
    normalisation leaves it, so the server's re-centring is exercised."""

    def __init__(self, truth, instance, k=0.8, c0=(0.02, -0.01, 0.03)):
        self.truth, self.instance, self.k, self.c0 = truth, instance, k, np.asarray(c0)
        self.calls = []

    def __call__(self, image, mask, seed=None, pointmap=None):
        assert image.dtype == np.uint8 and image.shape[2] == 3 and mask.dtype == bool
        self.calls.append((seed, pointmap))
        i = int(np.bincount(self.instance[mask]).argmax()) - 1
        o = self.truth[i]
        C = np.asarray(o.canonical_mesh.vertices, dtype=np.float64)
        local = self.k * C + self.c0
        s = o.scale_m / self.k
        R_q = o.R_cam_obj.T @ F                      # row form: x_cv_row @ F = p3d_row
        t = (-s * self.c0 @ o.R_cam_obj.T + o.t_cam_obj) @ F
        xyzw = Rotation.from_matrix(R_q).as_quat()
        wxyz = np.r_[xyzw[3], xyzw[:3]]
        # the forward model as SAM 3D composes it, checked on the spot: p = (s local) R(q) + t, x_cv = F p
        R_from_q = Rotation.from_quat(xyzw).as_matrix()
        p3d = (s * local) @ R_from_q + t
        np.testing.assert_allclose(p3d @ F, o.scale_m * C @ o.R_cam_obj.T + o.t_cam_obj, atol=1e-12)
        return {"rotation": torch.tensor(wxyz[None], dtype=torch.float64),
                "translation": torch.tensor(t[None], dtype=torch.float64),
                "scale": torch.tensor(np.full((1, 3), s), dtype=torch.float64),
                "glb": trimesh.Trimesh(local @ M, o.canonical_mesh.faces, process=False)}


@pytest.fixture
def view():
    env = make_env(reconstructor="oracle", num_objects=4)
    try:
        env.reset(seed=3)
        env.step(axis_action("roll", 15))
        yield env, env._last_pair["cur"]  # the view's pipeline output (its point map)
    finally:
        env.close()


def test_example_server_returns_the_truth_in_rotenv_convention(view):
    env, v = view
    mod = _load_example()
    truth = env.last_truth
    obs0 = env.protocol.observe()[0]
    obs = Observation(obs0.rgb, obs0.instance, env.intrinsics.K, len(truth)).with_point_map(v.point_map)
    fake = FakeSam3d(truth, obs.instance)
    srv = mod.Sam3dServer(fake, port=0, seed=7)
    import threading

    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        client = HttpReconstructor(HttpClientConfig(url=srv.url))
        assert client.uses_privileged is False
        idx = [i for i in range(len(truth)) if obs.mask(i).sum() > 0]
        out = client.reconstruct_view(obs, idx)
    finally:
        srv.shutdown()
        srv.server_close()
    assert len(idx) >= 3 and len(fake.calls) == len(idx) and all(c[0] == 7 for c in fake.calls)
    pm = fake.calls[0][1]  # the point map as SAM 3D wants it: PyTorch3D's camera, NaN where invalid
    valid = v.point_map.valid
    assert np.isnan(pm[~valid]).all()
    np.testing.assert_array_equal(pm[valid], v.point_map.points_cam[valid] * [-1, -1, 1])
    for i in idx:
        r, o = out[i], truth[i]
        assert not isinstance(r, BaseException), r
        np.testing.assert_allclose(r.R, o.R_cam_obj, atol=1e-9)
        np.testing.assert_allclose(r.t, o.t_cam_obj, atol=1e-9)
        assert abs(r.s - o.scale_m) < 1e-12
        C = np.asarray(o.canonical_mesh.vertices)
        placed = r.s * np.asarray(r.canonical_mesh.vertices) @ r.R.T + r.t
        np.testing.assert_allclose(placed, o.scale_m * C @ o.R_cam_obj.T + o.t_cam_obj, atol=1e-9)
        ext = np.ptp(np.asarray(r.canonical_mesh.vertices), axis=0)
        assert abs(ext.max() - 1) < 1e-12 and np.abs(np.asarray(r.canonical_mesh.bounds).sum(0)).max() < 1e-12


def test_a_transposed_or_mirrored_convention_is_caught(view):
    """The check above fails for the two usual mistakes (column- instead of row-vector composition; the
    glb's Y-up taken as Z-up), so it can tell them apart from the right conversion."""
    env, _ = view
    mod = _load_example()
    o = env.last_truth[0]
    out = FakeSam3d(env.last_truth, np.ones((2, 2), np.int64))(np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), bool))
    _, _, R, _, _, _ = mod.layout_from_sam3d(out)
    np.testing.assert_allclose(R, o.R_cam_obj, atol=1e-9)
    transposed = dict(out, rotation=out["rotation"] * torch.tensor([[1.0, -1, -1, -1]], dtype=torch.float64))
    assert np.abs(mod.layout_from_sam3d(transposed)[2] - o.R_cam_obj).max() > 1e-3
    zup = dict(out, glb=trimesh.Trimesh(np.asarray(out["glb"].vertices) @ M.T, out["glb"].faces, process=False))
    assert np.abs(mod.layout_from_sam3d(zup)[2] - o.R_cam_obj).max() > 1e-3 or \
        np.abs(np.asarray(mod.layout_from_sam3d(zup)[0]) - (np.asarray(o.canonical_mesh.vertices))).max() > 1e-3


@pytest.fixture(scope="module")
def truths():
    env = make_env(reconstructor="oracle", width=160, height=120, gar=False)
    try:
        env.reset(seed=3)
        env.step(axis_action("roll", 17))  # a rotated view: poses that are not axis-aligned
        return env.last_truth
    finally:
        env.close()


def test_the_example_server_converts_as_layout_from_sam3d_output(truths):
    """examples/sam3d_server.py carries its own copy of the conversion (it runs in SAM 3D's environment,
    without rotenv): on the same SAM 3D outputs both give the same canonical mesh and layout."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "sam3d_server.py"
    spec = importlib.util.spec_from_file_location("sam3d_server_example_conv", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    for tr in truths:
        C = np.asarray(tr.canonical_mesh.vertices, dtype=np.float64)
        out = to_sam3d_output(C, np.asarray(tr.canonical_mesh.faces), tr.R_cam_obj, tr.t_cam_obj, tr.scale_m)
        mesh, R, t, s = layout_from_sam3d_output(out)
        canon, faces, R_ex, t_ex, s_ex, _ = example.layout_from_sam3d(out)
        assert np.array_equal(np.asarray(faces), np.asarray(mesh.faces))
        assert np.abs(canon - mesh.vertices).max() < 1e-12
        assert np.abs(R_ex - R).max() < 1e-12 and np.abs(t_ex - t).max() < 1e-12 and abs(s_ex - s) < 1e-12
