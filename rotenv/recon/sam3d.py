"""``reconstructor="sam3d"``: Meta's SAM 3D Objects, and the conversion of its output to rotenv's conventions.

SAM 3D Objects (github facebookresearch/sam-3d-objects) is called as in its ``demo.py``::

    from inference import Inference              # <repo>/notebook/inference.py
    inference = Inference("<repo>/checkpoints/hf/pipeline.yaml", compile=False)
    output = inference(image, mask, seed=42, pointmap=pointmap)

``image`` (H, W, 3) uint8, ``mask`` (H, W) bool, ``pointmap`` a (H, W, 3) float tensor in **PyTorch3D's camera
frame** (x left, y up, z forward: ``(-x, -y, z)`` of OpenCV; ``camera_to_pytorch3d_camera`` in
``sam3d_objects/pipeline/inference_pipeline_pointmap.py`` rotates its own depth model's points the same way),
NaN where there is no point. :func:`pointmap_for_sam3d` makes it from a rotenv point map.

The output dict (``InferencePipelinePointMap.run``) holds, among others:

* ``rotation`` (1, 4): a unit quaternion, **wxyz** (PyTorch3D's ``quaternion_to_matrix`` convention);
* ``translation`` (1, 3), ``scale`` (1, 3) (isotropic: the three entries are equal);
* ``glb``: a ``trimesh.Trimesh`` exported **Y-up**: ``to_glb`` in
  ``sam3d_objects/model/backbone/tdfy_dit/utils/postprocessing_utils.py`` does
  ``vertices = vertices @ [[1, 0, 0], [0, 0, -1], [0, 1, 0]]`` on the Z-up local mesh (roughly in
  [-0.5, 0.5]^3), so ``p_zup = p_glb @ M.T``.

The layout maps the Z-up local mesh into the PyTorch3D camera frame with PyTorch3D's row-vector
``Transform3d().scale(s).rotate(R(q)).translate(t)`` (``compose_transform``, as ``SceneVisualizer.
object_pointcloud`` applies it): ``p_p3d = (s p_zup) R(q) + t``. :func:`layout_from_sam3d_output` turns that into
rotenv's ``X = s R C + t`` (OpenCV camera frame, column vectors, canonical mesh ``C`` Z-up, bounding-box centred,
largest extent 1, so inside [-0.5, 0.5]^3, and ``s`` the object's largest extent in metres):

    with F = diag(-1, -1, 1) (PyTorch3D <-> OpenCV camera), c, e = bbox centre and largest extent of p_zup,
    C = (p_zup - c) / e,  R = F R(q)^T,  s = s_sam e,  t = F (s_sam R(q)^T c + t_sam).

The model itself needs CUDA, pytorch3d and its own environment; :class:`Sam3dReconstructor` loads it lazily
from ``config`` (``$ROTENV_SAM3D_CONFIG``) and the repository's ``notebook`` folder (``repo``,
``$ROTENV_SAM3D_REPO``), or takes a ready ``inference`` callable with the same signature and output.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from rotenv.config import options_config
from rotenv.errors import InvalidConfigError
from rotenv.errors import MissingWeightsError, NeedsCudaError
from rotenv.observation import Observation, PointMap
from rotenv.recon.base import ObjectRecon
from rotenv.errors import ReconstructionFailed

CONFIG_ENV = "ROTENV_SAM3D_CONFIG"
REPO_ENV = "ROTENV_SAM3D_REPO"
#: PyTorch3D camera frame <-> OpenCV camera frame (its own inverse)
F_P3D_CV = np.diag([-1.0, -1.0, 1.0])
#: SAM 3D's glb export: row vectors, ``p_yup = p_zup @ M_ZUP_TO_YUP``
M_ZUP_TO_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
OUTPUT_KEYS = ("rotation", "translation", "scale", "glb")


def _np(x: Any) -> np.ndarray:
    """A tensor (any device) or array-like as a float64 numpy array."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def quaternion_wxyz_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion, scalar first (normalised here) -> (3, 3) rotation for column vectors, as
    PyTorch3D's ``quaternion_to_matrix``."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q_wxyz, dtype=np.float64).reshape(4)
    n = np.linalg.norm(q)
    if not (np.isfinite(n) and n > 0):
        raise ReconstructionFailed(f"SAM 3D rotation {q.tolist()} is not a quaternion")
    return Rotation.from_quat(np.roll(q / n, -1)).as_matrix()  # scipy's order is scalar last (x, y, z, w)


def pointmap_for_sam3d(point_map: PointMap) -> np.ndarray:
    """(H, W, 3) float32 point map in PyTorch3D's camera frame (``(-x, -y, z)`` of OpenCV), NaN where invalid."""
    p = np.asarray(point_map.points_cam, dtype=np.float32) * np.array([-1.0, -1.0, 1.0], np.float32)
    return np.where(point_map.valid[..., None], p, np.float32(np.nan)).astype(np.float32)


def layout_from_sam3d_output(output: dict) -> tuple[trimesh.Trimesh, np.ndarray, np.ndarray, float]:
    """``(canonical_mesh, R, t, s)`` in rotenv's conventions from a SAM 3D Objects output dict (module
    docstring): ``R`` (3, 3) camera (OpenCV) <- canonical, ``t`` (3,) metres, ``s`` the largest extent (metres),
    canonical mesh Z-up, bbox-centred, largest extent 1. Raises :class:`ReconstructionFailed` on a missing key,
    a non-isotropic or non-positive scale or an empty mesh."""
    missing = [k for k in OUTPUT_KEYS if k not in output]
    if missing:
        raise ReconstructionFailed(f"SAM 3D output lacks {missing}; it has {sorted(output)}")
    q = _np(output["rotation"]).reshape(-1)
    t_sam = _np(output["translation"]).reshape(-1)
    s3 = _np(output["scale"]).reshape(-1)
    if q.shape != (4,) or t_sam.shape != (3,) or s3.shape not in ((3,), (1,)):
        raise ReconstructionFailed(f"SAM 3D layout shapes rotation {q.shape}, translation {t_sam.shape}, scale "
                                   f"{s3.shape}; expected (1, 4), (1, 3), (1, 3)")
    if not np.isfinite(np.concatenate([q, t_sam, s3])).all():
        raise ReconstructionFailed("SAM 3D layout contains NaN or inf")
    s_sam = float(s3[0])
    if not s_sam > 0 or np.abs(s3 - s_sam).max() > 1e-6 * s_sam:
        raise ReconstructionFailed(f"SAM 3D scale {s3.tolist()} is not isotropic and positive")
    glb = output["glb"]
    if isinstance(glb, trimesh.Scene):
        glb = glb.to_geometry() if hasattr(glb, "to_geometry") else glb.dump(concatenate=True)
    if glb is None or len(getattr(glb, "faces", ())) == 0:
        raise ReconstructionFailed("SAM 3D returned no mesh (glb is empty)")
    p_zup = np.asarray(glb.vertices, dtype=np.float64) @ M_ZUP_TO_YUP.T
    lo, hi = p_zup.min(axis=0), p_zup.max(axis=0)
    c, e = 0.5 * (lo + hi), float((hi - lo).max())
    if not e > 0:
        raise ReconstructionFailed("SAM 3D mesh has zero extent")
    canonical = trimesh.Trimesh((p_zup - c) / e, np.asarray(glb.faces), process=False)
    Rq = quaternion_wxyz_to_matrix(q)
    R = F_P3D_CV @ Rq.T
    t = F_P3D_CV @ (s_sam * Rq.T @ c + t_sam)
    return canonical, R, t, s_sam * e


@dataclass(frozen=True)
class Sam3dConfig:
    """Options of ``reconstructor="sam3d"``.

    Attributes:
        config: SAM 3D Objects' ``pipeline.yaml`` (e.g. ``<repo>/checkpoints/hf/pipeline.yaml``); "" =
            ``$ROTENV_SAM3D_CONFIG``.
        repo: the sam-3d-objects checkout whose ``notebook/inference.py`` defines ``Inference``; "" =
            ``$ROTENV_SAM3D_REPO``, else three folders above ``config``.
        seed: the seed passed per call (SAM 3D samples).
        compile: ``Inference(..., compile=...)``.
    """

    config: str = ""
    repo: str = ""
    seed: int = 42
    compile: bool = False

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise InvalidConfigError(f"seed must be >= 0, got {self.seed}")


class Sam3dReconstructor:
    """SAM 3D Objects per object: the image, the object's mask and the point map (PyTorch3D frame) in, the
    layout converted by :func:`layout_from_sam3d_output` out. CUDA only; loaded on first use."""

    name = "sam3d"
    summary = 'Meta SAM 3D Objects (CUDA, its own environment; config= or $ROTENV_SAM3D_CONFIG)'
    requires = ('sam3d_objects', 'pytorch3d')
    install = "SAM 3D Objects' own environment (github facebookresearch/sam-3d-objects: conda, CUDA, pytorch3d; not on PyPI), with rotenv installed into it; see docs/adapters.md"
    options = Sam3dConfig

    def __init__(self, config: Sam3dConfig | None = None, /, *, inference: Any = None, **options) -> None:
        self.config = options_config(Sam3dConfig, config, options, "reconstructor 'sam3d' options")
        self._inference = inference

    def _load(self):
        cfg = self.config
        path = cfg.config or os.environ.get(CONFIG_ENV, "")
        if not path:
            raise MissingWeightsError(f"reconstructor 'sam3d' needs SAM 3D Objects' pipeline.yaml: pass "
                                      f"reconstructor_kwargs={{'config': '<sam-3d-objects>/checkpoints/hf/pipeline.yaml'}} "
                                      f"or set ${CONFIG_ENV} (checkpoints: facebook/sam-3d-objects on the Hugging Face "
                                      "hub). It runs in SAM 3D's own environment (conda, CUDA, pytorch3d; rotenv's "
                                      "extra 'sam3d' installs nothing: see docs/adapters.md)")
        path = Path(path).expanduser()
        if not path.is_file():
            raise MissingWeightsError(f"reconstructor 'sam3d': no SAM 3D config at {path} (config= or ${CONFIG_ENV})")
        import torch

        if not torch.cuda.is_available():
            raise NeedsCudaError(f"reconstructor 'sam3d': SAM 3D Objects runs on CUDA only and "
                                 f"torch.cuda.is_available() is False here (torch {torch.__version__}); run it on a GPU "
                                 f"machine, or behind `rotenv serve` there")
        repo = Path(cfg.repo or os.environ.get(REPO_ENV, "") or path.parents[2]).expanduser()
        nb = repo / "notebook"
        if not (nb / "inference.py").is_file():
            raise MissingWeightsError(f"reconstructor 'sam3d': {nb / 'inference.py'} not found; give repo= (or "
                                      f"${REPO_ENV}) the sam-3d-objects checkout")
        if str(nb) not in sys.path:
            sys.path.insert(0, str(nb))
        from inference import Inference  # noqa: PLC0415  (SAM 3D's own module, on its notebook path)

        return Inference(str(path), compile=cfg.compile)

    @property
    def inference(self):
        if self._inference is None:
            self._inference = self._load()
        return self._inference

    def reconstruct(self, observation: Observation, i: int) -> ObjectRecon:
        if observation.point_map is None:
            raise ReconstructionFailed("sam3d needs the point map")
        mask = observation.mask(i)
        if not mask.any():
            raise ReconstructionFailed(f"object {i} has an empty mask")
        import torch

        pointmap = torch.from_numpy(pointmap_for_sam3d(observation.point_map))
        out = self.inference(np.asarray(observation.rgb), mask, seed=self.config.seed, pointmap=pointmap)
        if not isinstance(out, dict):
            raise ReconstructionFailed(f"SAM 3D returned {type(out).__name__}, expected its output dict")
        mesh, R, t, s = layout_from_sam3d_output(out)
        return ObjectRecon(mesh, R, t, s)

    def close(self) -> None:
        self._inference = None


__all__ = ["CONFIG_ENV", "F_P3D_CV", "M_ZUP_TO_YUP", "REPO_ENV", "Sam3dConfig", "Sam3dReconstructor",
           "layout_from_sam3d_output", "pointmap_for_sam3d", "quaternion_wxyz_to_matrix"]
