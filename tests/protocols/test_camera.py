"""rotenv.protocols.camera: ``CameraRotator`` on a tiny MJCF model rotates the camera about its optical centre
in the camera frame."""
from __future__ import annotations

import mujoco
import numpy as np

from rotenv.protocols.camera import CameraRotator


# ------------------------------------------------------------------------------------------ CameraRotator
_MJCF = """
<mujoco>
  <worldbody>
    <body name="wrist" pos="0.3 -0.2 0.9" quat="0.9 0.2 -0.3 0.25">
      <joint type="hinge" axis="0 0 1"/>
      <geom type="sphere" size="0.02"/>
      <camera name="cam" pos="0.05 0.01 0.02" quat="0.7 -0.1 0.6 0.2" fovy="42"/>
    </body>
  </worldbody>
</mujoco>
"""


def _rodrigues(w) -> np.ndarray:
    w = np.asarray(w, float)
    th = np.linalg.norm(w)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def test_camera_rotator_rotates_about_the_optical_centre_in_the_camera_frame() -> None:
    """``R_world_cam_cv(rot) = R_world_cam_cv(0) @ rot`` with ``R_cv = R_mj diag(1,-1,-1)``; the camera
    position does not move; the identity and ``reset`` restore the reference quaternion bit for bit."""
    model = mujoco.MjModel.from_xml_string(_MJCF)
    data = mujoco.MjData(model)
    data.qpos[0] = 0.4  # a non-trivial body pose
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)  # camera poses are computed here, not in mj_kinematics
    cam = 0
    rot = CameraRotator(model, cam)
    q_ref = model.cam_quat[cam].copy()
    flip = np.diag([1.0, -1.0, -1.0])
    R0 = data.cam_xmat[cam].reshape(3, 3) @ flip
    p0 = data.cam_xpos[cam].copy()
    rng = np.random.default_rng(7)
    for _ in range(5):
        w = rng.normal(size=3)
        Ra = _rodrigues(w / np.linalg.norm(w) * np.radians(rng.uniform(1, 35)))
        rot.set_rotation(data, Ra)
        R = data.cam_xmat[cam].reshape(3, 3) @ flip
        np.testing.assert_allclose(R, R0 @ Ra, atol=1e-9)
        np.testing.assert_allclose(data.cam_xpos[cam], p0, atol=1e-12)
        # the optical axis (cv +z) of the rotated camera is Ra's third column seen from the reference camera
        np.testing.assert_allclose(R0.T @ R[:, 2], Ra[:, 2], atol=1e-9)
    rot.set_rotation(data, np.eye(3))
    assert np.array_equal(model.cam_quat[cam], q_ref)
    rot.set_rotation(data, Ra)
    rot.reset(data)
    assert np.array_equal(model.cam_quat[cam], q_ref)
    np.testing.assert_allclose(data.cam_xmat[cam].reshape(3, 3) @ flip, R0, atol=1e-12)
