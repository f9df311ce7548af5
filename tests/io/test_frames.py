"""rotenv.io.frames: a malformed frame folder raises an error naming the file and the field."""
from __future__ import annotations

import json
import shutil

import pytest

from rotenv.io.frames import FrameFolderError, read_frame_folder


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
