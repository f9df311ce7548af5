"""rotenv.io.bop: the reader reads an exported BOP scene as the independent reader of the BOP conventions
written here does (json + cv2 + trimesh only: mm units, row-wise cam_R_m2c, x_cam = R x_model + t,
depth_mm = png * depth_scale)."""
from __future__ import annotations


import numpy as np

from helpers import bop_scene_files
from rotenv.io.bop import read_scene


def test_rotenv_reader_reads_what_the_independent_reader_does(bop_export):
    d, cams, gts, _, _ = bop_scene_files(bop_export)
    scene = read_scene(d, bop_export / "views" / "models")
    assert [im.im_id for im in scene.images] == list(range(6))
    im = scene.by_im_id[3]
    np.testing.assert_array_equal(im.K, np.asarray(cams["3"]["cam_K"]).reshape(3, 3))
    np.testing.assert_allclose(im.objects[1].t_m2c_m * 1000, gts["3"][1]["cam_t_m2c"])
    assert im.rgb.shape == (240, 320, 3) and im.depth_m.max() < 5 and im.objects[0].mask.dtype == bool
    assert scene.models[im.objects[0].obj_id].mesh_m().extents.max() < 0.4  # metres
