"""The homography protocol (rotenv.protocols.homography, rotation_mode="homography"): the paper's
constant-FOV crops feed the same pipeline (oracle zero drift, prior_bias alpha*theta), the reference is the
crop, the target intrinsics are configurable and are the observations', bad settings are refused when the env
is built, and rendering the source restores the camera."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from helpers import axis_action, make_env
from rotenv.camera import Intrinsics
from rotenv.errors import InvalidConfigError
from rotenv.protocols.crop import HomographyConfig, HomographyOptions, paper_target
from rotenv.protocols.homography import HomographySource, render_source


@pytest.fixture(scope="module")
def env640():
    env = make_env(rotation_mode="homography", width=640, height=480, reconstructor="oracle", gar=False)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.slow
def test_render_source_restores_fovy_and_camera_pose(env640):
    env = env640
    cam = env.source.scene.camera_id
    cfg = HomographyConfig.default_for(env.intrinsics)
    fovy0 = float(env.model.cam_fovy[cam])
    hs = HomographySource(env.model, env.source.scene.geom_instance, cfg)
    try:
        src = hs.render_reference(env.data, cam)
    finally:
        hs.close()
    assert float(env.model.cam_fovy[cam]) == fovy0
    assert src.rgb.shape == (cfg.source.height, cfg.source.width, 3)
    # the check put the camera back: the env renders its reference view again
    np.testing.assert_array_equal(env.model.cam_quat[cam], env.protocol.rotator.quat_ref)
    # a renderer at the wrong size is refused
    with pytest.raises(ValueError, match="source renderer"):
        render_source(env.model, env.data, cam, env.protocol.target_renderer(), cfg)


#: measured on the views below (every valid object): oracle ICP-C <= 9.2e-15 deg, trans_drift <= 4.5e-15,
#: prior_bias |rot_err - alpha |theta|| <= 1.2e-14 deg; tolerances allow ~100x for other machines' rounding.
#: A 3 % error in alpha (0.485) is 0.2-0.3 deg here.
EXACT_DEG = 1e-12
EXACT_TRANS = 1e-13


def test_homography_mode_oracle_zero_drift_and_prior_bias_alpha_theta():
    for recon, kw in (("oracle", {}), ("prior_bias", {"alpha": 0.5})):
        env = make_env(rotation_mode="homography", reconstructor=recon, reconstructor_kwargs=kw, gar=False,
                       width=640, height=480, num_objects=5)
        env.reset(seed=2)
        n = 0
        for axis, angle in (("roll", 20), ("pitch", -15), ("yaw", 15)):
            _, _, _, _, info = env.step(axis_action(axis, angle))
            v = info["valid"]
            n += v.sum()
            alpha = kw.get("alpha", 0.0)  # the oracle is prior_bias with alpha = 0
            np.testing.assert_allclose(info["rot_err_deg"][v], alpha * abs(angle), rtol=0, atol=EXACT_DEG)
            np.testing.assert_allclose(info["trans_drift"][v], 0.0, rtol=0, atol=EXACT_TRANS)
            assert np.all(info["scale_drift"][v] == 0.0)
            if recon == "oracle":
                np.testing.assert_allclose(info["icp_c_deg"][v], 0.0, rtol=0, atol=EXACT_DEG)
        assert n >= 5
        env.close()


def test_homography_mode_reference_is_the_crop_and_bad_config_is_refused():
    env = make_env(rotation_mode="homography", num_objects=4, width=640, height=480)
    obs0, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(3))
    for k in obs0:
        np.testing.assert_array_equal(obs[k], obs0[k], err_msg=k)
    env.close()
    with pytest.raises(ValueError, match="control='camera'"):
        make_env(rotation_mode="homography", control="joints")


def _obs_K(**homography_kwargs) -> np.ndarray:
    env = make_env(rotation_mode="homography", num_objects=3, reconstructor="oracle", gar=False,
                   rotation_kwargs=homography_kwargs)
    obs, _ = env.reset(seed=0)
    assert env.protocol.homography_config.target == env.intrinsics
    np.testing.assert_array_equal(obs["intrinsics"], env.intrinsics.K.astype(np.float32))
    assert obs["rgb"].shape == (240, 320, 3)
    env.close()
    return obs["intrinsics"]


def test_target_intrinsics_are_configurable_and_are_the_observations():
    # default: the paper's target (f = 1300 px at 1408 px, 56.9 deg) at the env's 320x240, from its numbers
    # (float32 observation: rtol 1e-6)
    f = 1300.0 * 320 / 1408
    K = _obs_K()
    np.testing.assert_allclose(K, [[f, 0, 159.5], [0, f, 119.5], [0, 0, 1]], rtol=1e-6)
    np.testing.assert_allclose(K, paper_target(320, 240).K, rtol=1e-6)
    assert 2 * math.degrees(math.atan(704 / 1300)) == pytest.approx(56.9, abs=0.05)  # the paper's 56.9 deg
    assert 2 * math.degrees(math.atan(160 / K[0, 0])) == pytest.approx(56.9, abs=0.05)
    f60 = 160 / math.tan(math.radians(30))
    np.testing.assert_allclose(_obs_K(target_hfov_deg=60.0), [[f60, 0, 159.5], [0, f60, 119.5], [0, 0, 1]], rtol=1e-6)
    # explicit intrinsics, not even MuJoCo-renderable (the warp handles any pinhole target)
    K = _obs_K(target={"fx": 300.0, "fy": 310.0, "cx": 150.0, "cy": 125.0})
    np.testing.assert_allclose(K, [[300, 0, 150], [0, 310, 125], [0, 0, 1]])
    # and the source
    env = make_env(rotation_mode="homography", rotation_kwargs={
        "target_hfov_deg": 50.0, "source": {"fx": 150.0, "fy": 150.0, "cx": 199.5, "cy": 199.5, "width": 400,
                                            "height": 400}})
    assert env.protocol.homography_config.source == Intrinsics(150.0, 150.0, 199.5, 199.5, 400, 400)


@pytest.mark.parametrize("kw, match", [
    ({"fov": 90}, r"unknown keys \['fov'\]; allowed keys \(HomographyOptions\): source.*target.*target_hfov_deg"),
    ({"target_hfov_deg": 60, "target": {"fx": 1, "fy": 1, "cx": 0, "cy": 0}}, "either 'target' or"),
    ({"target_hfov_deg": 200}, r"target_hfov_deg.*\(0, 180\).*200"),
    ({"target_hfov_deg": "wide"}, "target_hfov_deg"),
    ({"target": {"fx": 300.0, "fy": 300.0, "cx": 159.5}}, r"missing keys \['cy'\]; allowed keys: \['fx', 'fy', 'cx', 'cy'\]"),
    ({"target": {"f": 300.0, "fx": 300.0, "fy": 300.0, "cx": 159.5, "cy": 119.5}}, r"unknown keys \['f'\]"),
    ({"target": {"fx": 300.0, "fy": 300.0, "cx": 159.5, "cy": 119.5, "width": 640}}, "env's image size 320x240"),
    ({"target": {"fx": "300", "fy": 300.0, "cx": 159.5, "cy": 119.5}}, "fx='300'"),
    ({"target": {"fx": -3.0, "fy": 300.0, "cx": 159.5, "cy": 119.5}}, "not valid intrinsics"),
    ({"target": [300.0, 300.0, 159.5, 119.5]}, r"target: expected an object \(dict\) or None"),
    ({"source": {"fx": 150.0, "fy": 150.0, "cx": 199.5, "cy": 199.5}}, r"missing keys \['width', 'height'\]"),
    ({"source": {"fx": 150.0, "fy": 150.0, "cx": 100.0, "cy": 199.5, "width": 400, "height": 400}}, "principal point"),
    ({"target_hfov_deg": 120.0}, "must exceed the target's"),  # the default 98.1 deg source is too narrow
])
def test_bad_homography_kwargs_are_refused_when_the_env_is_built(kw, match):
    with pytest.raises(InvalidConfigError, match=match):
        make_env(rotation_mode="homography", rotation_kwargs=kw)


def test_homography_kwargs_need_homography_mode():
    assert {f.name for f in dataclasses.fields(HomographyOptions)} == {"target_hfov_deg", "target", "source"}
    with pytest.raises(InvalidConfigError, match=r"rotation protocol 'camera' options: unknown keys \['target_hfov_deg'\]"):
        make_env(rotation_mode="camera", rotation_kwargs={"target_hfov_deg": 60.0})
