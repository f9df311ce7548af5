"""rotenv.metrics.pointcloud: the Chamfer distance against a brute-force double loop."""
from __future__ import annotations

import numpy as np
import pytest

from rotenv.metrics.pointcloud import chamfer_distance


def test_chamfer_matches_brute_force_double_loop() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(37, 3))
    b = rng.normal(size=(53, 3)) + 0.3
    d_ab = [min(np.sqrt(sum((p[k] - q[k]) ** 2 for k in range(3))) for q in b) for p in a]
    d_ba = [min(np.sqrt(sum((p[k] - q[k]) ** 2 for k in range(3))) for p in a) for q in b]
    expected = 0.5 * (sum(d_ab) / len(d_ab) + sum(d_ba) / len(d_ba))
    assert chamfer_distance(a, b) == pytest.approx(expected, rel=1e-12)
    assert chamfer_distance(b, a) == pytest.approx(expected, rel=1e-12)
    assert chamfer_distance(a, a) == 0.0
