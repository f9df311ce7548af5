"""rotenv.io.adt: an ADT provider stand-in (``tests/adt_standin.py``) imports to the expected frame folder
contents; malformed sources name the field, a timestamp without a valid pose is skipped, a malformed ADT
folder is one clear error, and ADT frames run through the env with the IMU's gravity."""
from __future__ import annotations

import json

import numpy as np
import pytest

from rotenv import so3
from rotenv.camera import backproject, project, rot_from_action
from rotenv.envs.frames import make_frames_env
from rotenv.io.frames import FrameData, FrameFolderError, read_frame_folder, write_frame_folder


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
        table = (fr.instance == 0) & (fr.depth_m > 0)
        assert so3.vector_angle_deg(plane_gravity(pts[table]), g) < 0.2
        # ADT depth is uint16 mm: in metres, the table pixels lie on the table (z = 0 in the scene); read in
        # another unit, the table floats or sinks by (k - 1) x the camera's 0.6 m height (0.48 m for 0.2 mm,
        # 0.54 m for 0.1 mm). Measured median 2.2 mm (max 51 mm at silhouettes: the stand-in's coarse raw image
        # resampled by nearest neighbour) over both frames.
        z_scene = pts[table] @ fr.T_world_cam[:3, :3].T[:, 2] + fr.T_world_cam[2, 3]
        assert np.median(np.abs(z_scene)) < 0.006, np.median(np.abs(z_scene))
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
