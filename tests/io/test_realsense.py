"""rotenv.io.realsense: a RealSense recording written by pyrealsense2's own recorder (a software device, no
camera) imports to the expected frames, aligned to colour or to depth; bad recordings and masks name the
file and the field."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rotenv.io.frames import FrameFolderError, read_frame_folder
from rotenv.io.realsense import RealSenseImportConfig


def _record_realsense(path: Path, frames: list[tuple[np.ndarray, np.ndarray]], fx: float = 50.0,
                      depth_unit_m: float = 0.001, color_distortion=None) -> None:
    """A recording written by librealsense's own recorder from a software device (no camera needed):
    a depth (z16, ``depth_unit_m`` per count) and a colour (rgb8) stream with the same pinhole intrinsics,
    identity extrinsics; ``color_distortion``: ``(rs.distortion model, 5 coefficients)`` of the colour
    stream (none by default)."""
    import time

    import pyrealsense2 as rs

    h, w = frames[0][0].shape
    dev = rs.software_device()
    s = dev.add_sensor("Stereo")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = w, h, fx, fx, (w - 1) / 2, (h - 1) / 2
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    cintr = rs.intrinsics()
    cintr.width, cintr.height, cintr.fx, cintr.fy, cintr.ppx, cintr.ppy = w, h, fx, fx, (w - 1) / 2, (h - 1) / 2
    cintr.model, cintr.coeffs = color_distortion or (rs.distortion.none, [0.0] * 5)
    profiles = []
    for uid, (kind, fmt, bpp, ki) in enumerate(((rs.stream.depth, rs.format.z16, 2, intr),
                                                (rs.stream.color, rs.format.rgb8, 3, cintr))):
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp, vs.fmt, vs.intrinsics = (
            kind, 0, uid, w, h, 30, bpp, fmt, ki)
        profiles.append(s.add_video_stream(vs))
    ext = rs.extrinsics()
    ext.rotation, ext.translation = [1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 0, 0]
    profiles[0].register_extrinsics_to(profiles[1], ext)
    s.add_read_only_option(rs.option.depth_units, depth_unit_m)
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
                f.depth_units = depth_unit_m
            s.on_video_frame(f)
        time.sleep(0.05)
    s.stop()
    s.close()
    del rec  # the recorder writes the file when it goes away


@pytest.mark.slow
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
    _, _, n = import_frames(bag, tmp_path / "a")  # no mask folder: frames without objects, for `frames masks`
    fr = read_frame_folder(tmp_path / "a").load(0)
    assert n == 1 and fr.objects == () and not fr.instance.any()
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


@pytest.mark.slow
def test_a_d405_unit_recording_imports_in_metres(tmp_path, capsys):
    """A recording in 0.1 mm counts (a D405's unit) reads in metres: 5003 counts are 0.5003 m, not the 5.003 m a
    1 mm assumption would give (and still plausible, so only the unit catches it), nor 0.500 m rounded to the
    folder's 1 mm; through the CLI with --align-to."""
    pytest.importorskip("pyrealsense2")
    import cv2

    from helpers import run_main

    h, w = 48, 64
    bag = tmp_path / "d405.db3"
    _record_realsense(bag, [(np.full((h, w), 5003, np.uint16), np.zeros((h, w, 3), np.uint8))], depth_unit_m=0.0001)
    (tmp_path / "m").mkdir()
    cv2.imwrite(str(tmp_path / "m" / "000000.png"), np.zeros((h, w), np.uint16))
    code, out, _ = run_main(["frames", "import", str(bag), str(tmp_path / "f"), "--masks", str(tmp_path / "m"),
                             "--align-to", "depth"], capsys)
    assert code == 0, out
    # what the import assumed, and what is left to do: the all-background masks hold no object
    assert "no lens distortion" in out and f"no masks yet: rotenv frames masks {tmp_path / 'f'}" in out, out
    fr = read_frame_folder(tmp_path / "f").load(0)
    assert np.allclose(fr.depth_m, 0.5003, atol=1e-6)
    import json

    assert json.loads((tmp_path / "f/frames.json").read_text())["source"]["align_to"] == "depth"


@pytest.mark.slow
def test_a_distorted_colour_stream_is_rectified_onto_its_pinhole_camera(tmp_path):
    """A colour stream with librealsense's modified Brown-Conrady distortion (a D455's model, here a strong
    barrel so that the corners move by 10-20 px): dots drawn at
    the recorded (distorted) projections of known points, the depth of a raised square and its mask. Imported
    aligned to colour (rotenv's rectifier), every dot, the square's depth and its mask sit at the pinhole
    projections; aligned to depth (librealsense's own align resamples the colour onto the undistorted depth
    camera), the dots sit at the same places: two independent ways to undo the distortion agree."""
    rs = pytest.importorskip("pyrealsense2")
    import cv2

    from rotenv.io.frame_import import import_frames

    h, w, f = 240, 320, 200.0
    cx, cy = (w - 1) / 2, (h - 1) / 2
    coeffs = [-0.25, 0.08, 0.002, -0.001, 0.0]
    cintr = rs.intrinsics()
    cintr.width, cintr.height, cintr.fx, cintr.fy, cintr.ppx, cintr.ppy = w, h, f, f, cx, cy
    cintr.model, cintr.coeffs = rs.distortion.modified_brown_conrady, coeffs
    z_plane, z_box = 0.6, 0.5
    pts = [np.array([x, y, 1.0]) * z_plane for x in (-0.65, -0.15, 0.25, 0.65) for y in (-0.5, 0.0, 0.45)]
    pinhole = np.array([[f * p[0] / p[2] + cx, f * p[1] / p[2] + cy] for p in pts])
    recorded = np.array([rs.rs2_project_point_to_pixel(cintr, p.tolist()) for p in pts])
    assert np.abs(recorded - pinhole).max() > 10.0  # the distortion moves the dots by pixels
    vv, uu = np.mgrid[0:h, 0:w]
    rgb = np.zeros((h, w, 3), np.uint8)
    blobs = sum(np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2 * 1.2 ** 2)) for u, v in recorded)
    rgb[..., 1] = np.clip(255 * blobs, 0, 255).astype(np.uint8)
    depth = np.full((h, w), int(z_plane * 1000), np.uint16)  # the depth camera is pinhole
    box = (slice(10, 60), slice(230, 300))  # rows, columns of a square 10 cm nearer, near a corner
    depth[box] = int(z_box * 1000)
    box_px = np.zeros((h, w), bool)
    box_px[box] = True
    # its mask in the recorded colour pixels: where the distorted colour camera sees the square
    mask = np.zeros((h, w), np.uint16)
    for v, u in zip(*np.nonzero(box_px)):  # barrel distortion shrinks: every recorded pixel gets a ray
        ud, vd = rs.rs2_project_point_to_pixel(cintr, [(u - cx) / f, (v - cy) / f, 1.0])
        mask[round(vd), round(ud)] = 1
    (tmp_path / "m").mkdir()
    cv2.imwrite(str(tmp_path / "m" / "000000.png"), mask)
    bag = tmp_path / "d455.db3"
    _record_realsense(bag, [(depth, rgb)], fx=f, color_distortion=(rs.distortion.modified_brown_conrady, coeffs))

    def dot_centres(img):
        g = img[..., 1].astype(float)
        out = []
        for u0, v0 in pinhole:
            r = 5
            sl = (slice(int(v0) - r, int(v0) + r + 1), slice(int(u0) - r, int(u0) + r + 1))
            wgt = g[sl]
            out.append([(wgt * uu[sl]).sum() / wgt.sum(), (wgt * vv[sl]).sum() / wgt.sum()])
        return np.array(out)

    errs = {}
    for align_to in ("color", "depth"):
        _, _, n = import_frames(bag, tmp_path / align_to, masks=tmp_path / "m", options={"align_to": align_to})
        F = read_frame_folder(tmp_path / align_to)
        fr = F.load(0)
        assert np.allclose(fr.K, [[f, 0, cx], [0, f, cy], [0, 0, 1]])
        errs[align_to] = np.abs(dot_centres(fr.rgb) - pinhole).max()
        if align_to == "color":
            src = F.source
            assert src["undistorted"] and src["distortion_model"] == "modified_brown_conrady"
            assert np.allclose(src["distortion"], coeffs)
            # the rectified aligned depth and the mask: the square where the pinhole depth camera has it, to
            # the pixel (librealsense's align fills each depth pixel's rounded footprint: edges move by <= 1 px)
            one = np.ones((3, 3), np.uint8)
            inner, outer = (cv2.erode(box_px.astype(np.uint8), one) > 0), (cv2.dilate(box_px.astype(np.uint8), one) > 0)
            for got in (np.abs(fr.depth_m - z_box) < 1e-3, fr.instance == 1):
                assert (got[inner]).all() and not (got & ~outer).any(), ((~got & inner).sum(), (got & ~outer).sum())
    # measured max over the 12 dots: 0.043 px (rotenv's rectifier, linear resampling) and 0.60 px (librealsense's
    # align, which takes each colour at the nearest pixel); the recorded dots lie up to 17.6 px from these places
    assert errs["color"] < 0.15 and errs["depth"] < 1.0, errs
