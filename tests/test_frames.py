"""Frame folders and the protocol on recorded frames.

* Round trip: the env's homography-mode reference renders written as a frame folder and swept with
  ``frames=`` give the env's own homography-mode records on the same scenes (every object, every metric).
* Plane gravity (``gravity="plane"``) on rendered frames stays within a bound over seeded scenes and the
  action box, with true and with ``sensor`` depth.
* Readers: an ADT provider stand-in (``tests/adt_standin.py``) and a RealSense recording written by
  pyrealsense2's own recorder import to the expected frame folder contents; malformed sources and folders
  raise errors naming the file and the field.
"""
from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from rotenv import so3
from rotenv.camera import backproject, project, rot_from_action
from rotenv.envs.frames import make_frames_env
from rotenv.io.frames import FrameData, FrameFolderError, FrameObject, read_frame_folder, write_frame_folder
from rotenv.io.realsense import RealSenseImportConfig
from rotenv.agents.sim_frames import write_sim_frames
from rotenv.cli.frames import frames_sweep_config

SEEDS = (0, 1)
#: metric columns of the records compared in the round trip
GAR_COLS = ("gar_icp_c_deg", "gar_rot_err_deg", "gar_tilt_err_deg")
#: measured: layout and penetration metrics agree to < 1e-12 (deg / unitless). GAR's iterative refinement
#: stops at its optimiser's tolerance, so the 1e-16 difference between the env's gravity (from MuJoCo's camera
#: matrix) and the frames' (the reference gravity turned by R_a) moves it by up to 1.2e-3 deg (a mug in a flat
#: basin of the GAR loss, seed 0, pitch -20); the bound is a few times that
TOL, TOL_GAR = 1e-9, 5e-3
#: plane gravity: measured max 0.019 deg (gt depth) and 0.024 deg (sensor depth) at 320x240 over 4 seeded
#: scenes and 15 views each (the action box's corners, the axis extremes, the reference)
PLANE_BOUND_DEG = 0.1


@pytest.fixture(scope="module")
def sim_frames_640(tmp_path_factory) -> Path:
    """The env's reference renders (homography mode, default 640x480) of SEEDS as a frame folder."""
    d = tmp_path_factory.mktemp("frames") / "sim640"
    write_sim_frames(d, SEEDS)
    return d


@pytest.fixture(scope="module")
def sim_frames_small(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("frames") / "sim320"
    write_sim_frames(d, (0, 1, 2, 3), width=320, height=240)
    return d


def test_round_trip_sweep_matches_env_homography(sim_frames_640, tmp_path):
    """``sweep --frames`` of the written references == the env's homography sweep (same plan, seeds, defaults)."""
    from rotenv.agents.sweep import SweepConfig, run_sweep
    from rotenv.io.records import load_records

    plan = dict(axes=("roll", "pitch", "yaw"), step_deg=20.0, grid=({"views": [[30, -20, 20], [-20, 15, -20]]},))
    env_cfg = SweepConfig(**plan, seeds=SEEDS, env_kwargs={"rotation_mode": "homography"})
    fr_cfg = SweepConfig(**plan, frames=str(sim_frames_640))
    a = load_records(run_sweep(env_cfg, tmp_path / "env", progress=False)["records_csv"])
    b = load_records(run_sweep(fr_cfg, tmp_path / "frames", progress=False)["records_csv"])
    assert set(b["scene"]) == {str(sim_frames_640)} and set(b["seed"]) == set(SEEDS)
    key = ["episode", "axis", "view", "object"]
    m = a.merge(b, on=key, suffixes=("_env", "_fr"), validate="one_to_one")
    assert len(m) == len(a) == len(b) and len(a) >= 2 * 11 * 4
    assert (m["valid_env"] == m["valid_fr"]).all() and m["valid_env"].sum() > len(m) // 2
    compared = 0
    for col in [c for c in a.columns if c.endswith(("_deg", "_drift")) or c.startswith(("pen_rate", "gar_pen"))]:
        x, y = m[f"{col}_env"].to_numpy(float), m[f"{col}_fr"].to_numpy(float)
        assert (np.isnan(x) == np.isnan(y)).all(), col
        if np.isfinite(x).any():
            tol = TOL_GAR if col in GAR_COLS else TOL
            assert np.nanmax(np.abs(x - y)) <= tol, (col, np.nanmax(np.abs(x - y)))
            compared += 1
    assert compared >= 12
    # the frames carry every object's pose: the accuracy metric is there, as in the env
    assert np.isfinite(m.loc[m["valid_fr"], "tilt_err_deg_fr"]).all()


def _box_views() -> list[np.ndarray]:
    """The corners of the action box, the six axis extremes and the reference view (radians)."""
    corners = [np.radians(v) for v in itertools.product((-30, 30), (-20, 20), (-20, 20))]
    axes = [np.radians(v) for v in ((30, 0, 0), (-30, 0, 0), (0, 20, 0), (0, -20, 0), (0, 0, 20), (0, 0, -20))]
    return corners + axes + [np.zeros(3)]


def test_plane_gravity_bound_over_scenes_and_action_box(sim_frames_small):
    table = {}
    for depth in ("gt", "sensor"):
        env = make_frames_env(sim_frames_small, width=320, height=240, gravity="plane", depth=depth, gar=True)
        errs = []
        for k in range(len(env.source.folder)):
            obs, info = env.reset(seed=k, options={"frame": k})
            errs.append(info["gravity_err_deg"])
            for a in _box_views():
                obs, _, _, _, info = env.step(a)
                errs.append(info["gravity_err_deg"])
                # obs["gravity"] is the estimate GAR used; its angle to the truth is the reported error
                g_true = rot_from_action(a).T @ env.source.folder.true_gravity_cam(k)
                assert so3.vector_angle_deg(obs["gravity"].astype(float), g_true) == pytest.approx(
                    info["gravity_err_deg"], abs=1e-3)
        if depth == "sensor":  # reproducible: the same seed and view give the same estimate
            env.reset(seed=1, options={"frame": 1})
            again = [env.step(a)[4]["gravity_err_deg"] for a in _box_views()]
            assert again == errs[len(_box_views()) + 2: 2 * len(_box_views()) + 2]
        env.close()
        e = np.array(errs)
        table[depth] = (e.mean(), e.max())
        assert np.isfinite(e).all() and e.max() < PLANE_BOUND_DEG, (depth, e.max())
    print("plane gravity error (deg): " + ", ".join(f"{d}: mean {m:.4f} max {x:.4f}" for d, (m, x) in table.items()))


def test_franka_env_plane_gravity(sim_frames_small):
    from helpers import make_env

    env = make_env(gravity="plane")
    _, info = env.reset(seed=3)
    _, _, _, _, info2 = env.step(np.radians([20.0, -10.0, 10.0]))
    assert 0 <= info["gravity_err_deg"] < PLANE_BOUND_DEG and 0 <= info2["gravity_err_deg"] < PLANE_BOUND_DEG
    env.close()
    gt = make_env()
    _, info = gt.reset(seed=3)
    assert info["gravity_err_deg"] == 0.0
    gt.close()


def test_frames_without_truth_give_consistency_metrics_only(sim_frames_small, tmp_path):
    """Strip the poses and gravity: layouts and GAR (plane) still scored, accuracy and gravity error NaN."""
    F = read_frame_folder(sim_frames_small)
    frames = [F.load(0)]
    bare = [FrameData(f.rgb, f.depth_m, f.instance, f.K, tuple(FrameObject(o.name, o.kind) for o in f.objects))
            for f in frames]
    write_frame_folder(tmp_path / "bare", bare)
    with pytest.raises(ValueError, match="gravity='gt' needs the true gravity"):
        make_frames_env(tmp_path / "bare", width=320, height=240).reset()
    env = make_frames_env(tmp_path / "bare", width=320, height=240, gravity="plane")
    env.reset()
    _, _, _, _, info = env.step(np.radians([10.0, 0.0, 0.0]))
    v = info["valid"]
    assert v.sum() >= 2 and np.isfinite(info["icp_c_deg"][v]).all() and np.isfinite(info["gar_icp_c_deg"][v]).all()
    assert np.isnan(info["tilt_err_deg"]).all() and np.isnan(info["gravity_err_deg"])
    # a source camera narrower than the target crop is refused with the way out
    narrow = [FrameData(f.rgb, f.depth_m, f.instance, f.K * np.array([[4, 1, 1], [1, 4, 1], [1, 1, 1]]), f.objects)
              for f in bare]
    write_frame_folder(tmp_path / "narrow", narrow)
    with pytest.raises(ValueError, match="must exceed the target's.*target_hfov_deg"):
        make_frames_env(tmp_path / "narrow", width=320, height=240, gravity="plane").reset()
    # the 16-bit mm depth PNG round trip: within half a millimetre of the float depth
    back = read_frame_folder(tmp_path / "bare").load(0)
    assert np.abs(back.depth_m - frames[0].depth_m).max() <= 0.0005 + 1e-6
    assert (back.instance == frames[0].instance).all() and (back.rgb == frames[0].rgb).all()


# -- readers
def test_adt_standin_imports_to_expected_frames(tmp_path):
    pytest.importorskip("projectaria_tools")
    from adt_standin import AdtProviderStandIn, OBJ_IDS

    from rotenv.gravity.plane import plane_gravity
    from rotenv.io.adt import AdtImportConfig, import_adt

    src = AdtProviderStandIn()
    _, n = import_adt(src, tmp_path / "adt", AdtImportConfig(size_px=64, focal_px=36.0, min_pixels=10))
    F = read_frame_folder(tmp_path / "adt")
    assert n == len(F) == 2 and np.allclose(F.gravity_world, [0, 0, -1])
    for i, t in enumerate(src.stamps):
        fr = F.load(i)
        assert fr.frame_id == str(t) and fr.rgb.shape == (64, 64, 3)
        # upright pinhole: f = 36 px, principal point (W - 1) / 2 (projectaria's linear camera), rotated
        assert np.allclose(fr.K, [[36, 0, 31.5], [0, 36, 31.5], [0, 0, 1]])
        assert {o.name for o in fr.objects} <= {f"box_{k}" for k in OBJ_IDS} and len(fr.objects) >= 1
        g = F.true_gravity_cam(i)
        assert np.allclose(g, fr.gravity_cam)
        # the camera pose and K together: the table imported as background is perpendicular to gravity
        pts = backproject(fr.depth_m, fr.K)
        assert so3.vector_angle_deg(plane_gravity(pts[(fr.instance == 0) & (fr.depth_m > 0)]), g) < 0.2
        # the raw sensor is sideways: the imported image is turned upright, the scene's down towards image
        # bottom (+y), as the upright camera of the stand-in sees it (a turn the wrong way puts it at the top)
        g_upright = src.R_scene_cam_upright[t].T @ np.array([0.0, 0.0, -1.0])
        assert g[1] > 0.5 and abs(g[0]) < 0.2
        assert np.allclose(g, g_upright, atol=1e-9)
        for k, o in enumerate(fr.objects):
            # the boxes stand on the table: canonical +Z (the instance's up vector) is against gravity
            assert so3.vector_angle_deg(o.R_cam_obj[:, 2], -g) < 1e-6
            vv, uu = np.nonzero(fr.instance == k + 1)
            uv = project(o.t_cam_obj_m[None], fr.K)[0]
            assert np.hypot(uv[0] - uu.mean(), uv[1] - vv.mean()) < 2.0  # box centre projects into its mask
            R_so, base, size = src.object_pose_scene(int(o.name.split("_")[1]))
            assert o.scale_m == pytest.approx(size.max())
            X_scene = fr.T_world_cam[:3, :3] @ o.t_cam_obj_m + fr.T_world_cam[:3, 3]
            assert np.allclose(X_scene, base + R_so @ np.array([0, size[1] / 2, 0]), atol=1e-9)


@pytest.mark.parametrize("break_, field", [("segmentation_size", "segmentation image"),
                                          ("pose_invalid", "Aria 3D pose")])
def test_adt_malformed_source_names_the_field(tmp_path, break_, field):
    pytest.importorskip("projectaria_tools")
    from adt_standin import AdtProviderStandIn

    from rotenv.io.adt import AdtImportConfig, import_adt

    with pytest.raises(FrameFolderError, match=field) as e:
        import_adt(AdtProviderStandIn(break_), tmp_path / "bad", AdtImportConfig(size_px=64, focal_px=36.0))
    assert "1000000000" in str(e.value)  # the timestamp
    assert not (tmp_path / "bad" / "frames.json").exists()


def test_adt_timestamp_without_a_valid_pose_is_skipped_not_fatal(tmp_path):
    pytest.importorskip("projectaria_tools")
    from adt_standin import AdtProviderStandIn

    from rotenv.io.adt import AdtImportConfig, import_adt

    src = AdtProviderStandIn("pose_invalid_first")
    _, n = import_adt(src, tmp_path / "adt", AdtImportConfig(size_px=64, focal_px=36.0, min_pixels=10))
    F = read_frame_folder(tmp_path / "adt")
    assert n == len(F) == 1 and F.load(0).frame_id == str(src.stamps[1])
    skipped = json.loads((tmp_path / "adt" / "frames.json").read_text())["source"]["skipped"]
    assert skipped["Aria 3D pose"]["count"] == 1 and str(src.stamps[0]) in skipped["Aria 3D pose"]["first"]


def _record_realsense(path: Path, frames: list[tuple[np.ndarray, np.ndarray]], fx: float = 50.0) -> None:
    """A recording written by librealsense's own recorder from a software device (no camera needed):
    a depth (z16, 1 mm) and a colour (rgb8) stream with the same intrinsics, identity extrinsics."""
    import time

    import pyrealsense2 as rs

    h, w = frames[0][0].shape
    dev = rs.software_device()
    s = dev.add_sensor("Stereo")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = w, h, fx, fx, (w - 1) / 2, (h - 1) / 2
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    profiles = []
    for uid, (kind, fmt, bpp) in enumerate(((rs.stream.depth, rs.format.z16, 2), (rs.stream.color, rs.format.rgb8, 3))):
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp, vs.fmt, vs.intrinsics = (
            kind, 0, uid, w, h, 30, bpp, fmt, intr)
        profiles.append(s.add_video_stream(vs))
    ext = rs.extrinsics()
    ext.rotation, ext.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    profiles[0].register_extrinsics_to(profiles[1], ext)
    s.add_read_only_option(rs.option.depth_units, 0.001)
    dev.create_matcher(rs.matchers.default)
    rec = rs.recorder(str(path), dev)
    s.open(profiles)
    s.start(rs.frame_queue())
    for i, (depth_mm, rgb) in enumerate(frames):
        for prof, img, bpp in ((profiles[0], depth_mm, 2), (profiles[1], rgb, 3)):
            f = rs.software_video_frame()
            f.pixels, f.bpp, f.stride, f.timestamp = np.ascontiguousarray(img), bpp, bpp * w, i * 33.3
            f.domain, f.frame_number, f.profile = rs.timestamp_domain.hardware_clock, i, prof.as_video_stream_profile()
            if bpp == 2:
                f.depth_units = 0.001
            s.on_video_frame(f)
        time.sleep(0.05)
    s.stop()
    s.close()
    del rec  # the recorder writes the file when it goes away


@pytest.mark.parametrize("align_to", ["color", "depth"])
def test_realsense_recording_imports_to_expected_frames(tmp_path, align_to):
    pytest.importorskip("pyrealsense2")
    from rotenv.io.frame_import import detect_kind, import_frames

    h, w = 48, 64
    rng = np.random.default_rng(0)
    frames, masks = [], tmp_path / "masks"
    masks.mkdir()
    import cv2

    for i in range(3):
        depth_mm = np.full((h, w), 600 + 10 * i, np.uint16)
        rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        frames.append((depth_mm, rgb))
        m = np.zeros((h, w), np.uint16)
        m[10:20, 10 + i:25 + i] = 1
        m[30:40, 40:50] = 2
        cv2.imwrite(str(masks / f"{i:06d}.png"), m)
    bag = tmp_path / "rec.db3"
    _record_realsense(bag, frames)
    assert detect_kind(bag) == "realsense"
    _, kind, n = import_frames(bag, tmp_path / "rs", masks=masks, options={"align_to": align_to})
    F = read_frame_folder(tmp_path / "rs")
    assert kind == "realsense" and n == len(F) == 3 and not F.has_object_poses and F.gravity_world is None
    for i in range(3):
        fr = F.load(i)
        assert fr.frame_id == f"{i:06d}"
        assert np.allclose(fr.K, [[50, 0, 31.5], [0, 50, 23.5], [0, 0, 1]])  # the colour stream profile's
        mask = cv2.imread(str(masks / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert (fr.instance == mask).all() and [o.name for o in fr.objects] == ["object_1", "object_2"]
        z = (600 + 10 * i) / 1000.0
        if align_to == "color":  # colour as recorded; depth resampled onto it (identical cameras)
            assert (fr.rgb == frames[i][1]).all()
            ok = fr.depth_m > 0
            assert ok.mean() > 0.8 and np.allclose(fr.depth_m[ok], z, atol=1e-6)
        else:  # depth as recorded; colour resampled onto it by librealsense (nearest pixel: measured 94 % of
            # the pixels exactly the recorded colour, the rest a neighbour's where the reprojection rounds over)
            assert np.allclose(fr.depth_m, z, atol=1e-6)
            assert (fr.rgb == frames[i][1]).all(axis=2).mean() > 0.85


def test_realsense_errors_name_file_and_field(tmp_path):
    pytest.importorskip("pyrealsense2")
    from rotenv.io.frame_import import import_frames

    bag = tmp_path / "rec.db3"
    _record_realsense(bag, [(np.full((48, 64), 600, np.uint16), np.zeros((48, 64, 3), np.uint8))])
    with pytest.raises(FrameFolderError, match="--masks"):
        import_frames(bag, tmp_path / "a")
    with pytest.raises(ValueError, match="align_to must be 'color' or 'depth', got 'ir'"):
        RealSenseImportConfig(align_to="ir")
    (tmp_path / "m").mkdir()
    import cv2

    cv2.imwrite(str(tmp_path / "m" / "000000.png"), np.zeros((10, 10), np.uint16))
    with pytest.raises(FrameFolderError, match=r"000000\.png: mask is 10x10 px, the aligned frame 64x48"):
        import_frames(bag, tmp_path / "b", masks=tmp_path / "m")
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a recording")
    with pytest.raises(FrameFolderError, match="junk.bag"):
        import_frames(junk, tmp_path / "c", masks=tmp_path / "m")


def test_malformed_frame_folder_names_file_and_field(sim_frames_small, tmp_path):
    d = tmp_path / "f"
    shutil.copytree(sim_frames_small, d)
    index = d / "frames.json"
    good = json.loads(index.read_text())

    def broken(edit) -> str:
        j = json.loads(json.dumps(good))
        edit(j)
        index.write_text(json.dumps(j))
        with pytest.raises(FrameFolderError) as e:
            F = read_frame_folder(d)
            F.load(1)
        return str(e.value)

    msg = broken(lambda j: j["frames"][1]["objects"][0].__setitem__("R_cam_obj", [[1, 0, 0], [0, 1, 0], [0, 0, 2]]))
    assert "frames.json frames[1].objects[0].R_cam_obj: not a rotation" in msg
    msg = broken(lambda j: j["frames"][1].pop("mask"))
    assert "frames[1]: missing field 'mask'" in msg
    msg = broken(lambda j: j["frames"][1]["intrinsics"].__setitem__("width", 100))
    assert "frames[1]" in msg and ".rgb: image is" in msg and "say 100x" in msg
    msg = broken(lambda j: j.__setitem__("version", 7))
    assert "frames.json.version" in msg
    msg = broken(lambda j: j["frames"][1].__setitem__("depth", "depth/missing.npy"))
    assert "frames[1]" in msg and ".depth: file" in msg and "missing.npy not found" in msg
    index.write_text(json.dumps(good))
    (d / good["frames"][1]["mask"]).unlink()
    shutil.copyfile(d / good["frames"][0]["rgb"], d / good["frames"][1]["mask"])
    with pytest.raises(FrameFolderError, match=r"frames\[1\].*\.mask"):
        read_frame_folder(d).load(1)


def test_adt_frames_through_the_env_with_imu_gravity(tmp_path):
    """ADT frames (stand-in) carry the trajectory's gravity: gravity="imu" uses it, turned with each view."""
    pytest.importorskip("projectaria_tools")
    from adt_standin import AdtProviderStandIn

    from rotenv.io.adt import AdtImportConfig, import_adt

    import_adt(AdtProviderStandIn(), tmp_path / "adt", AdtImportConfig(size_px=64, focal_px=36.0, min_pixels=10))
    env = make_frames_env(tmp_path / "adt", width=64, height=48, gravity="imu", min_visible_pixels=10)
    obs, info = env.reset(options={"frame": 1})
    assert info["frame_index"] == 1 and info["gravity_err_deg"] < 1e-9
    a = np.radians([10.0, -5.0, 5.0])
    obs, _, _, _, info = env.step(a)
    g = rot_from_action(a).T @ env.source.folder.true_gravity_cam(1)
    assert np.allclose(obs["gravity"], g, atol=1e-6) and info["gravity_err_deg"] < 1e-6
    assert info["valid"].any() and np.isfinite(info["tilt_err_deg"][info["valid"]]).all()
    F = read_frame_folder(tmp_path / "adt").load(0)
    write_frame_folder(tmp_path / "bare", [FrameData(F.rgb, F.depth_m, F.instance, F.K, F.objects)])
    with pytest.raises(ValueError, match="gravity='imu' needs each frame's gravity_cam"):
        make_frames_env(tmp_path / "bare", width=64, height=48, gravity="imu").reset()


def test_cli_write_sim_and_sweep_frames(tmp_path, capsys):
    from rotenv.cli.main import main

    d = tmp_path / "f"
    assert main(["frames", "write-sim", str(d), "--seeds", "4", "--width", "320", "--height", "240"]) == 0
    assert main(["sweep", "--frames", str(d), "--axes", "yaw", "--step-deg", "20", "--width", "320", "--height",
                 "240", "--gravity", "plane", "--quiet", "--out", str(tmp_path / "sw")]) == 0
    import pandas as pd

    df = pd.read_csv(tmp_path / "sw" / "records.csv")
    assert set(df["view"]) == {"roll=+0,pitch=+0,yaw=-20", "roll=+0,pitch=+0,yaw=+0", "roll=+0,pitch=+0,yaw=+20"}
    assert (df["gravity"] == "plane").all() and df["gravity_err_deg"].max() < PLANE_BOUND_DEG
    assert set(df["seed"]) == {0} and df["valid"].any()
    capsys.readouterr()
    assert main(["frames", "import", str(tmp_path / "nothing"), str(tmp_path / "x")]) == 2
    assert "source not found" in capsys.readouterr().err
    assert main(["frames", "import", str(d), str(tmp_path / "x"), "--kind", "xyz"]) == 2
    assert "unknown frame source kind 'xyz'" in capsys.readouterr().err
    assert main(["sweep", "--frames", str(tmp_path / "nothing"), "--quiet", "--out", str(tmp_path / "s2")]) == 2
    assert "frames.json" in capsys.readouterr().err
    assert main(["sweep", "--rotation-kwargs", '{"target_hfov_deg": 40}', "--quiet", "--out", str(tmp_path / "s3")]) == 2
    assert "rotation protocol 'camera' options: unknown keys ['target_hfov_deg']" in capsys.readouterr().err
    assert frames_sweep_config.__module__ == "rotenv.cli.frames"


def test_frame_env_passes_gymnasium_check_env(sim_frames_small, monkeypatch):
    """As for the Franka env (docs/env.md, "check_env and NaN"): gymnasium compares infos without equal_nan,
    and NaN is "not computed"; with that one comparison NaN-aware the whole checker passes."""
    import gymnasium.utils.env_checker as checker
    from test_env_contract import _nan_aware_equivalence

    monkeypatch.setattr(checker, "data_equivalence", _nan_aware_equivalence)
    env = make_frames_env(sim_frames_small, width=320, height=240, gar=False)
    checker.check_env(env, skip_render_check=True)
    o1, i1 = env.reset(seed=5)
    o2, i2 = env.reset(seed=5)
    assert i1["frame_index"] == i2["frame_index"] and (o1["rgb"] == o2["rgb"]).all()
    env.close()


def test_bop_image_arrays_give_the_same_frame(sim_frames_small, tmp_path):
    """The frames side of a BOP import: a rendered frame re-expressed as a BOP image (model frames offset from
    the canonical one, world -> camera pose, visible masks) comes back as the same frame."""
    import trimesh

    from rotenv.io.bop_frames import BopImageObject, frame_from_bop_image
    from rotenv.io.frame_import import import_frame_data

    F = read_frame_folder(sim_frames_small)
    fr = F.load(2)
    objs = []
    for k, o in enumerate(fr.objects):
        C = np.asarray(trimesh.load(o.mesh_path, force="mesh", process=False).vertices)
        offset = np.array([0.01, -0.02, 0.005]) * (k + 1)  # the model's origin is not the box centre
        V = o.scale_m * C + offset
        objs.append(BopImageObject(k + 1, fr.instance == k + 1, o.R_cam_obj, o.t_cam_obj_m - o.R_cam_obj @ offset, V))
    T_cw = np.linalg.inv(fr.T_world_cam)
    bop = frame_from_bop_image(fr.rgb, fr.depth_m, fr.K, objs, T_cw[:3, :3], T_cw[:3, 3], frame_id="000002")
    import_frame_data([bop], tmp_path / "bop", gravity_world=[0, 0, -1], depth_format="npy")
    back = read_frame_folder(tmp_path / "bop")
    b = back.load(0)
    assert (b.rgb == fr.rgb).all() and (b.instance == fr.instance).all() and (b.depth_m == fr.depth_m).all()
    assert np.allclose(b.K, fr.K) and np.allclose(back.true_gravity_cam(0), F.true_gravity_cam(2), atol=1e-12)
    for o, p in zip(b.objects, fr.objects):
        # the canonical frame: box centre of the model, largest extent (the sim meshes are canonical: extent 1)
        assert np.allclose(o.t_cam_obj_m, p.t_cam_obj_m, atol=1e-7) and np.allclose(o.R_cam_obj, p.R_cam_obj)
        assert o.scale_m == pytest.approx(p.scale_m, rel=1e-6)
    with pytest.raises(FrameFolderError, match="obj_id 1\\): mask_visib is 10x10 px"):
        frame_from_bop_image(fr.rgb, fr.depth_m, fr.K, [BopImageObject(1, np.zeros((10, 10), bool), np.eye(3),
                                                                       np.zeros(3))], frame_id="x")


def test_malformed_adt_folder_is_one_clear_error(tmp_path, capsys):
    """A folder that looks like an ADT sequence but whose metadata lacks a key: projectaria-tools' own reader
    says which, and the CLI prints it as one line naming the folder."""
    pytest.importorskip("projectaria_tools")
    from rotenv.cli.main import main
    from rotenv.io.frame_import import detect_kind

    seq = tmp_path / "seq"
    seq.mkdir()
    (seq / "metadata.json").write_text("{}")
    (seq / "aria_trajectory.csv").write_text("")
    assert detect_kind(seq) == "adt"
    assert main(["frames", "import", str(seq), str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{seq}: projectaria-tools cannot read this ADT sequence" in err and "'scene'" in err


def test_bop_scene_from_rotenv_export_imports_to_the_env_views(tmp_path):
    """``rotenv export``'s BOP scene (rotenv.agents.bop_export) read back through rotenv.io.bop and imported: each
    image is a frame with the env's own RGB, masks, depth (BOP's 0.1 mm), object poses and gravity."""
    pytest.importorskip("rotenv.io.bop")
    from helpers import make_env

    from rotenv.agents.sweep import SweepConfig
    from rotenv.agents.bop_export import export_bop
    from rotenv.io.frame_import import detect_kind, import_frames

    cfg = SweepConfig(axes=("roll",), step_deg=30, seeds=(0,), env_kwargs={"width": 320, "height": 240})
    export_bop(cfg, tmp_path / "views", progress=False)
    scene = tmp_path / "views" / "test" / "000000"
    assert detect_kind(scene) == "bop"
    _, kind, n = import_frames(scene, tmp_path / "fr")
    F = read_frame_folder(tmp_path / "fr")
    assert kind == "bop" and n == len(F) == 1 + len(cfg.views()) and np.allclose(F.gravity_world, [0, 0, -1])
    env = make_env()
    obs, _ = env.reset(seed=0)
    for i, view in enumerate([None] + cfg.views()):
        if view is not None:
            obs, *_ = env.step(np.radians(view.rpy_deg))
        fr = F.load(i)
        assert (fr.rgb == obs["rgb"]).all() and (fr.instance == obs["segmentation"]).all()
        assert np.allclose(fr.K, obs["intrinsics"], atol=1e-4)
        assert np.abs(fr.depth_m - obs["depth"]).max() <= 0.5e-4 + 1e-6  # BOP depth: 0.1 mm counts
        assert np.allclose(F.true_gravity_cam(i), obs["gravity"], atol=1e-6)
        for o, t in zip(fr.objects, env.last_truth):
            assert np.allclose(o.R_cam_obj, t.R_cam_obj, atol=1e-6)
            assert np.allclose(o.t_cam_obj_m, t.t_cam_obj, atol=1e-6)  # t in BOP's mm: 1e-6 m after rounding
            assert o.scale_m == pytest.approx(t.scale_m, rel=1e-6)
    env.close()


def test_frame_folder_refusals_and_a_failed_plane_estimate(sim_frames_small, tmp_path):
    """Frame ids that would share a file are refused; a view whose plane estimate fails keeps its layouts,
    skips GAR and says why in info and the records; a frames sweep's seeds must be frames of the folder."""
    from dataclasses import replace

    from rotenv.agents.sweep import SweepConfig, run_sweep
    from rotenv.errors import InvalidConfigError
    from rotenv.io.records import rows_from_info

    f = read_frame_folder(sim_frames_small).load(0)
    with pytest.raises(FrameFolderError, match="already took"):
        write_frame_folder(tmp_path / "dup", [replace(f, frame_id="a/b"), replace(f, frame_id="a_b")])
    # no background pixel left: the supporting plane cannot be estimated
    no_bg = replace(f, instance=np.where(f.instance > 0, f.instance, 1).astype(np.int32))
    write_frame_folder(tmp_path / "nobg", [no_bg])
    env = make_frames_env(tmp_path / "nobg", width=320, height=240, gravity="plane")
    try:
        _, info = env.reset()
        assert info["gravity_error"] and np.isnan(info["gravity_err_deg"]), info["gravity_error"]
        _, _, _, _, info = env.step(np.radians([5.0, 0.0, 0.0]))
        assert info["gravity_error"] and np.isnan(info["gar_icp_c_deg"]).all()
        rows = rows_from_info(info, {"scene": "s", "episode": 0, "axis": "roll", "view": "5"})
        assert rows and all(r["gravity_error"] == info["gravity_error"] for r in rows)
    finally:
        env.close()
    cfg = SweepConfig(frames=str(sim_frames_small), seeds=(0, 99), step_deg=10.0, axes=("roll",),
                      env_kwargs={"width": 320, "height": 240})
    with pytest.raises(InvalidConfigError, match=r"seed\(s\) \[99\] are not frames of"):
        run_sweep(cfg, tmp_path / "sweep", progress=False)
    assert not (tmp_path / "sweep").exists()
