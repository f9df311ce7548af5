"""rotenv.io.bop: the reader reads an exported BOP scene as the independent reader of the BOP conventions
written here does (json + cv2 + trimesh only: mm units, row-wise cam_R_m2c, x_cam = R x_model + t,
depth_mm = png * depth_scale)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import SMALL
from rotenv.agents.bop_export import export_bop
from rotenv.agents.sweep import SweepConfig
from rotenv.io.bop import read_scene


def _cfg() -> SweepConfig:
    return SweepConfig(axes=("roll",), step_deg=15.0, seeds=(4,),
                       env_kwargs={**SMALL, "num_objects": 4, "reconstructor": "oracle"})


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    root = tmp_path_factory.mktemp("bop")
    export_bop(_cfg(), root / "views", progress=False)
    return root


def _scene(export):
    d = export / "views" / "test" / "000000"
    load = lambda name: json.loads((d / name).read_text())  # noqa: E731
    return d, load("scene_camera.json"), load("scene_gt.json"), load("scene_gt_info.json"), load("rotenv_views.json")


def test_rotenv_reader_reads_what_the_independent_reader_does(export):
    d, cams, gts, _, _ = _scene(export)
    scene = read_scene(d, export / "views" / "models")
    assert [im.im_id for im in scene.images] == list(range(6))
    im = scene.by_im_id[3]
    np.testing.assert_array_equal(im.K, np.asarray(cams["3"]["cam_K"]).reshape(3, 3))
    np.testing.assert_allclose(im.objects[1].t_m2c_m * 1000, gts["3"][1]["cam_t_m2c"])
    assert im.rgb.shape == (240, 320, 3) and im.depth_m.max() < 5 and im.objects[0].mask.dtype == bool
    assert scene.models[im.objects[0].obj_id].mesh_m().extents.max() < 0.4  # metres
