"""rotenv.sim.canonical: canonicalising an analytic box."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rotenv.sim.canonical import canonicalize


def test_canonicalize_analytic_box_with_y_up():
    m = trimesh.creation.box(extents=(2.0, 4.0, 1.0))
    m.apply_translation((5.0, -3.0, 7.0))
    c, s = canonicalize(m, up_axis="y")
    assert s == pytest.approx(4.0)
    assert np.allclose(c.extents, (0.5, 0.25, 1.0)) and np.allclose(c.bounds.mean(axis=0), 0)
    assert c.volume == pytest.approx(2 * 4 * 1 / 64)
    with pytest.raises(ValueError, match="known up axis"):
        canonicalize(m, up_axis="w")
