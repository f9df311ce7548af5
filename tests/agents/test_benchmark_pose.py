"""The benchmark's pose errors against the truth (MSSD, MSPD) from a live env step."""
import numpy as np
from helpers import axis_action, make_env

from rotenv import so3
from rotenv.agents.benchmark_pose import POSE_COLUMNS, pose_error_columns


def _step(reconstructor, **kw):
    env = make_env(reconstructor=reconstructor, gar=False, num_objects=5, **kw)
    try:
        env.reset(seed=3)
        _, _, _, _, info = env.step(axis_action("roll", 20.0))
        return env, info, pose_error_columns(env, info), env.last_truth, env.last_camera_motion
    finally:
        env.close()


def test_oracle_has_no_pose_error():
    _, info, cols, truth, _ = _step("oracle")
    ok = np.asarray(info["valid"], bool)[: len(truth)]
    assert ok.sum() >= 2
    assert set(cols) == set(POSE_COLUMNS)
    for k in ("mssd_mm", "mspd_px"):
        assert np.nanmax(np.abs(cols[k][: len(truth)][ok])) < 1e-6
    assert np.all(np.isnan(cols["mssd_mm"][: len(truth)][~ok]))
    assert np.all(cols["diameter_mm"][: len(truth)] > 10)


def test_prior_bias_mssd_is_the_analytic_rotation_error():
    """prior_bias turns the true pose by B = Exp(-alpha Log R_cur_ref) in the camera frame, translation exact:
    an asymmetric object's MSSD is the largest |(B - I) R x| over its vertices (no symmetry to take off), a
    symmetric one's is at most that."""
    _, info, cols, truth, motion = _step("prior_bias", reconstructor_kwargs={"alpha": 0.5})
    B = so3.exp(-0.5 * so3.log(motion.R_cur_ref))
    checked = 0
    for i, o in enumerate(truth):
        if not info["valid"][i]:
            continue
        x = np.asarray(o.canonical_mesh.vertices) * o.scale_m * 1000.0
        want = np.max(np.linalg.norm((x @ o.R_cam_obj.T) @ (B - np.eye(3)).T, axis=1))
        got = cols["mssd_mm"][i]
        if o.symmetry == "none":
            assert abs(got - want) < 1e-6 * want, (o.name, got, want)
            checked += 1
        else:
            assert got <= want + 1e-9
    assert checked >= 1
