#!/usr/bin/env python
"""Generate the shipped sample trajectory ``robots/panda/trajectories/wrist_rotation_sweep.csv``.

A recorded-style Franka log of the study's real-robot experiment: the arm rotates the wrist D435 about its
optical centre (roll to +-20 deg, then pitch +-15 deg, then yaw +-15 deg, each with a minimum-jerk
profile), and the file holds what the joint encoders would read at 30 Hz, servo lag included.

How it is made (deterministic: no random numbers; rerun it and the file comes out byte-identical on the
same platform)

1. The arm alone: ``rotenv.sim.robot.panda_spec()`` compiled with contacts off (nothing to touch) and a
   1 kHz physics step (libfranka's control rate); every body carries ``gravcomp="1"`` from the MJCF.
2. The start pose is the tabletop scene's reference ("reach") pose, computed from
   ``scenes/tabletop/scene.json``'s ``camera`` block with ``rotenv.sim.robot.look_at_qpos`` exactly as
   ``rotenv.sim.scene.build_scene`` does. (``rotenv.sim.robot.REACH_QPOS`` is the pose for a look-at
   point at table height, z = 0; the scene looks 4 cm higher, so the two differ by up to 0.11 rad in
   joint 4. The scene's pose is the one a replay's reference view should match.)
3. Plan: the commanded camera rotation ``a(t) = (roll, pitch, yaw)`` (rotenv's camera convention,
   ``R_world_cam(a) = R_world_cam(0) @ Rot(a)``), minimum-jerk segments 0 -> +A -> -A -> 0 per axis with
   short holds; at every 30 Hz waypoint ``solve_camera_ik`` (damped least squares, warm-started from the
   previous waypoint) gives the joints that hold the optical centre where it was at t = 0.
4. Servo simulation: the IK waypoints, linearly interpolated at 1 kHz, are the position-servo targets
   (``data.ctrl``); ``mj_step`` runs the servos (kp/kv of panda.xml) against the arm's inertia. The
   ACHIEVED joint positions (``data.qpos``) are sampled at the 30 Hz frame instants and written, rounded to
   1e-6 rad, with the robot clock's time stamps (1 ms resolution): the lag behind the command is the
   servo lag a real log shows.

Run: ``python scripts/make_sample_trajectory.py`` (writes the shipped file and prints its statistics), or
``--out FILE --duration-s 3`` for a shorter variant.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from rotenv.camera import action_from_rot, rot_from_action
from rotenv.sim import robot
from rotenv.sim.scene import load_scene_spec

RATE_HZ = 30.0
PHYSICS_DT_S = 0.001
DEFAULT_DURATION_S = 9.6
SAMPLE_NAME = "wrist_rotation_sweep.csv"
#: (roll, pitch, yaw) amplitudes in degrees, as the study's real-robot sweep.
AMPLITUDES_DEG = (20.0, 15.0, 15.0)


def default_output() -> Path:
    from rotenv.sim import assets

    return assets.robots_dir() / "panda" / "trajectories" / SAMPLE_NAME


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def rotation_plan(duration_s: float = DEFAULT_DURATION_S,
                  amplitudes_deg: tuple[float, float, float] = AMPLITUDES_DEG) -> list[tuple[float, np.ndarray]]:
    """Keyframes ``(duration weight, target (roll, pitch, yaw) rad)``; the segment into each keyframe is a
    minimum-jerk move (a hold where the target repeats). Weights are scaled to ``duration_s`` overall."""
    A = np.radians(np.asarray(amplitudes_deg, dtype=np.float64))
    zero = np.zeros(3)
    keys: list[tuple[float, np.ndarray]] = [(0.4, zero)]  # initial hold
    for axis, (w_out, w_swing) in enumerate(((1.0, 1.6), (0.8, 1.3), (0.8, 1.3))):
        e = np.zeros(3)
        e[axis] = A[axis]
        keys += [(w_out, e), (0.2, e), (w_swing, -e), (0.2, -e), (w_out, zero), (0.3, zero)]
    keys.append((0.4, zero))  # final hold
    scale = duration_s / sum(w for w, _ in keys)
    return [(w * scale, k) for w, k in keys]


def commanded_rotation(t: np.ndarray, plan: list[tuple[float, np.ndarray]]) -> np.ndarray:
    """Commanded (roll, pitch, yaw) rad at times ``t`` (T,) -> (T, 3)."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros((len(t), 3))
    t0, prev = 0.0, np.zeros(3)
    for dur, target in plan:
        s = (t - t0) / dur
        active = (t >= t0)
        out[active] = prev + _min_jerk(s[active])[:, None] * (target - prev)
        t0, prev = t0 + dur, target
    return out


def scene_reach_qpos(model: mujoco.MjModel, data: mujoco.MjData, scene: str = "tabletop") -> np.ndarray:
    """The scene's reference arm pose, computed as ``rotenv.sim.scene.build_scene`` does."""
    spec = load_scene_spec(scene)
    return robot.look_at_qpos(model, data, np.array(spec.camera_position), np.array(spec.camera_look_at),
                              np.array(spec.camera_up_hint))


def arm_model() -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = robot.panda_spec()
    spec.option.timestep = PHYSICS_DT_S
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    model = spec.compile()
    return model, mujoco.MjData(model)


@dataclass(frozen=True)
class Sample:
    time_s: np.ndarray          # (T,) robot-clock time stamps of the frames
    q: np.ndarray               # (T, 7) achieved joints, rounded as written
    q_cmd: np.ndarray           # (T, 7) IK waypoints (the commanded joints) at the frame times
    a_cmd: np.ndarray           # (T, 3) commanded camera rotation (rad)
    a_achieved: np.ndarray      # (T, 3) achieved camera rotation by FK of q (rad)
    centre_drift_m: np.ndarray  # (T,) optical-centre distance from its t = 0 position (FK of q)
    q_start: np.ndarray         # (7,) the scene's reach pose


def make_sample(duration_s: float = DEFAULT_DURATION_S, rate_hz: float = RATE_HZ,
                scene: str = "tabletop") -> Sample:
    model, data = arm_model()
    idx = robot.arm_indices(model)
    q0 = scene_reach_qpos(model, data, scene)
    robot.set_arm_qpos(model, data, q0)
    R_ref, p_ref = robot.camera_pose_world(model, data)

    plan = rotation_plan(duration_s)
    n_frames = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    t_frames = np.arange(n_frames) / rate_hz
    a_cmd = commanded_rotation(t_frames, plan)

    # IK per 30 Hz waypoint, warm-started from the previous one.
    q_way = np.empty((n_frames, 7))
    q_prev = q0.copy()
    for k in range(n_frames):
        ik = robot.solve_camera_ik(model, data, R_ref @ rot_from_action(a_cmd[k]), p_ref, q_prev)
        if not ik.converged:
            raise RuntimeError(f"IK failed at t = {t_frames[k]:.3f} s for rotation "
                               f"{np.degrees(a_cmd[k]).round(2).tolist()} deg: {ik}")
        q_way[k] = q_prev = ik.qpos

    # Servo simulation at 1 kHz: linear interpolation of the waypoints as targets, achieved joints sampled at
    # the frame instants (nearest physics tick: the robot clock's time stamp).
    dt = model.opt.timestep
    n_steps = int(round(t_frames[-1] / dt))
    sample_step = np.round(t_frames / dt).astype(int)
    q_log = np.empty((n_frames, 7))
    time_log = np.empty(n_frames)
    robot.set_arm_qpos(model, data, q0)
    data.time = 0.0
    k_next = 0
    for step in range(n_steps + 1):
        while k_next < n_frames and sample_step[k_next] == step:
            q_log[k_next] = data.qpos[idx.qpos]
            time_log[k_next] = step * dt
            k_next += 1
        if step == n_steps:
            break
        t_next = (step + 1) * dt
        target = np.array([np.interp(t_next, t_frames, q_way[:, j]) for j in range(7)])
        data.ctrl[idx.actuator] = target
        mujoco.mj_step(model, data)

    q_log = np.round(q_log, 6)
    time_log = np.round(time_log, 3)
    a_ach = np.empty((n_frames, 3))
    drift = np.empty(n_frames)
    for k in range(n_frames):
        robot.set_arm_qpos(model, data, q_log[k])
        R, p = robot.camera_pose_world(model, data)
        a_ach[k] = action_from_rot(R_ref.T @ R)
        drift[k] = np.linalg.norm(p - p_ref)
    return Sample(time_log, q_log, q_way, a_cmd, a_ach, drift, q0)


def write_csv(sample: Sample, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["time_s," + ",".join(robot.ARM_JOINTS)]
    for t, q in zip(sample.time_s, sample.q):
        lines.append(f"{t:.3f}," + ",".join(f"{v:.6f}" for v in q))
    path.write_text("\n".join(lines) + "\n")
    return path


def stats(sample: Sample) -> dict:
    lag_deg = np.degrees(np.abs(sample.a_achieved - sample.a_cmd)).max(axis=0)
    return {
        "frames": int(len(sample.time_s)),
        "duration_s": float(sample.time_s[-1] - sample.time_s[0]),
        "rate_hz": float((len(sample.time_s) - 1) / (sample.time_s[-1] - sample.time_s[0])),
        "max_abs_rotation_deg": dict(zip(("roll", "pitch", "yaw"),
                                         np.degrees(np.abs(sample.a_achieved)).max(axis=0).round(3).tolist())),
        "max_tracking_lag_deg": dict(zip(("roll", "pitch", "yaw"), lag_deg.round(3).tolist())),
        "max_joint_lag_rad": float(np.abs(sample.q - sample.q_cmd).max()),
        "max_optical_centre_drift_mm": float(1e3 * sample.centre_drift_m.max()),
        "start_qpos": sample.q_start.round(6).tolist(),
    }


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", type=Path, default=None, help=f"CSV to write (default: the shipped {SAMPLE_NAME})")
    p.add_argument("--duration-s", type=float, default=DEFAULT_DURATION_S, help="length of the sweep")
    p.add_argument("--rate-hz", type=float, default=RATE_HZ, help="recording rate")
    a = p.parse_args(argv)
    if not (a.duration_s > 0 and a.rate_hz > 0):
        p.error("--duration-s and --rate-hz must be > 0")
    sample = make_sample(a.duration_s, a.rate_hz)
    out = write_csv(sample, a.out if a.out is not None else default_output())
    s = stats(sample)
    print(f"wrote {out}: {s['frames']} frames, {s['duration_s']:.3f} s at {s['rate_hz']:.1f} Hz")
    print("  max |achieved rotation| (deg): " + ", ".join(f"{k} {v:.2f}" for k, v in s["max_abs_rotation_deg"].items()))
    print("  max servo tracking lag (deg):  " + ", ".join(f"{k} {v:.2f}" for k, v in s["max_tracking_lag_deg"].items()))
    print(f"  max optical-centre drift: {s['max_optical_centre_drift_mm']:.3f} mm (FK of the recorded joints)")
    return {"path": out, **s}


if __name__ == "__main__":
    main(sys.argv[1:])
    sys.exit(0)
