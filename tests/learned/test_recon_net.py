"""rotenv.learned.recon_net: closed canonical template meshes, the symmetry-aware rotation loss and the
6D rotation parametrisation."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

torch = pytest.importorskip("torch")

from rotenv import so3  # noqa: E402
from rotenv.learned import recon_net  # noqa: E402
from rotenv.learned.recon_net import rotation_loss, scaled_template, template_mesh  # noqa: E402
from rotenv.recon.learned import LearnedReconstructor


def _rz(phi: float) -> np.ndarray:
    return so3.exp(np.array([0.0, 0.0, phi]))


@pytest.fixture(scope="module")
def upright() -> LearnedReconstructor:
    return LearnedReconstructor("upright", threads=2)


def _check_canonical(mesh) -> None:
    assert mesh.is_watertight
    v = np.asarray(mesh.vertices)
    assert np.all(np.abs(v) <= 0.5 + 1e-9)
    assert abs(mesh.extents.max() - 1.0) < 1e-9
    np.testing.assert_allclose(0.5 * (v.min(0) + v.max(0)), 0.0, atol=1e-9)


@pytest.mark.slow
def test_templates_are_closed_canonical_meshes(upright):
    rng = np.random.default_rng(0)
    for label in upright.labels:
        _check_canonical(template_mesh(label))
        ext = rng.uniform(0.1, 1.0, 3)
        m = scaled_template(label, ext)
        _check_canonical(m)
        np.testing.assert_allclose(m.extents, ext / ext.max(), atol=1e-9)


def test_symmetric_loss_is_invariant_under_the_symmetry():
    rots = Rotation.random(6, random_state=3).as_matrix()
    preds = Rotation.random(6, random_state=4).as_matrix()
    T = lambda x: torch.as_tensor(np.asarray(x), dtype=torch.float64)  # noqa: E731

    def loss(P, R, sym):
        return rotation_loss(T(P), T(R), torch.full((len(P),), sym, dtype=torch.int64)).numpy()

    base = {s: loss(preds, rots, s) for s in (0, 1, 2)}
    np.testing.assert_allclose(loss(preds, rots @ _rz(np.pi), 1), base[1], rtol=1e-12, atol=1e-12)
    for phi in (0.3, 1.7, -2.5, np.pi):
        np.testing.assert_allclose(loss(preds, rots @ _rz(phi), 2), base[2], rtol=1e-12, atol=1e-12)
    # the true rotation itself and its symmetric twins cost nothing; for "none" a half turn does cost
    assert np.allclose(loss(rots, rots, 0), 0) and np.allclose(loss(rots @ _rz(np.pi), rots, 1), 0)
    assert np.allclose(loss(rots @ _rz(1.1), rots, 2), 0)
    assert np.all(loss(rots @ _rz(np.pi), rots, 0) > 1.0)
    assert np.all(loss(rots @ _rz(0.5), rots, 1) > 0.1)
    # tilt always counts
    tilt = so3.exp(np.array([0.2, 0.0, 0.0]))
    assert np.all(loss(rots @ tilt, rots, 2) > 0.01)


def test_rot6d_gives_rotations():
    x = torch.randn(50, 6, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    R = recon_net.rot6d_to_matrix(x).numpy()
    np.testing.assert_allclose(R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(recon_net.rot6d_to_matrix_np(x.numpy()), R, atol=1e-12)
