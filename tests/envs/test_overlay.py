"""rotenv.envs.overlay: the layouts drawn on the rendered frame, and Gymnasium's RecordVideo on the env.

``draw_layouts`` is checked against the pinhole projection of the layouts' boxes computed here. The video is
decoded independently (OpenCV's FFmpeg reader) and compared with the env's own `render()` frames from a
second, identically seeded env; H.264 is lossy, so the comparison allows codec error but would fail on a
blank, black, misordered or wrongly sized video. The `render()` frames themselves are checked against the
layouts: the drawn box edges must lie where the boxes placed by the info's layouts project (docs/env.md,
Rendering), in the documented colours."""
from __future__ import annotations

import itertools

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import RecordVideo
from scipy.spatial.transform import Rotation

import rotenv
from helpers import SMALL, axis_action, box_result, view_result
from rotenv.envs import overlay
from rotenv.pipeline import pipeline


def _rot(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(deg) * a / np.linalg.norm(a)).as_matrix()


R0 = _rot((0.3, -1.0, 0.4), 35.0)


def test_draw_layouts_draws_the_boxes_where_the_layouts_project():
    """The red outline's corners are the projected corners of the current layout (computed here with the
    pinhole model), the green one's those of the reference layout carried by (R_a, t_a); pixels far from both
    boxes and the input image are untouched; an invalid object is drawn grey, a failed one not at all."""
    K = np.array([[200.0, 0.0, 159.5], [0.0, 200.0, 119.5], [0.0, 0.0, 1.0]])
    rgb = np.full((240, 320, 3), 10, np.uint8)
    before = rgb.copy()
    R_a = _rot((0.0, 1.0, 0.0), 4.0)
    ref = view_result([box_result(np.eye(3), (0.0, 0.0, 1.0), 0.2)])
    cur = view_result([box_result(R0, (0.25, 0.1, 1.5), 0.25)])  # apart from the reference box: no outline overlaps
    img = overlay.draw_layouts(rgb, K, ref, cur, R_a, np.zeros(3), np.array([True]))
    assert np.array_equal(rgb, before)

    def corners(R, t, s):
        c = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.3, 0.3) for z in (-0.15, 0.15)])  # BOX bounds
        X = s * c @ R.T + t
        return np.stack([K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2], K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]], axis=1)

    def near(im, uv, colour) -> bool:
        """A pixel of ``colour`` (anti-aliased: within 60 per channel) in the 3x3 window around ``uv``."""
        u, v = np.round(uv).astype(int)
        win = im[max(v - 1, 0): v + 2, max(u - 1, 0): u + 2].reshape(-1, 3).astype(int)
        return bool((np.abs(win - np.array(colour)).max(axis=1) <= 60).any())

    red = corners(R0, np.array([0.25, 0.1, 1.5]), 0.25)
    green = corners(R_a, R_a @ np.array([0.0, 0.0, 1.0]), 0.2)
    assert all(near(img, p, overlay.RED) for p in red)
    assert all(near(img, p, overlay.GREEN) for p in green)
    # the reference box left where it was in the reference view (R_a not applied) is not what is drawn
    assert not all(near(img, p, overlay.GREEN) for p in corners(np.eye(3), np.array([0.0, 0.0, 1.0]), 0.2))
    allc = np.vstack([red, green])
    lo, hi = np.floor(allc.min(axis=0)).astype(int) - 3, np.ceil(allc.max(axis=0)).astype(int) + 3
    outside = np.ones(img.shape[:2], bool)
    outside[max(lo[1], 0): hi[1], max(lo[0], 0): hi[0]] = False
    assert np.array_equal(img[outside], before[outside])

    grey = overlay.draw_layouts(rgb, K, None, cur, np.eye(3), np.zeros(3), np.array([False]))
    assert all(near(grey, p, (150, 150, 150)) and not near(grey, p, overlay.RED) for p in red)
    failed = overlay.draw_layouts(rgb, K, ref, view_result([pipeline.ObjectResult(None, error="x")]), np.eye(3),
                                  np.zeros(3), np.array([True]))
    assert np.array_equal(failed, before)


ROLLS_DEG = (10.0, 20.0, 30.0)


def _frames_from_plain_env() -> list[np.ndarray]:
    env = gym.make(rotenv.ENV_ID, **SMALL, num_objects=4, render_mode="rgb_array")
    env.reset(seed=5)
    frames = [env.render()]
    for angle in ROLLS_DEG:
        env.step(axis_action("roll", angle))
        frames.append(env.render())
    env.close()
    return frames


def _decode(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    return frames


@pytest.mark.slow
def test_record_video_writes_the_overlay_frames(tmp_path):
    pytest.importorskip("moviepy", reason="RecordVideo needs moviepy: pip install 'rotenv[video]'")
    env = gym.make(rotenv.ENV_ID, **SMALL, num_objects=4, render_mode="rgb_array")
    env = RecordVideo(env, video_folder=str(tmp_path / "videos"), name_prefix="roll_sweep",
                      episode_trigger=lambda episode: True, disable_logger=True)
    env.reset(seed=5)
    for angle in ROLLS_DEG:
        env.step(axis_action("roll", angle))
    env.close()  # flushes the episode's video

    videos = sorted((tmp_path / "videos").glob("roll_sweep*.mp4"))
    assert len(videos) == 1, list((tmp_path / "videos").iterdir())
    decoded = _decode(videos[0])
    expected = _frames_from_plain_env()
    assert len(decoded) == len(expected) == 1 + len(ROLLS_DEG)
    for got, want in zip(decoded, expected):
        assert got.shape == want.shape == (SMALL["height"], SMALL["width"], 3)
    # Each decoded frame is the render() frame of its own step: within codec error of it, and nearer to it
    # than to any other step's frame (the roll moves the view by ~13 grey levels per 10 deg).
    err = np.array([[np.abs(g.astype(np.float64) - w.astype(np.float64)).mean() for w in expected]
                    for g in decoded])
    assert np.all(np.diag(err) < 8.0), f"mean abs error to render() per frame: {np.diag(err).round(2)}"
    assert np.array_equal(err.argmin(axis=1), np.arange(len(expected))), err.round(2)


GREEN, RED = np.array((40, 220, 60)), np.array((235, 50, 40))  # docs/env.md: reference carried, current
#: the 12 edges of a box: corner pairs that differ in one coordinate (corner k has hi on axis a iff bit a)
BOX_EDGES = [(a, b) for a, b in itertools.combinations(range(8), 2) if bin(a ^ b).count("1") == 1]
#: colour distance (RGB) of a pixel on a drawn 1-px anti-aliased line: measured median ~10, max 83 (of 720);
#: 3 px beside the line: median 128-160
COLOUR_TOL = 60.0
SAMPLE_TAUS = (0.2, 0.35, 0.5, 0.65, 0.8)


def _placed_box_corners(bounds, R, t, s) -> np.ndarray:
    lo, hi = bounds
    c = np.array([[(hi if k & 1 << a else lo)[a] for a in range(3)] for k in range(8)])
    return s * c @ np.asarray(R).T + t


def _pinhole(X: np.ndarray, K: np.ndarray) -> np.ndarray:
    return np.stack([K[0, 0] * X[:, 0] / X[:, 2] + K[0, 2], K[1, 1] * X[:, 1] / X[:, 2] + K[1, 2]], axis=1)


def _dist_to_segments(x: np.ndarray, segs: list) -> float:
    if not segs:
        return np.inf
    P, Q = np.array([a for a, _ in segs]), np.array([b for _, b in segs])
    d = Q - P
    t = np.clip(((x - P) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(P + t[:, None] * d - x, axis=1).min())


def _edge_hits(img, boxes_uv, colour, offset_px: float = 0.0, avoid=()) -> np.ndarray:
    """Per sample point along every projected edge (at SAMPLE_TAUS, moved ``offset_px`` along the edge's
    normal), whether a pixel of its 3x3 neighbourhood has ``colour`` (within COLOUR_TOL). Points within 3 px
    of a segment in ``avoid`` (lines drawn over this colour) are skipped."""
    h, w = img.shape[:2]
    hits = []
    for uv in boxes_uv:
        for a, b in BOX_EDGES:
            p, q = uv[a], uv[b]
            length = np.linalg.norm(q - p)
            if length < 8:
                continue
            normal = np.array([p[1] - q[1], q[0] - p[0]]) / length
            for tau in SAMPLE_TAUS:
                x = (1 - tau) * p + tau * q + offset_px * normal
                u, v = int(round(x[0])), int(round(x[1]))
                if not (1 <= u < w - 1 and 1 <= v < h - 1) or _dist_to_segments(x, avoid) < 3.0:
                    continue
                patch = img[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).astype(np.float64)
                hits.append(np.linalg.norm(patch - colour, axis=1).min() < COLOUR_TOL)
    return np.array(hits, dtype=bool)


def _boxes_uv(info, truth, K, idx, R_a=None) -> list:
    """Projected corners (8, 2) of each object's canonical-mesh bounding box placed by the info's layout
    (``R_a``: carried from that view into the current one by the camera motion, x_cur = R_a x)."""
    out = []
    for i in idx:
        X = _placed_box_corners(truth[i].canonical_mesh.bounds, info["layout_R"][i], info["layout_t"][i],
                                info["layout_s"][i])
        out.append(_pinhole(X if R_a is None else X @ R_a.T, K))
    return out


def _assert_drawn(img, boxes_uv, colour, avoid=(), min_points=40) -> None:
    on = _edge_hits(img, boxes_uv, colour, 0.0, avoid)
    assert len(on) >= min_points and on.mean() >= 0.97, (len(on), on.mean())
    for off in (3.0, -3.0):  # the same points 3 px beside the projected edges: mostly not that colour
        beside = _edge_hits(img, boxes_uv, colour, off, avoid)
        assert beside.mean() <= 0.4, (off, beside.mean())


def test_overlay_boxes_lie_on_the_projected_layouts():
    """``prior_bias`` (its rotated-view layout turns away from the reference one by alpha * theta, so red and
    green separate): after reset the red boxes are the reference layouts; after each roll the red boxes are
    the current layouts and the green ones the reference layouts carried by the camera motion (from the
    simulator's truth), projected with the intrinsics. Green is checked away from the red lines drawn over
    it."""
    env = gym.make(rotenv.ENV_ID, **SMALL, num_objects=4, reconstructor="prior_bias", gar=False,
                   render_mode="rgb_array").unwrapped
    try:
        _, info0 = env.reset(seed=5)
        K = env.intrinsics.K
        truth0 = env.last_truth
        idx0 = np.flatnonzero(info0["valid"])
        assert len(idx0) >= 3
        _assert_drawn(env.render(), _boxes_uv(info0, truth0, K, idx0), RED)
        for angle in (20.0, 30.0):
            _, _, _, _, info = env.step(axis_action("roll", angle))
            img = env.render()
            R_a = env.last_truth[0].R_cam_obj @ truth0[0].R_cam_obj.T
            idx = np.flatnonzero(info["valid"])
            red = _boxes_uv(info, env.last_truth, K, idx)
            _assert_drawn(img, red, RED)
            red_segments = [(uv[a], uv[b]) for uv in red for a, b in BOX_EDGES]
            _assert_drawn(img, _boxes_uv(info0, truth0, K, idx, R_a), GREEN, avoid=red_segments)
    finally:
        env.close()
