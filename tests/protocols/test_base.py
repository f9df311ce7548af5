"""The rotation protocols as one family (rotenv.protocols.base): every built-in protocol starts at the
identity and reports the rotation it applied."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import axis_action, make_env


@pytest.mark.parametrize("mode", ["camera", "homography", "robot"])
def test_built_in_protocols_start_at_the_identity_and_report_the_rotation(mode):
    env = make_env(rotation_mode=mode, reconstructor="oracle", gar=False, num_objects=4)
    try:
        env.reset(seed=0)
        a = axis_action("yaw", 12)
        m = env.protocol.apply(a)
        frame, valid = env.protocol.observe()
    finally:
        env.close()
    from scipy.spatial.transform import Rotation

    # the requested rotation, independently: Rot(a) = Rz(roll) Rx(pitch) Ry(yaw) and R_cur_ref = Rot(a)^T
    R_req = Rotation.from_euler("ZXY", a).as_matrix().T
    gap_deg = np.degrees(Rotation.from_matrix(m.R_cur_ref.T @ R_req).magnitude())
    assert gap_deg < (0.05 if mode == "robot" else 1e-9)
    assert frame.rgb.shape == (240, 320, 3) and frame.instance.shape == (240, 320)
    assert (valid is None) == (mode != "homography")
    assert set(m.info) == ({"robot_ok", "robot_warning", "camera_rotation_error_deg", "ik_converged",
                            "at_joint_limit", "arm_settle_time_s"} if mode == "robot" else set())
