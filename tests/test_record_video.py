"""Gymnasium's RecordVideo on the env (issue 2, item 5): the overlay frames become a real MP4 on disk.

The video is decoded independently (OpenCV's FFmpeg reader) and compared with the env's own `render()`
frames from a second, identically seeded env; H.264 is lossy, so the comparison allows codec error but would
fail on a blank, black, misordered or wrongly sized video.
"""
import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import RecordVideo

import rotenv

from helpers import SMALL, axis_action

pytest.importorskip("moviepy", reason="RecordVideo needs moviepy: pip install 'rotenv[video]'")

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


def test_record_video_writes_the_overlay_frames(tmp_path):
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
