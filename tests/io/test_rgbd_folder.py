"""The plain RGB-D folder importer (rotenv.io.rgbd_folder, `rotenv frames import --kind folder`) on the real
frames of tests/data/real_rgbd, its intrinsics-file conventions, lens distortion, and the depth unit: per
source, per frame (two sensors in one folder), never silently 1 mm."""
from __future__ import annotations

import json
import shutil

import cv2
import numpy as np
import pytest

from helpers import REAL_RGBD, import_real_rgbd, one_error_line, run_main
from rotenv.io.frame_images import FrameFolderError
from rotenv.io.frame_import import detect_kind, import_frames
from rotenv.io.frames import FrameData, read_frame_folder, write_frame_folder
from rotenv.io.rgbd_folder import read_camera_file

K_GN = np.array([[631.54864502 / 2, 0, 638.43517329 / 2], [0, 631.20751953 / 2, 366.49904066 / 2], [0, 0, 1]])
K_TUM = np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]])


@pytest.mark.parametrize("name, unit, K", [("graspnet_kinect", 0.001, K_GN), ("tum_desk", 0.0002, K_TUM)])
def test_a_real_folder_imports_with_its_unit_and_camera(tmp_path, name, unit, K):
    """Depth in metres is the source's counts times its unit (TUM: 1/5000 m; dropping the unit anywhere, in the
    importer or in the reader, makes it 5x off), colour and K are the source's."""
    assert detect_kind(REAL_RGBD / name) == "folder"
    import_real_rgbd(name, tmp_path / name)
    folder = read_frame_folder(tmp_path / name)
    fr = folder.load(0)
    raw = cv2.imread(str(next((REAL_RGBD / name / "depth").glob("*.png"))), cv2.IMREAD_UNCHANGED)
    assert folder.depth_unit(0) == unit
    np.testing.assert_allclose(fr.depth_m, raw * unit, rtol=1e-6, atol=0)
    np.testing.assert_allclose(fr.K, K, atol=1e-6)
    colour = next(p for d in ("rgb", "color") if (REAL_RGBD / name / d).is_dir() for p in (REAL_RGBD / name / d).glob("*"))
    assert (fr.rgb == cv2.imread(str(colour))[..., ::-1]).all()
    assert fr.objects == () and not fr.instance.any()  # masks come from `rotenv frames masks`


def test_a_wrong_unit_is_an_error_naming_the_right_one(tmp_path):
    """TUM without its unit: 1 mm would put the desk at 12 m; the error names 1/5000 m (and says 1 mm was assumed)."""
    with pytest.raises(FrameFolderError, match=r"assumed.*median depth 12\.1 m.*0\.0002 \(median 2\.41 m\)"):
        import_frames(REAL_RGBD / "tum_desk", tmp_path / "out")


def test_two_sensors_share_a_folder(tmp_path):
    """Frames with their own depth units (1 mm and 1/5000 m) in one folder read back in metres each."""
    rng = np.random.default_rng(0)
    z = rng.uniform(0.3, 2.5, (24, 32)).astype(np.float32)
    frames = [FrameData(rgb=np.zeros((24, 32, 3), np.uint8), depth_m=z, instance=np.zeros((24, 32), np.int32), K=K_TUM,
                        frame_id=f, depth_unit_m=u) for f, u in (("kinect", 0.001), ("tum", 0.0002))]
    write_frame_folder(tmp_path / "f", frames)
    folder = read_frame_folder(tmp_path / "f")
    for i, u in enumerate((0.001, 0.0002)):
        assert folder.depth_unit(i) == u
        assert np.abs(folder.load(i).depth_m - z).max() <= u / 2 + 1e-6


def _write(path, text):
    path.write_text(text)
    return path


def test_intrinsics_file_conventions(tmp_path):
    """One camera, five ways of writing it: our JSON, a JSON K, Open3D's column-major JSON, a 3x3 K text and
    TUM's one-line table (with distortion); the depth unit from depth_unit_m or depth_scale (counts per m)."""
    fx, fy, cx, cy = 525.0, 520.0, 319.5, 239.5
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    files = {
        "a.json": json.dumps({"fx": fx, "fy": fy, "cx": cx, "cy": cy, "depth_unit_m": 0.0002}),
        "b.json": json.dumps({"K": K.tolist(), "depth_scale": 5000}),
        "c.json": json.dumps({"width": 640, "height": 480, "intrinsic_matrix": K.T.ravel().tolist()}),
        "K.txt": "\n".join(" ".join(str(v) for v in row) for row in K),
        "camera.txt": f"# fx fy cx cy d0 d1 d2 d3 d4\n{fx} {fy} {cx} {cy} 0.26 -0.95 -0.005 0.003 1.16\n",
    }
    cams = {n: read_camera_file(_write(tmp_path / n, t)) for n, t in files.items()}
    for n, cam in cams.items():
        np.testing.assert_allclose(cam.K, K, err_msg=n)
    assert cams["a.json"].depth_unit_m == 0.0002 and cams["b.json"].depth_unit_m == pytest.approx(0.0002)
    assert cams["c.json"].size == (640, 480) and cams["K.txt"].distortion is None
    np.testing.assert_allclose(cams["camera.txt"].distortion, [0.26, -0.95, -0.005, 0.003, 1.16])
    with pytest.raises(FrameFolderError, match="nine numbers"):
        read_camera_file(_write(tmp_path / "bad.txt", "1 2 3\n4 5 6\n"))


def test_lens_distortion_is_undone(tmp_path):
    """A real frame distorted with known coefficients (OpenCV's model), imported with them, comes back: depth
    exactly where both have it, colour within a few grey levels (linear resampling twice), away from the border."""
    src = tmp_path / "src"
    shutil.copytree(REAL_RGBD / "graspnet_kinect", src)
    rgb = cv2.imread(str(src / "color/0000.png"))
    z = cv2.imread(str(src / "depth/0000.png"), cv2.IMREAD_UNCHANGED)
    dist = np.array([0.08, -0.05, 0.001, -0.001, 0.0])
    h, w = z.shape
    # the distorted image at pixel p shows the undistorted image at undistort(p)
    grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)), -1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(grid, K_GN, dist, P=K_GN).reshape(h, w, 2).astype(np.float32)
    cv2.imwrite(str(src / "color/0000.png"), cv2.remap(rgb, und[..., 0], und[..., 1], cv2.INTER_LINEAR))
    cv2.imwrite(str(src / "depth/0000.png"), cv2.remap(z, und[..., 0], und[..., 1], cv2.INTER_NEAREST))
    d = json.loads((src / "intrinsics.json").read_text())
    (src / "intrinsics.json").write_text(json.dumps({**d, "distortion": dist.tolist()}))
    import_frames(src, tmp_path / "out")
    fr = read_frame_folder(tmp_path / "out").load(0)
    assert json.loads((tmp_path / "out/frames.json").read_text())["source"]["undistorted"]
    inner = (slice(30, h - 30), slice(40, w - 40))
    back, orig = fr.depth_m[inner], z[inner] * 0.001
    both = (back > 0) & (orig > 0)
    assert both.sum() > 0.95 * (orig > 0).sum()
    # nearest-neighbour twice: a pixel may land one pixel off, which matters only at depth edges
    assert np.median(np.abs(back[both] - orig[both])) < 1e-6 and np.mean(np.abs(back[both] - orig[both]) < 1e-6) > 0.9
    diff = np.abs(fr.rgb[inner].astype(float) - rgb[..., ::-1][inner].astype(float))
    assert np.median(diff) < 4.0, np.median(diff)


def test_the_cli_imports_and_masks_a_folder(tmp_path, capsys):
    code, out, _ = run_main(["frames", "import", str(REAL_RGBD / "tum_desk"), str(tmp_path / "f"), "--depth-unit-m",
                             "0.0002"], capsys)
    assert code == 0 and "folder source" in out and "0.0002 m per count (given)" in out
    code, out, _ = run_main(["frames", "masks", str(tmp_path / "f")], capsys)
    assert code == 0 and "mask(s)" in out
    objs = json.loads((tmp_path / "f/frames.json").read_text())["frames"][0]["objects"]
    assert len(objs) >= 5 and (tmp_path / "f/mask_review/0000.png").is_file()
    code, _, err = run_main(["frames", "import", str(REAL_RGBD / "tum_desk"), str(tmp_path / "g"), "--align-to",
                             "depth", "--depth-unit-m", "0.0002"], capsys)
    assert code != 0 and "align_to" in one_error_line(err, "frames")


@pytest.mark.slow
def test_a_raw_folder_sweeps_without_hand_work(real_frame_folders, tmp_path, capsys):
    """import -> masks -> `rotenv sweep --frames DIR --gravity plane` (docs/frames.md, step by step): finite
    records for every object, the plane's numbers and the fallback notes as columns."""
    import pandas as pd

    code, out, err = run_main(["sweep", "--frames", str(real_frame_folders["graspnet_kinect"]), "--gravity", "plane",
                               "--gravity-kwargs", '{"seed": 3}', "--depth", "gt", "--rotation-kwargs", '{"target_hfov_deg": 40}', "--width", "320",
                               "--height", "240", "--axes", "yaw", "--step-deg", "20", "--out", str(tmp_path / "s")],
                              capsys)
    assert code == 0, err
    df = pd.read_csv(tmp_path / "s" / "records.csv")
    rot = df[df["angle_deg"] != 0] if "angle_deg" in df else df
    valid = rot[rot["valid"]]
    assert len(valid) and np.isfinite(valid["icp_c_deg"]).all() and np.isfinite(valid["gar_icp_c_deg"]).all()
    assert {"gravity_note", "gravity_plane_inliers", "gravity_plane_offset_m"} <= set(df.columns)
    assert (df["gravity"] == "plane").all() and df["gravity_error"].isna().all()
    assert (df["gravity_kwargs"].map(json.loads) == {"seed": 3}).all()  # the plane's settings from the CLI travel along
    masks = {json.dumps(json.loads(m), sort_keys=True) for m in df["masks"]}  # how the masks were made travels along
    assert len(masks) == 1 and json.loads(masks.pop())["settings"]["band_max_m"] == 0.35
