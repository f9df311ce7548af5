"""rotenv.sim.raster: a pixel-centre z-buffer -- closed forms on squares (which pixel centres they cover, the
depth of a tilted plane), the nearer surface wins, the canvas origin shifts the output."""
from __future__ import annotations

import numpy as np

from rotenv.sim.raster import rasterize_depth, silhouette

K = np.array([[100.0, 0.0, 20.0], [0.0, 100.0, 15.0], [0.0, 0.0, 1.0]])


def _square(x0, x1, y0, y1, z):
    v = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=np.float64)
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_a_square_covers_the_pixel_centres_inside_it_at_its_depth():
    # x in [-0.033, 0.047] at z = 1 projects to u in [16.7, 24.7]: centres 17..24; v in [15 - 5.2, 15 + 3.9]
    v, f = _square(-0.033, 0.047, -0.052, 0.039, 1.0)
    d = rasterize_depth(v, f, K, (30, 40))
    rows, cols = np.nonzero(d)
    assert set(cols) == set(range(17, 25)) and set(rows) == set(range(10, 19))
    assert d.astype(bool).sum() == 8 * 9 and np.allclose(d[d > 0], 1.0)


def test_perspective_correct_depth_of_a_tilted_plane():
    # the plane z = 2 + y: the ray through row v has y / z = (v - cy) / f, so z = 2 / (1 - (v - cy) / f)
    v = np.array([[-0.5, -0.5, 1.5], [0.5, -0.5, 1.5], [0.5, 0.5, 2.5], [-0.5, 0.5, 2.5]])
    d = rasterize_depth(v, np.array([[0, 1, 2], [0, 2, 3]]), K, (30, 40))
    rows, cols = np.nonzero(d)
    want = 2.0 / (1.0 - (rows - K[1, 2]) / K[1, 1])
    np.testing.assert_allclose(d[rows, cols], want, rtol=1e-12)


def test_the_nearer_surface_wins_and_the_origin_shifts_the_canvas():
    far, f = _square(-0.05, 0.05, -0.05, 0.05, 2.0)
    near, _ = _square(0.0, 0.1, -0.02, 0.02, 1.0)
    d = rasterize_depth(np.vstack([far, near]), np.vstack([f, f + 4]), K, (30, 40))
    assert set(np.unique(d.round(12))) == {0.0, 1.0, 2.0}
    assert abs(d[15, 22] - 1.0) < 1e-12
    assert abs(d[15, 18] - 2.0) < 1e-12
    big = silhouette(np.vstack([far, near]), np.vstack([f, f + 4]), K, (90, 120), origin=(-40, -30))
    np.testing.assert_array_equal(big[30:60, 40:80], d > 0)
    # a square beyond the image's right border: counted on the canvas only
    out, f = _square(0.305, 0.395, -0.025, 0.025, 1.0)  # u in [50.5, 59.5], v in [12.5, 17.5]
    assert not silhouette(out, f, K, (30, 40)).any()
    assert silhouette(out, f, K, (90, 120), origin=(-40, -30)).sum() == 9 * 5
    # edges through pixel centres (u 50..60, v 13..17): covered, none lost on the shared diagonal
    on, f = _square(0.3, 0.4, -0.02, 0.02, 1.0)
    assert silhouette(on, f, K, (90, 120), origin=(-40, -30)).sum() == 11 * 5
    # behind the camera: nothing
    assert not silhouette(*_square(-1, 1, -1, 1, -1.0), K, (30, 40)).any()
