"""``reconstructor="learned"``: a small PointNet that reads one object's masked point-map points and colours.

What it sees, per object (nothing else: no truth, no gravity, no camera motion): ``n_points`` points of the
object's mask in the current camera frame (OpenCV axes, metres; seeded subsample of
:meth:`Observation.object_points`) and their RGB. It predicts

* the object label: which object-set entry (``box``, ``book``, ``can`` ... ``example_drill``) it is;
* the rotation camera <- canonical, as the 6D continuous representation of Zhou et al. (2019, "On the
  continuity of rotation representations in neural networks"): two 3-vectors turned into R by Gram-Schmidt;
* the canonical origin (bbox centre) as an offset from the input points' centroid, camera frame, metres;
* the canonical bbox extents as log metres per canonical axis; ``s`` = the largest, the normalised extents
  are ``extents / s``.

Architecture (why): a PointNet (Qi et al. 2017) -- a per-point MLP, a max pool, an MLP head. The input is a
small unordered set of 3D points whose colours and shape identify the object; a PointNet is permutation
invariant, tolerant of missing points (the max pool keeps the strongest responses), and fast on a CPU (a few
dense layers on (B, P, 6)), which is what the <= 10 ms/object inference and the ~10 min CPU training budget
allow. Per-point input: ``(p - centroid) / norm_m`` (metric, so size stays visible) and ``rgb / 255 - 0.5``;
the head also gets the centroid's viewing direction and distance (what side of the object the camera sees).
No normalisation layers: batch statistics would make the per-view output depend on the batch.

Canonical mesh: a closed template per label -- the entry's procedural kind at its parameter-range midpoints
(:data:`rotenv.sim.shapes.OBJECT_KINDS`), the drill from its mesh file -- canonicalised
(:func:`rotenv.sim.canonical.canonicalize`), cached, and scaled per axis so its bbox has the predicted
normalised extents (largest exactly 1, centred, +Z up, inside [-0.5, 0.5]^3). The layout is
``X = s * R @ C + t`` (:mod:`rotenv.recon.base`).

Symmetry in training (:func:`rotation_loss`): ``none`` -- the full rotation counts; ``z2`` (box, book) -- the
smaller of the losses to R and to R Rz(pi); ``axial_z`` (can, bowl, bottle, cup) -- only canonical +Z,
``R e_z``, counts. Every kind also gets the tilt term on ``R e_z``, which is invariant under all three.

Determinism: the subsample of object ``i`` uses ``numpy.random.default_rng(i)``; the network has no
randomness at inference; one view's objects are one batched forward (:meth:`reconstruct_view`).
"""
from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
import trimesh

from rotenv.errors import InvalidConfigError, RotenvInputError

#: shipped weight names (``rotenv/learned/weights/recon_<name>``)
SHIPPED = ("upright", "augmented")
#: smallest normalised extent of a predicted canonical mesh (a degenerate flat box would break samplers)
MIN_EXTENT = 0.02


def import_torch():
    """torch, imported on first use (listing or importing the reconstructor does not load it)."""
    import torch
    return torch


# ------------------------------------------------------------------------------------------- network


def build_net(labels: Sequence[str], n_points: int = 256, point_widths: Sequence[int] = (64, 128, 256),
              head_widths: Sequence[int] = (256, 128), norm_m: float = 0.1, scene: str = "tabletop"):
    """A :class:`ReconNet` (torch is imported lazily, so ``import rotenv`` stays light)."""
    torch = import_torch()
    nn = torch.nn

    class ReconNet(nn.Module):
        """PointNet: (B, P, 6) per-point features + (B, 4) view features -> :meth:`forward`'s dict.

        Outputs (camera frame): ``logits`` (B, L); ``rot6d`` (B, 6) = the first two columns of R (unnormalised);
        ``offset_m`` (B, 3) canonical origin minus centroid, metres; ``log_extent_m`` (B, 3) log of the
        canonical bbox extents in metres.
        """

        def __init__(self) -> None:
            super().__init__()
            self.arch = dict(labels=list(labels), n_points=int(n_points), point_widths=[int(w) for w in point_widths],
                             head_widths=[int(w) for w in head_widths], norm_m=float(norm_m), scene=str(scene))
            layers, c = [], 6
            for w in self.arch["point_widths"]:
                layers += [nn.Linear(c, w), nn.ReLU()]
                c = w
            self.point_mlp = nn.Sequential(*layers)
            layers, c = [], c + 4
            for w in self.arch["head_widths"]:
                layers += [nn.Linear(c, w), nn.ReLU()]
                c = w
            self.head = nn.Sequential(*layers)
            self.n_labels = len(self.arch["labels"])
            self.out = nn.Linear(c, self.n_labels + 6 + 3 + 3)
            with torch.no_grad():  # start near a plausible layout: identity-ish R, zero offset, ~8 cm extents
                self.out.weight.mul_(0.1)
                b = self.out.bias
                b.zero_()
                L = self.n_labels
                b[L:L + 6] = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
                b[L + 9:] = float(np.log(0.08))

        def forward(self, feats, view):
            """feats (B, P, 6), view (B, 4) -> dict of outputs (see the class docstring)."""
            g = self.point_mlp(feats).max(dim=1).values
            y = self.out(self.head(torch.cat([g, view], dim=1)))
            L = self.n_labels
            return {"logits": y[:, :L], "rot6d": y[:, L:L + 6],
                    "offset_m": y[:, L + 6:L + 9] * self.arch["norm_m"], "log_extent_m": y[:, L + 9:]}

    return ReconNet()


def net_inputs(points_cam: np.ndarray, rgb: np.ndarray, norm_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Network inputs from (B, P, 3) camera-frame points (m) and (B, P, 3) uint8 colours:
    ``(feats (B, P, 6) float32, view (B, 4) float32, centroid (B, 3) float64 m)``."""
    pts = np.asarray(points_cam, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3 or np.asarray(rgb).shape != pts.shape:
        raise RotenvInputError(f"net_inputs needs points (B, P, 3) and colours of the same shape, got {pts.shape} and "
                         f"{np.asarray(rgb).shape}")
    c = pts.mean(axis=1)
    dist = np.linalg.norm(c, axis=1, keepdims=True)
    feats = np.concatenate([(pts - c[:, None]) / norm_m, np.asarray(rgb, dtype=np.float64) / 255.0 - 0.5], axis=2)
    view = np.concatenate([c / np.maximum(dist, 1e-9), dist], axis=1)
    return feats.astype(np.float32), view.astype(np.float32), c


def rot6d_to_matrix(x):
    """Gram-Schmidt (Zhou et al. 2019): (..., 6) torch tensor -> (..., 3, 3) rotations, columns b1, b2, b3."""
    torch = import_torch()
    a1, a2 = x[..., 0:3], x[..., 3:6]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def rot6d_to_matrix_np(x: np.ndarray) -> np.ndarray:
    """The same in float64 NumPy: (B, 6) -> (B, 3, 3) (orthonormal to rounding, det +1)."""
    x = np.asarray(x, dtype=np.float64)
    b1 = x[:, 0:3] / np.linalg.norm(x[:, 0:3], axis=1, keepdims=True)
    a2 = x[:, 3:6] - (b1 * x[:, 3:6]).sum(1, keepdims=True) * b1
    b2 = a2 / np.linalg.norm(a2, axis=1, keepdims=True)
    return np.stack([b1, b2, np.cross(b1, b2)], axis=2)


_RZ_PI = np.diag([-1.0, -1.0, 1.0])


def rotation_loss(R_pred, R_true, symmetry, tilt_weight: float = 1.0):
    """Symmetry-aware rotation loss per sample (B,), torch.

    R_pred, R_true: (B, 3, 3) camera <- canonical; symmetry: (B,) int64 index into
    :data:`rotenv.learned.data.SYMMETRIES` (0 none, 1 z2, 2 axial_z). Chordal (squared Frobenius) distance:
    none -- ``|R_pred - R_true|^2``; z2 -- ``min(|R_pred - R_true|^2, |R_pred - R_true Rz(pi)|^2)``;
    axial_z -- 0; plus, for all, ``tilt_weight * |R_pred e_z - R_true e_z|^2``.
    """
    torch = import_torch()
    flip = torch.as_tensor(_RZ_PI, dtype=R_true.dtype)
    d0 = (R_pred - R_true).square().sum((1, 2))
    d1 = (R_pred - R_true @ flip).square().sum((1, 2))
    full = torch.where(symmetry == 1, torch.minimum(d0, d1), d0)
    full = torch.where(symmetry == 2, torch.zeros_like(full), full)
    tilt = (R_pred[:, :, 2] - R_true[:, :, 2]).square().sum(1)
    return full + tilt_weight * tilt


# ----------------------------------------------------------------------------------------- templates


@lru_cache(maxsize=64)
def template_mesh(label: str, scene: str = "tabletop") -> trimesh.Trimesh:
    """The closed canonical template of an object-set entry (parameter midpoints; the mesh file for a user
    mesh), canonicalised: centred, +Z up, largest extent 1. Cached; do not mutate (copy first)."""
    from rotenv.sim.canonical import canonicalize
    from rotenv.sim.shapes import OBJECT_KINDS
    from rotenv.sim.scene import load_scene_spec

    entries = {e["name"]: e for e in load_scene_spec(scene).object_spec["objects"]}
    if label not in entries:
        raise InvalidConfigError(f"label {label!r} is not an entry of scene {scene!r}'s object set "
                                 f"({', '.join(entries)}); the weights were trained on another object set")
    e = entries[label]
    if e["kind"] == "mesh":
        src = trimesh.load(e["path"], force="mesh", process=True)
        mesh, _ = canonicalize(src, e["up_axis"])
    else:
        kind = OBJECT_KINDS[e["kind"]]
        params = {k: (0.5 * (v[0] + v[1]) if isinstance(v, (list, tuple)) else v)
                  for k, v in {**kind.params, **e.get("params", {})}.items()}
        raw = kind(np.random.default_rng(0), params)
        raw.metadata.pop("convex_parts", None)
        mesh, _ = canonicalize(raw)
    return mesh


def scaled_template(label: str, extent: np.ndarray, scene: str = "tabletop") -> trimesh.Trimesh:
    """``label``'s template scaled per axis to the normalised ``extent`` (3,) (largest 1): a new mesh, centred,
    inside [-0.5, 0.5]^3, extents exactly ``extent / extent.max()``."""
    base = template_mesh(label, scene)
    ext = np.maximum(np.asarray(extent, dtype=np.float64), MIN_EXTENT)
    ext = ext / ext.max()
    v = np.asarray(base.vertices) / base.extents * ext
    lo, hi = v.min(axis=0), v.max(axis=0)
    v = (v - 0.5 * (lo + hi)) / (hi - lo).max()
    return trimesh.Trimesh(v, np.array(base.faces), process=False)


# ------------------------------------------------------------------------------------- reconstructor


def subsample_indices(n: int, n_points: int, seed: int) -> np.ndarray:
    """``n_points`` indices into ``n`` points, seeded (with replacement only when there are fewer)."""
    rng = np.random.default_rng(int(seed))
    return rng.choice(n, n_points, replace=n < n_points)


__all__ = ["build_net", "net_inputs", "rot6d_to_matrix", "rot6d_to_matrix_np",
           "rotation_loss", "scaled_template", "subsample_indices", "template_mesh"]
