"""The homography protocol's physical check (rotenv.protocols.check) against true re-renders.

The env-based agreement tests run at the env's 640x480 default, not the 320x240 of the other tests: the
paper's source has 0.47x the target's focal length, and at 320x240 the nearest-neighbour quantisation of
that source alone gives 1.0-1.5 mm median depth error at pitch +10/+20 deg (0.5-0.77 mm at 640x480), so
the 1 mm bound of :mod:`rotenv.protocols.check` is stated for 640x480 (other sizes warn). One env reset and
7 renders at 640x480 cost a few seconds. The env runs in ``homography`` mode, so the check uses the env's
own (default: the paper's 56.9 deg) target and re-renders the true views with those intrinsics."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import make_env
from rotenv.camera import Intrinsics
from rotenv.protocols.check import (
                                   COLUMNS,
                                   DEPTH_LINEAR_MEDIAN_MAX_M,
                                   DEPTH_MEDIAN_MAX_M,
                                   RGB_PSNR_MIN_DB,
                                   SEG_AGREEMENT_MIN,
                                   SEG_OBJECT_AGREEMENT_MIN,
                                   check_env_views,
                                   check_protocol,
                                   format_protocol_report,
)
from rotenv.protocols.crop import paper_target, warp_view
from rotenv.protocols.homography import HomographySource, render_at_fovy


ANGLES = {"roll": (-30.0, 30.0), "pitch": (-20.0, 20.0), "yaw": (-20.0, 20.0)}


@pytest.fixture(scope="module")
def env640():
    env = make_env(rotation_mode="homography", width=640, height=480, reconstructor="oracle", gar=False)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.fixture(scope="module")
def rows(env640):
    angles = {**ANGLES, "roll": (0.0, *ANGLES["roll"])}
    r = check_env_views(env640, angles, seed=0)
    return {(x["axis"], x["angle_deg"]): x for x in r}


@pytest.mark.parametrize("axis", list(ANGLES))
@pytest.mark.parametrize("sign", [-1, 1])
def test_homography_agrees_with_rerender(rows, axis, sign):
    r = rows[(axis, sign * ANGLES[axis][1])]
    # the wide source covers every rotated crop; pitch +20 looks past the floor (depth 0) in its top rows
    assert r["valid_fraction"] == 1.0 and r["n_pixels"] > 0.7 * 640 * 480
    assert r["seg_agreement"] >= SEG_AGREEMENT_MIN, r
    # over the object pixels alone (the background does not pad the agreement)
    assert r["n_object_pixels"] > 0.05 * 640 * 480 and r["seg_agreement_objects"] >= SEG_OBJECT_AGREEMENT_MIN, r
    assert r["seg_agreement_objects"] < r["seg_agreement"]
    assert r["depth_err_median_m"] < DEPTH_MEDIAN_MAX_M, r
    assert r["rgb_psnr_db"] >= RGB_PSNR_MIN_DB, r
    # exact geometry once the nearest-neighbour quantisation is taken out
    assert r["depth_err_median_linear_m"] < DEPTH_LINEAR_MEDIAN_MAX_M, r
    assert r["passed"]


def test_angle_zero_reproduces_reference_crop(rows):
    r = rows[("roll", 0.0)]
    assert r["valid_fraction"] == 1.0
    assert r["seg_agreement"] >= SEG_AGREEMENT_MIN
    assert r["depth_err_median_m"] < DEPTH_MEDIAN_MAX_M
    assert r["depth_err_median_linear_m"] < DEPTH_LINEAR_MEDIAN_MAX_M
    assert r["rgb_psnr_db"] >= RGB_PSNR_MIN_DB


def test_rows_and_report(rows):
    assert all(set(COLUMNS) == set(r) for r in rows.values())
    import pandas as pd

    df = pd.DataFrame(list(rows.values()), columns=list(COLUMNS))
    text = format_protocol_report(df)
    assert "## roll" in text and "## pitch" in text and "## yaw" in text
    assert "Verdict: PASS" in text
    bad = df.copy()
    bad.loc[0, "passed"] = False
    assert "Verdict: FAIL" in format_protocol_report(bad)


def test_protocol_check_uses_the_envs_target_and_re_renders_with_it(env640):
    cfg = env640.protocol.homography_config
    assert cfg.target == paper_target(640, 480) == env640.intrinsics  # the paper's 56.9 deg, not the wrist camera
    cam = env640.source.scene.camera_id
    fovy0 = float(env640.model.cam_fovy[cam])
    assert fovy0 == pytest.approx(42.5) and cfg.target.fovy_deg == pytest.approx(44.2, abs=0.05)
    # the true view at the target's intrinsics: its own (not the wrist camera's) field of view
    true = render_at_fovy(env640.model, env640.data, cam, env640.protocol.target_renderer(), cfg.target, "target")
    wrist = env640.protocol.target_renderer().render(env640.data, cam)
    assert float(env640.model.cam_fovy[cam]) == fovy0  # restored
    assert np.mean(true.instance != wrist.instance) > 0.01
    # the target's reference crop is that true view
    hs = HomographySource(env640.model, env640.source.scene.geom_instance, cfg)
    try:
        hom, valid = warp_view(hs.render_reference(env640.data, cam), cfg.source, cfg.target, np.eye(3), (640, 480))
    finally:
        hs.close()
    assert valid.all() and np.mean(hom.instance == true.instance) >= SEG_AGREEMENT_MIN
    with pytest.raises(ValueError, match="principal point"):  # a target MuJoCo cannot render is refused
        render_at_fovy(env640.model, env640.data, cam, env640.protocol.target_renderer(), Intrinsics(600, 600, 300, 239.5, 640, 480))


def test_protocol_check_warns_off_its_stated_image_size():
    with pytest.warns(UserWarning, match="640x480"):
        df = check_protocol(env_kwargs={"width": 320, "height": 240}, seeds=(0,), angles_deg={"roll": (15.0,)})
    assert len(df) == 1 and df.attrs["notes"]
    assert "**Note:**" in format_protocol_report(df) and "320x240" in format_protocol_report(df)
    assert df.attrs["thresholds"]["seg_agreement_objects_min"] == SEG_OBJECT_AGREEMENT_MIN
