"""SAM 3D Objects (rotenv.recon.sam3d): ``layout_from_sam3d_output`` on outputs made from the simulator's truth
by an independent forward conversion into SAM 3D's conventions returns the truth; wrong conventions
(quaternion order, matrix transposed, camera frame mirrored, glb read as Z-up) are caught; the reconstructor
runs end to end on a stand-in ``Inference`` with the real call signature and output format; the errors
without weights or CUDA."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from helpers import axis_action, make_env, to_sam3d_output
from rotenv.errors import MissingDependencyError, MissingWeightsError, NeedsCudaError
from rotenv.observation import PointMap
from rotenv.recon.sam3d import Sam3dConfig, Sam3dReconstructor, layout_from_sam3d_output, pointmap_for_sam3d
from rotenv.registry import RECONSTRUCTORS


F = np.diag([-1.0, -1.0, 1.0])  # OpenCV <-> PyTorch3D camera (x left, y up)


@pytest.fixture(scope="module")
def truths():
    env = make_env(reconstructor="oracle", width=160, height=120, gar=False)
    try:
        env.reset(seed=3)
        env.step(axis_action("roll", 17))  # a rotated view: poses that are not axis-aligned
        return env.last_truth
    finally:
        env.close()


def test_layout_from_sam3d_output_returns_the_truth(truths):
    assert len(truths) >= 2
    for o in truths:
        C = np.asarray(o.canonical_mesh.vertices, dtype=np.float64)
        ext = C.max(0) - C.min(0)
        assert abs(ext.max() - 1.0) < 1e-9 and np.abs(C.max(0) + C.min(0)).max() < 1e-9  # rotenv's canonical frame
        out = to_sam3d_output(C, o.canonical_mesh.faces, o.R_cam_obj, o.t_cam_obj, o.scale_m)
        mesh, R, t, s = layout_from_sam3d_output(out)
        ang = Rotation.from_matrix(R.T @ o.R_cam_obj).magnitude()
        assert ang < 1e-9, (o.name, ang)
        assert np.abs(t - o.t_cam_obj).max() < 1e-12 and abs(s - o.scale_m) < 1e-12 * o.scale_m
        assert np.abs(np.asarray(mesh.vertices) - C).max() < 1e-12
        assert np.array_equal(mesh.faces, o.canonical_mesh.faces)


@pytest.mark.parametrize("wrong", ["xyzw", "transposed", "opencv_frame", "glb_zup"])
def test_a_wrong_convention_is_caught(truths, wrong):
    errs = []
    for o in truths:
        C = np.asarray(o.canonical_mesh.vertices, dtype=np.float64)
        mesh, R, t, s = layout_from_sam3d_output(
            to_sam3d_output(C, o.canonical_mesh.faces, o.R_cam_obj, o.t_cam_obj, o.scale_m, wrong=wrong))
        placed = s * np.asarray(mesh.vertices) @ R.T + t
        errs.append(np.abs(placed - (o.scale_m * C @ o.R_cam_obj.T + o.t_cam_obj)).max())
    # every object lands centimetres (or more) from where it is: far above the 1e-12 of the right convention
    assert min(errs) > 5e-3, (wrong, errs)


def test_bad_outputs_are_refused(truths):
    from rotenv.errors import ReconstructionFailed

    o = truths[0]
    out = to_sam3d_output(np.asarray(o.canonical_mesh.vertices), o.canonical_mesh.faces, o.R_cam_obj,
                          o.t_cam_obj, o.scale_m)
    with pytest.raises(ReconstructionFailed, match="isotropic"):
        layout_from_sam3d_output({**out, "scale": torch.tensor([[1.0, 1.0, 2.0]])})
    with pytest.raises(ReconstructionFailed, match=r"lacks \['glb'\]"):
        layout_from_sam3d_output({k: v for k, v in out.items() if k != "glb"})
    with pytest.raises(ReconstructionFailed, match="NaN"):
        layout_from_sam3d_output({**out, "translation": torch.tensor([[np.nan, 0.0, 0.0]])})


def test_pointmap_is_passed_in_pytorch3d_camera_frame_with_nan():
    pts = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3) + 1
    valid = np.array([[True, False, True], [True, True, False]])
    p = pointmap_for_sam3d(PointMap(np.where(valid[..., None], pts, 0), valid, np.eye(3)))
    assert np.array_equal(p[valid], pts[valid] * np.array([-1, -1, 1], np.float32))
    assert np.isnan(p[~valid]).all() and p.dtype == np.float32


class StandInInference:
    """SAM 3D's ``Inference`` as far as rotenv sees it: the call signature of ``notebook/inference.py``
    ``Inference.__call__`` and the output dict of ``InferencePipelinePointMap.run`` (rotation wxyz (1, 4),
    translation (1, 3), scale (1, 3), glb Y-up trimesh, pointmap (H, W, 3)). It answers with the truth of the
    object whose centre is nearest the masked points (converted back from PyTorch3D's frame)."""

    def __init__(self, holder: dict) -> None:
        self.holder = holder
        self.calls = 0

    def __call__(self, image, mask, seed=None, pointmap=None, export_usd_path=None, usd_scale_factor=100.0,
                 embed_textures=True) -> dict:
        assert image.dtype == np.uint8 and image.ndim == 3 and mask.dtype == bool and mask.shape == image.shape[:2]
        assert isinstance(pointmap, torch.Tensor) and tuple(pointmap.shape) == image.shape[:2] + (3,)
        pm = pointmap.numpy()[mask]
        pm = pm[np.isfinite(pm).all(axis=1)]
        centre_cv = pm.mean(axis=0) @ F
        truth = self.holder["env"].last_truth
        o = min(truth, key=lambda o: np.linalg.norm(o.t_cam_obj - centre_cv))
        assert np.linalg.norm(o.t_cam_obj - centre_cv) < o.scale_m  # the points are where the object is
        self.calls += 1
        out = to_sam3d_output(np.asarray(o.canonical_mesh.vertices, dtype=np.float64), o.canonical_mesh.faces,
                              o.R_cam_obj, o.t_cam_obj, o.scale_m)
        return {**out, "pointmap": pointmap, "pointmap_colors": torch.zeros_like(pointmap)}


def test_sam3d_reconstructor_end_to_end_in_the_env():
    holder: dict = {}
    stand_in = StandInInference(holder)
    RECONSTRUCTORS.register("sam3d_standin", lambda: Sam3dReconstructor(inference=stand_in), source="tests")
    try:
        env = make_env(reconstructor="sam3d_standin", width=160, height=120, gar=False)
        holder["env"] = env
        try:
            _, info0 = env.reset(seed=3)
            _, _, _, _, info = env.step(axis_action("yaw", 15))
            truth = env.last_truth
        finally:
            env.close()
    finally:
        RECONSTRUCTORS.unregister("sam3d_standin")
    v = info["valid"]
    assert v.sum() >= 1 and stand_in.calls >= 2 * v.sum()
    for i in np.flatnonzero(v):  # the layouts are the truth: zero drift through the whole pipeline
        assert Rotation.from_matrix(info["layout_R"][i].T @ truth[i].R_cam_obj).magnitude() < 1e-9
        assert np.abs(info["layout_t"][i] - truth[i].t_cam_obj).max() < 1e-12
    assert np.nanmax(info["rot_err_deg"][v]) < 1e-6 and np.nanmax(info["trans_drift"][v]) < 1e-9


def test_sam3d_without_weights_or_cuda_says_what_it_needs(tmp_path, monkeypatch):
    monkeypatch.delenv("ROTENV_SAM3D_CONFIG", raising=False)
    with pytest.raises(MissingDependencyError, match="sam3d_objects.*facebookresearch/sam-3d-objects"):
        RECONSTRUCTORS.make("sam3d")
    from rotenv.observation import Observation

    obs = Observation(rgb=np.zeros((4, 4, 3), np.uint8), instance=np.ones((4, 4), np.int32), K=np.eye(3),
                      n_objects=1).with_point_map(PointMap.from_depth(np.ones((4, 4)), np.eye(3)))
    with pytest.raises(MissingWeightsError, match="ROTENV_SAM3D_CONFIG"):
        Sam3dReconstructor().reconstruct(obs, 0)
    with pytest.raises(MissingWeightsError, match="no SAM 3D config"):
        Sam3dReconstructor(Sam3dConfig(config=str(tmp_path / "pipeline.yaml"))).reconstruct(obs, 0)
    cfg = tmp_path / "checkpoints" / "hf" / "pipeline.yaml"
    cfg.parent.mkdir(parents=True)
    cfg.write_text("_target_: x\n")
    if not torch.cuda.is_available():
        monkeypatch.setenv("ROTENV_SAM3D_CONFIG", str(cfg))
        with pytest.raises(NeedsCudaError, match="CUDA only"):
            Sam3dReconstructor().reconstruct(obs, 0)
