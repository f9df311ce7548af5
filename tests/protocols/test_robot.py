"""rotation_mode="robot" in the env: the arm moves the camera; metrics compensate the achieved pose."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rotenv.camera import rot_from_action
from rotenv.errors import InvalidConfigError
from rotenv.metrics import layout as lm
from rotenv.sim import robot

from helpers import axis_action, make_env

#: Exact compensation leaves only float rounding (measured <= 5e-15 deg against the objects' own creep).
EXACT_DEG = 1e-12


def _geodesic_deg(R1, R2) -> float:
    return float(np.degrees(Rotation.from_matrix(R1.T @ R2).magnitude()))


def _object_rotations(env) -> np.ndarray:
    """(N, 3, 3) world rotations of the scene's objects as simulated now."""
    return np.array([env.source.scene.object_pose_world(i)[0] for i in range(len(env.source.scene.objects))])


def _creep_deg(R_ref: np.ndarray, R_now: np.ndarray) -> np.ndarray:
    """Per object, how far it turned while the arm moved (the objects are simulated too): the oracle's
    rot_err after compensating the achieved camera pose is exactly this, R_wo(0)^T R_wo(a)."""
    return np.array([_geodesic_deg(a, b) for a, b in zip(R_ref, R_now)])


@pytest.mark.parametrize("recon, kw", [("oracle", {}), ("prior_bias", {"alpha": 0.5})])
def test_robot_mode_compensates_the_achieved_pose(recon, kw):
    env = make_env(rotation_mode="robot", reconstructor=recon, reconstructor_kwargs=kw, gar=False, num_objects=5)
    env.reset(seed=0)
    R_ref = _object_rotations(env)
    n = 0
    for axis, angle in (("roll", 20), ("pitch", -20), ("yaw", 20), ("roll", -30)):
        _, _, _, _, info = env.step(axis_action(axis, angle))
        creep = _creep_deg(R_ref, _object_rotations(env))[: len(R_ref)]
        assert info["robot_ok"], info["robot_warning"]
        achieved = np.degrees(info["camera_rotation_rad"])
        assert abs(achieved[("roll", "pitch", "yaw").index(axis)] - angle) < 0.1
        assert np.linalg.norm(info["camera_translation_m"]) < 1e-3  # optical centre held within 1 mm
        v = info["valid"][: len(R_ref)]
        n += v.sum()
        assert creep.max() < 1e-3  # the objects barely move (measured <= 9.3e-5 deg)
        if recon == "oracle":  # exactly the objects' own creep, every object
            np.testing.assert_allclose(info["rot_err_deg"][: len(R_ref)][v], creep[v], atol=EXACT_DEG)
            assert np.all(info["icp_c_deg"][: len(R_ref)][v] <= creep[v] + 1e-10)
            assert np.all(info["trans_drift"][v] < 1e-4)
        else:  # alpha * theta of the achieved rotation, give or take the creep
            theta = np.degrees(np.linalg.norm(Rotation.from_euler("ZXY", info["camera_rotation_rad"]).as_rotvec()))
            assert np.all(np.abs(info["rot_err_deg"][: len(R_ref)][v] - 0.5 * theta) <= creep[v] + EXACT_DEG)
    assert n >= 6
    env.close()


def test_metrics_compensate_the_achieved_not_the_requested_pose():
    # A 0.1 s settling budget stops the servos well short of the target: requested and achieved camera
    # poses differ by 1-3 deg and 3-9 mm (seed 0), three orders of magnitude above the oracle's floor.
    env = make_env(rotation_mode="robot", reconstructor="oracle", gar=False, num_objects=5,
                   rotation_kwargs={"max_settle_time_s": 0.1})
    _, info0 = env.reset(seed=0)
    R_ref = _object_rotations(env)
    n = 0
    for axis, angle in (("roll", 20), ("pitch", -20), ("yaw", 20)):
        a = axis_action(axis, angle)
        _, _, _, _, info = env.step(a)
        creep = _creep_deg(R_ref, _object_rotations(env))
        assert not info["robot_ok"] and "did not settle" in info["robot_warning"]
        gap_deg = _geodesic_deg(rot_from_action(a), rot_from_action(info["camera_rotation_rad"]))
        assert gap_deg > 0.5 and info["camera_rotation_error_deg"] == pytest.approx(gap_deg, abs=1e-6)
        assert np.linalg.norm(info["camera_translation_m"]) > 2e-3
        v = info["valid"][: len(R_ref)]
        n += v.sum()
        # compensating the achieved pose (what the env does): the objects' own creep only
        np.testing.assert_allclose(info["rot_err_deg"][: len(R_ref)][v], creep[v], atol=EXACT_DEG)
        assert np.all(info["icp_c_deg"][: len(R_ref)][v] <= creep[v] + 1e-10), info["icp_c_deg"][v]
        # compensating the requested pose instead would report the servo gap as drift (triangle inequality)
        R_req = rot_from_action(a).T  # R_cur_ref of the requested pose
        for i in np.flatnonzero(v):
            err = lm.rot_err_deg(info0["layout_R"][i], info["layout_R"][i], R_req)
            assert abs(err - gap_deg) <= creep[i] + EXACT_DEG
    assert n >= 5
    env.close()


def test_reference_arm_pose_from_reset_options_is_the_drivers_reference():
    env = make_env(rotation_mode="robot", reconstructor="oracle", gar=False, num_objects=5)
    q0 = robot.REACH_QPOS + np.array([0.0, 0.0, 0.0, 0.0, 0.0, -0.05, 0.15])
    env.reset(seed=0, options={"arm_qpos": q0})
    R_ref = _object_rotations(env)
    np.testing.assert_array_equal(env.protocol.driver.q_ref, q0)
    _, _, _, _, info = env.step(np.zeros(3))  # stays where reset put it
    assert info["robot_ok"], info["robot_warning"]
    np.testing.assert_allclose(info["camera_rotation_rad"], 0.0, atol=1e-6)
    np.testing.assert_allclose(info["camera_translation_m"], 0.0, atol=1e-6)
    creep = _creep_deg(R_ref, _object_rotations(env))
    v = info["valid"][: len(R_ref)]
    assert v.any() and np.all(info["icp_c_deg"][: len(R_ref)][v] <= creep[v] + 1e-10)
    _, _, _, _, info = env.step(axis_action("roll", 20))  # a roll about that pose's optical centre
    assert info["robot_ok"], info["robot_warning"]
    np.testing.assert_allclose(np.degrees(info["camera_rotation_rad"]), [20.0, 0.0, 0.0], atol=0.1)
    assert np.linalg.norm(info["camera_translation_m"]) < 1e-3
    env.close()


def test_robot_mode_reports_unreachable_targets_without_crashing():
    env = make_env(rotation_mode="robot", num_objects=4, max_rotation_deg=(30.0, 80.0, 20.0))
    env.reset(seed=0)
    _, r, _, _, info = env.step(axis_action("pitch", 70))
    assert not info["robot_ok"] and info["robot_warning"]
    assert np.isfinite(r)
    env.close()


def test_robot_kwargs_are_validated_when_the_env_is_built():
    with pytest.raises(InvalidConfigError, match=r"unknown keys \['settle_s'\].*max_settle_time_s"):
        make_env(rotation_mode="robot", rotation_kwargs={"settle_s": 1.0})
    with pytest.raises(InvalidConfigError, match="max_settle_time_s"):
        make_env(rotation_mode="robot", rotation_kwargs={"max_settle_time_s": -1.0})
    with pytest.raises(InvalidConfigError, match=r"rotation protocol 'camera' options: unknown keys \['max_settle_time_s'\]"):
        make_env(rotation_mode="camera", rotation_kwargs={"max_settle_time_s": 1.0})
