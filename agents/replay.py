"""Trajectory replay: drive the env (``control="joints"``) through a recorded Franka trajectory.

The episode's reference view is taken with the arm at the trajectory's first frame; every frame (the first
included, as a zero-motion check) is then set kinematically, rendered, reconstructed and compared with the
reference after undoing the full forward-kinematics camera motion (rotation and translation) of that frame.
Without a file the shipped sample ``robots/panda/trajectories/wrist_rotation_sweep.csv`` is replayed
(a wrist roll/pitch/yaw sweep about the optical centre with servo lag, see ``scripts/make_sample_trajectory.py``).

Output folder (``out_dir``): ``records.csv`` (written as each frame finishes) and ``records.parquet`` — the
same columns as a sweep (``axis = "replay"``, ``view = "frame=<k>"``, ``angle_deg`` = the achieved camera rotation angle,
``roll_deg/pitch_deg/yaw_deg`` = the achieved camera rotation in rotenv's (roll, pitch, yaw) convention)
plus ``frame`` (index in the file), ``time_s`` (since the first frame), ``cam_translation_mm`` (optical
centre displacement from the reference view) and ``trajectory`` (the file's name); ``drift.png`` (drift over
time); ``summary.md``; ``config.json``; ``records.journal`` (the frames whose rows are complete in
``records.csv``). A rerun into the same folder with the same configuration cuts ``records.csv`` back to
the last journalled frame (dropping a row a kill left half written) and replays only the frames not
journalled.
"""
from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pandas as pd
from tqdm.auto import tqdm

import rotenv
from rotenv import so3
from rotenv.sim import assets
from rotenv.camera import AXES, rot_from_action
from rotenv.agents.sweep import config_diff, record_context
from rotenv.agents.sweep_config import View
from rotenv.errors import InvalidConfigError
from rotenv.reporting.plots import save_figure
from rotenv.reporting.tables import layout_table
from rotenv.io.records import Journal, RecordWriter, check_output_dir, rows_from_info, write_json
from rotenv.io.trajectory import load_trajectory, subsample
from rotenv.io.trajectory_data import Trajectory

SAMPLE_RELPATH = ("panda", "trajectories", "wrist_rotation_sweep.csv")
KEY_COLUMNS = ("frame",)


def sample_trajectory_path() -> Path:
    """The shipped sample trajectory (a wrist rotation sweep, CSV)."""
    path = assets.robots_dir().joinpath(*SAMPLE_RELPATH)
    if not path.is_file():
        raise FileNotFoundError(f"the sample trajectory is missing at {path}; regenerate it with "
                                f"`python scripts/make_sample_trajectory.py` in a rotenv checkout")
    return path


def _context(env, seed: int, traj_name: str, frame: int, time_s: float, info: dict) -> dict:
    """The record columns of one replayed frame: the sweep's own (:func:`rotenv.agents.sweep.record_context`,
    the pipeline as the env resolved it) and the frame's (time, camera translation, trajectory)."""
    a = np.asarray(info["camera_rotation_rad"], dtype=np.float64)
    roll, pitch, yaw = np.degrees(a) + 0.0  # no -0.0 in the records
    view = View("replay", (float(roll), float(pitch), float(yaw)), so3.angle_deg(rot_from_action(a)))
    ctx = record_context(env, env.source.spec.name, 0, seed, view)
    ctx["view"] = f"frame={int(frame)}"
    ctx.update(frame=int(frame), time_s=float(time_s),
               cam_translation_mm=float(1e3 * np.linalg.norm(info["camera_translation_m"])), trajectory=traj_name)
    return ctx


def _check_env_kwargs(env_kwargs: dict) -> dict:
    kw = dict(env_kwargs or {})
    kw.pop("record_timings", None)  # replay sets it (step_ms column)
    control = kw.pop("control", "joints")
    if control != "joints":
        raise InvalidConfigError(f"replay drives the arm's joints; env_kwargs control={control!r} is not allowed "
                                 f"(it is always 'joints')")
    if kw.get("rotation_mode", "camera") != "camera":
        # A log holds the joint positions the arm reached (its servo lag is in them already), so they are
        # set as they are; robot mode would servo towards each one from the reference pose: a second lag.
        raise InvalidConfigError(f"replay sets the recorded (achieved) joint positions directly; "
                                 f"rotation_mode={kw['rotation_mode']!r} would servo towards them and add a second "
                                 f"lag, so only rotation_mode='camera' (the default) is allowed")
    return kw


def _frame_key(frame) -> tuple[str]:
    """A frame's key in ``records.journal`` (its index in the file, as text: how the CSV holds it)."""
    return (str(int(frame)),)


def _select_frames(full: Trajectory, every_n: int, max_frames: int | None) -> Trajectory:
    if max_frames is not None:
        return subsample(full, max_frames=max_frames)
    return subsample(full, every_n=every_n) if every_n != 1 else full


def _check_same_replay(out: Path, cfg: dict) -> None:
    """A folder that holds a replay (``config.json``) may only be resumed with the same configuration."""
    cfg_path = out / "config.json"
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        if old != cfg:
            raise InvalidConfigError(f"{out} holds a replay with a different configuration ({cfg_path}); use "
                                     f"another --out or delete it. Differs (existing -> requested): "
                                     f"{config_diff(old, json.loads(json.dumps(cfg, default=str)))}")


def _open_output(out: Path, cfg: dict) -> tuple[RecordWriter, Journal, set]:
    """Create ``out`` (with ``config.json``), cut ``records.csv`` back to its last journalled frame (a kill
    mid-append leaves a torn row, which is dropped and that frame replayed) and return the writer, the
    journal and the frame keys already done."""
    out.mkdir(parents=True, exist_ok=True)
    if not (out / "config.json").exists():
        write_json(out / "config.json", cfg)
    journal = Journal(out, out / "records.csv", key_columns=KEY_COLUMNS, key_fn=_frame_key)
    done = journal.recover()
    return RecordWriter(out), journal, done


def run_replay(path: str | Path | None = None, out_dir: str | Path | None = None, env_kwargs: dict | None = None,
               seed: int = 0, every_n: int = 1, progress: bool = True, *, episode: int | None = None,
               max_frames: int | None = None) -> dict:
    """Replay a trajectory file (default: the shipped sample) and measure drift frame by frame.

    Args:
        path: CSV / NPZ / LeRobot Parquet trajectory (see :mod:`rotenv.io.trajectory_formats` for the schemas).
        out_dir: folder for records, ``drift.png`` and ``summary.md``; ``None`` writes nothing (records are
            still returned). A rerun into it with the same configuration resumes: ``records.journal``
            lists the frames whose rows are complete in ``records.csv`` (as a sweep's journal does).
        env_kwargs: rotenv env kwargs (scene, reconstructor, depth, gar, width, ...); ``control`` is
            always ``"joints"``.
        seed: the episode's seed (scene layout and sensor noise).
        every_n / max_frames: replay every n-th frame / at most this many evenly spread frames.
        episode: LeRobot Parquet only, the ``episode_index`` to replay.

    Returns ``{"paths": {...}, "summary": {...}, "records": DataFrame}``. Nothing is written before the
    trajectory, the env settings and an existing folder's configuration have been checked.
    """
    env_kwargs = _check_env_kwargs(env_kwargs or {})
    file = sample_trajectory_path() if path is None else Path(path)
    full = load_trajectory(file, episode=episode)
    traj = _select_frames(full, every_n, max_frames)
    out = check_output_dir(out_dir) if out_dir is not None else None
    cfg = json.loads(json.dumps({"trajectory": str(file.resolve()), "source": full.source, "episode": episode,
                                 "env_kwargs": env_kwargs, "seed": seed, "every_n": every_n,
                                 "max_frames": max_frames}, default=str))
    if out is not None:
        _check_same_replay(out, cfg)
    env = gym.make(rotenv.ENV_ID, control="joints", record_timings=True, max_episode_steps=max(len(traj), 1),
                   **env_kwargs).unwrapped  # a bad env setting raises here, before anything is written
    writer, journal, done, rows_mem = None, None, set(), []
    try:
        if out is not None:
            writer, journal, done = _open_output(out, cfg)
        todo = [k for k in range(len(traj)) if _frame_key(traj.frame_index[k]) not in done]
        bar = tqdm(total=len(traj), initial=len(traj) - len(todo), desc="replay", unit="frame",
                   disable=not progress, dynamic_ncols=True)
        try:
            if todo:
                env.reset(seed=seed, options={"arm_qpos": traj.q[0]})
            for k in todo:
                _, _, _, _, info = env.step(traj.q[k])
                rows = rows_from_info(info, _context(env, seed, file.name, traj.frame_index[k],
                                                     traj.time_s[k], info))
                if writer is not None:
                    writer.append(rows)
                    journal.commit(_frame_key(traj.frame_index[k]))
                else:
                    rows_mem.extend(rows)
                bar.set_postfix(t=f"{traj.time_s[k]:.2f}s")
                bar.update(1)
        finally:
            bar.close()
    finally:
        env.close()
    return _results(df=writer.close() if writer is not None else pd.DataFrame(rows_mem), traj=traj, full=full,
                   out=out, writer=writer, journal=journal, file=file, env_kwargs=env_kwargs)


def _results(df: pd.DataFrame, traj: Trajectory, full: Trajectory, out: Path | None, writer, journal, file: Path,
            env_kwargs: dict) -> dict:
    """Summary, plot and Markdown summary of a replay's records; the result dict of :func:`run_replay`."""
    summary = summarise(df, traj, full)
    paths: dict = {}
    if out is not None:
        paths.update(config=out / "config.json", records_csv=writer.csv_path, records_parquet=writer.parquet_path,
                     journal=journal.path)
        if len(df):
            paths["drift_plot"] = plot_drift(df, out, title=f"replay of {file.name}")
            paths["summary"] = write_replay_summary(df, summary, out, env_kwargs)
    return {"paths": paths, "summary": summary, "records": df}


# -- aggregation, plot and summary -------------------------------------------------------------------------

def per_frame(df: pd.DataFrame) -> pd.DataFrame:
    """One row per frame: time, achieved camera motion and medians over valid objects."""
    if not len(df):
        return pd.DataFrame()
    first = df.groupby("frame", sort=True).first()
    out = first[["time_s", "angle_deg", "roll_deg", "pitch_deg", "yaw_deg", "cam_translation_mm"]].copy()
    v = df[df["valid"]]
    for col in ("icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift"):
        out[f"{col}_median"] = v.groupby("frame")[col].median().reindex(out.index)
    out["valid_objects"] = v.groupby("frame").size().reindex(out.index).fillna(0).astype(int)
    out["objects"] = df.groupby("frame").size()
    return out


def summarise(df: pd.DataFrame, traj: Trajectory, full: Trajectory) -> dict:
    pf = per_frame(df)
    s = {"trajectory": full.source, "frames_in_file": int(len(full)), "frames_replayed": int(pf.shape[0]),
         "duration_s": float(full.duration_s), "rows": int(len(df))}
    if not len(pf):
        return s
    s.update({
        "max_abs_rotation_deg": {ax: float(pf[f"{ax}_deg"].abs().max()) for ax in AXES},
        "max_rotation_angle_deg": float(pf["angle_deg"].max()),
        "max_cam_translation_mm": float(pf["cam_translation_mm"].max()),
        "valid_pair_rate": float(df["valid"].mean()),
    })
    # aggregates over the frames after the first (the first frame is the reference view itself)
    moved = pf[pf.index != traj.frame_index[0]] if len(pf) > 1 else pf
    for col in ("icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift"):
        m = moved[f"{col}_median"]
        if m.notna().any():
            s[f"{col}_median_over_frames"] = float(m.median())
            s[f"{col}_max_frame_median"] = float(m.max())
    if moved["icp_c_deg_median"].notna().any():
        worst = moved["icp_c_deg_median"].idxmax()
        s["worst_frame"] = {"frame": int(worst), "time_s": float(pf.loc[worst, "time_s"]),
                            "icp_c_deg_median": float(pf.loc[worst, "icp_c_deg_median"]),
                            "rotation_deg": [float(pf.loc[worst, f"{ax}_deg"]) for ax in AXES]}
    return s


def _floor_limits(ax, y, floor: float) -> None:
    """A panel whose values are all within ``floor`` of 0 (float noise, e.g. 1e-15) is drawn on +-``floor``:
    autoscaling would blow the noise up into a signal."""
    y = np.asarray(y, dtype=np.float64)
    y = y[np.isfinite(y)]
    if len(y) and np.abs(y).max() < floor:
        ax.set_ylim(-floor, floor)


def plot_drift(df: pd.DataFrame, out_dir: Path, title: str = "replay") -> Path:
    """``drift.png``: achieved camera motion, ICP-C (layout and GAR) and translation drift over time."""
    return save_figure(drift_figure(df, title), Path(out_dir) / "drift.png", dpi=110)


def drift_figure(df: pd.DataFrame, title: str = "replay"):
    """The figure of :func:`plot_drift`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pf = per_frame(df)
    t = pf["time_s"].to_numpy()
    fig, axs = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ax = axs[0]
    for axis, colour in zip(AXES, ("tab:purple", "tab:orange", "tab:green")):
        ax.plot(t, pf[f"{axis}_deg"], color=colour, label=axis)
    ax.plot(t, pf["angle_deg"], color="k", lw=0.8, ls="--", label="|rotation|")
    ax.set_ylabel("camera rotation (deg)")
    ax.legend(loc="upper right", fontsize=8, ncol=4)
    ax = axs[1]
    for col, label, colour in (("icp_c_deg", "layout ICP-C", "tab:red"), ("gar_icp_c_deg", "layout + GAR ICP-C", "tab:blue"),
                               ("rot_err_deg", "rot_err", "tab:gray")):
        y = pf[f"{col}_median"]
        if y.notna().any():
            ax.plot(t, y, color=colour, label=label, lw=1.2 if col != "rot_err_deg" else 0.8)
    ax.set_ylabel("median over valid objects (deg)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axs[2]
    ax.plot(t, pf["trans_drift_median"], color="tab:brown", label="trans drift (median, / L_diag)")
    ax.set_ylabel("translation drift")
    _floor_limits(ax, pf["trans_drift_median"], 1e-4)
    ax2 = ax.twinx()
    ax2.plot(t, pf["cam_translation_mm"], color="tab:cyan", lw=0.8, ls=":", label="camera translation (mm)")
    ax2.set_ylabel("camera translation (mm)")
    _floor_limits(ax2, pf["cam_translation_mm"], 1e-3)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper right", fontsize=8)
    ax.set_xlabel("time (s)")
    for a in axs:
        a.grid(alpha=0.3)
    rec = ", ".join(sorted(set(df["reconstructor"].astype(str))))
    fig.suptitle(f"{title}: drift against the first frame after FK compensation ({rec}, "
                 f"{', '.join(sorted(set(df['depth'].astype(str))))} depth)", fontsize=10)
    return fig


def _fmt(x, f=".4f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, f)


def _md_table(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    out = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        out.append("| " + " | ".join(_fmt(float(r[c])) if isinstance(r[c], (float, np.floating)) else str(r[c])
                                     for c in cols) + " |")
    return "\n".join(out)


def write_replay_summary(df: pd.DataFrame, s: dict, out_dir: Path, env_kwargs: dict) -> Path:
    lt = layout_table(df)
    rot = s.get("max_abs_rotation_deg", {})
    lines = [f"# rotenv replay: {s['trajectory']}", "",
             f"{s['frames_replayed']} of {s['frames_in_file']} frames over {s['duration_s']:.2f} s; "
             f"env {', '.join(f'{k}={v}' for k, v in env_kwargs.items()) or '(defaults)'}.", "",
             "Achieved camera motion relative to the first frame (forward kinematics): max |roll| "
             f"{_fmt(rot.get('roll'), '.2f')}, |pitch| {_fmt(rot.get('pitch'), '.2f')}, |yaw| {_fmt(rot.get('yaw'), '.2f')} "
             f"deg; max rotation angle {_fmt(s.get('max_rotation_angle_deg'), '.2f')} deg; max optical-centre "
             f"translation {_fmt(s.get('max_cam_translation_mm'), '.2f')} mm. Every metric compensates this full "
             "relative pose.", "",
             f"{100 * s.get('valid_pair_rate', float('nan')):.1f} % of (object, frame) pairs pass the visibility filter.",
             "", "## Layout consistency over the replay (frames after the first)", "",
             "Medians over valid (object, frame) pairs, the first frame excluded.", ""]
    if len(lt):
        lines += [_md_table(lt), ""]
    lines += ["## Per-frame medians", "", "Each frame's median over its valid objects, then the median and the maximum "
              "of those over the frames after the first.", "",
              "| metric | median over frames | max over frames |", "|---|---|---|"]
    for col in ("icp_c_deg", "gar_icp_c_deg", "rot_err_deg", "trans_drift", "scale_drift"):
        if f"{col}_median_over_frames" in s:
            lines.append(f"| {col} | {_fmt(s[f'{col}_median_over_frames'])} | {_fmt(s[f'{col}_max_frame_median'])} |")
    if "worst_frame" in s:
        w = s["worst_frame"]
        lines += ["", f"Worst frame: {w['frame']} at t = {w['time_s']:.3f} s, ICP-C median "
                      f"{w['icp_c_deg_median']:.3f} deg, camera (roll, pitch, yaw) "
                      f"{', '.join(f'{x:+.2f}' for x in w['rotation_deg'])} deg.", ""]
    lines += ["See `drift.png` for the time series and `records.parquet` for every (frame, object) row.", ""]
    path = Path(out_dir) / "summary.md"
    path.write_text("\n".join(lines))
    return path
