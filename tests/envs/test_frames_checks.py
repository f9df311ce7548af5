"""Frame folders are checked before the first view (issue 21, item 7): a damaged file of any frame, a target
crop wider than a frame allows (naming the widest it allows) and a depth unit that makes the depth implausible
for a tabletop (naming the unit) stop a sweep before it writes anything; palette-indexed PNG masks read as their
indices; a frame without objects does not stop a sweep; records say which frame a row is (``frame_id``)."""
from __future__ import annotations

import dataclasses
import json
import re
import shutil

import numpy as np
import pandas as pd
import pytest

from rotenv.errors import InvalidConfigError
from rotenv.io.frames import FrameFolderError, read_frame_folder, write_frame_folder

TINY = {"width": 160, "height": 120}


def _cfg(folder, **kw):
    from rotenv.agents.sweep import SweepConfig

    return SweepConfig(axes=("roll",), step_deg=30.0, frames=str(folder), env_kwargs={**TINY, **kw.pop("env", {})}, **kw)


@pytest.fixture
def two_frames(sim_frames_small, tmp_path):
    """Frames 0 and 1 of the simulated folder, in a copy a test may damage."""
    F = read_frame_folder(sim_frames_small)
    return write_frame_folder(tmp_path / "two", [F.load(0), F.load(1)], gravity_world=(0, 0, -1)).parent


@pytest.mark.slow
def test_a_damaged_frame_stops_the_sweep_before_the_first_view(two_frames, tmp_path):
    from rotenv.agents.sweep import run_sweep

    idx = json.loads((two_frames / "frames.json").read_text())
    (two_frames / idx["frames"][1]["rgb"]).write_bytes(b"not a png")
    out = tmp_path / "out"
    with pytest.raises(FrameFolderError, match=r"frames\[1\].*rgb.*not a readable image"):
        run_sweep(_cfg(two_frames), out, progress=False)
    assert not out.exists()  # frame 0 did not run first


@pytest.mark.slow
def test_a_crop_wider_than_the_frames_allow_names_the_widest_they_allow(two_frames, tmp_path):
    from rotenv.agents.sweep import run_sweep

    out = tmp_path / "out"
    with pytest.raises(InvalidConfigError, match=r"does not fit 2 frame\(s\).*widest crop every frame allows is "
                                                 r"target_hfov_deg < [0-9.]+") as e:
        run_sweep(_cfg(two_frames, env={"rotation_kwargs": {"target_hfov_deg": 120.0}}), out, progress=False)
    assert not out.exists()
    suggested = float(re.search(r"'target_hfov_deg': ([0-9.]+)", str(e.value)).group(1))
    run_sweep(_cfg(two_frames, seeds=(0,), env={"rotation_kwargs": {"target_hfov_deg": suggested}}), out,
              progress=False)  # the crop it names fits


def test_a_wrong_depth_unit_is_named(sim_frames_small, tmp_path):
    F = read_frame_folder(sim_frames_small)
    fr = F.load(0)
    # written in 0.1 mm counts, declared as 1 mm: every depth 10x too far
    idx = write_frame_folder(tmp_path / "unit", [fr], depth_unit_m=0.0001)
    assert read_frame_folder(idx.parent).load(0) is not None  # declared right: fine
    d = json.loads(idx.read_text())
    d["depth_unit_m"] = 0.001
    idx.write_text(json.dumps(d))
    with pytest.raises(FrameFolderError, match=r"median depth [0-9.]+ m is implausible for a tabletop.*"
                                               r"depth_unit_m is 0.001 m per count.*depth_unit_m = 0.0001"):
        read_frame_folder(idx.parent).load(0)


def test_palette_masks_are_read_as_their_indices(sim_frames_small, tmp_path):
    from PIL import Image

    src = read_frame_folder(sim_frames_small)
    ref = src.load(0)
    folder = tmp_path / "pal"
    shutil.copytree(sim_frames_small, folder)
    entry = json.loads((folder / "frames.json").read_text())["frames"][0]
    h, w = ref.instance.shape
    im = Image.frombytes("P", (w, h), ref.instance.astype(np.uint8).tobytes())
    im.putpalette([c for k in range(256) for c in ((37 * k) % 256, (91 * k) % 256, (53 * k) % 256)])
    im.save(folder / entry["mask"])
    assert Image.open(folder / entry["mask"]).mode == "P"
    got = read_frame_folder(folder).load(0)
    np.testing.assert_array_equal(got.instance, ref.instance)


@pytest.mark.slow
def test_a_frame_without_objects_does_not_stop_the_sweep_and_records_name_frames(sim_frames_small, tmp_path):
    from rotenv.agents.sweep import run_sweep

    F = read_frame_folder(sim_frames_small)
    empty = F.load(0)
    empty = dataclasses.replace(empty, instance=np.zeros_like(empty.instance), objects=(), frame_id="empty")
    folder = write_frame_folder(tmp_path / "mixed", [empty, dataclasses.replace(F.load(1), frame_id="full")],
                                gravity_world=(0, 0, -1)).parent
    paths = run_sweep(_cfg(folder), tmp_path / "out", progress=False)
    df = pd.read_parquet(paths["records_parquet"])
    assert set(df["frame_id"]) == {"full"} and (df["seed"] == 1).all() and df["valid"].any()
