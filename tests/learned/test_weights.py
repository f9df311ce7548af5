"""Weights files (rotenv.learned.weights): round trip, checksums of shipped weights, and clear errors naming
the file for every way a file can be wrong (missing, truncated, not safetensors, another family, no
checksum, a changed byte)."""
from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from rotenv.errors import RotenvInputError  # noqa: E402
from rotenv.learned import weights as W  # noqa: E402


@pytest.fixture
def shipped(tmp_path, monkeypatch):
    """A stand-in for rotenv/learned/weights/ holding one shipped depth model, with its SHA256SUMS."""
    root = tmp_path / "weights"
    monkeypatch.setattr(W, "WEIGHTS_DIR", root)
    monkeypatch.setattr(W, "CHECKSUMS", root / "SHA256SUMS")
    state = {"conv.weight": torch.arange(24, dtype=torch.float32).reshape(2, 3, 2, 2), "bias": torch.ones(2)}
    W.save_weights(state, "depth", {"width": 8}, root / "depth_upright" / W.FILE)
    W.write_checksums()
    return root, state


def test_round_trip_and_shipped_names(shipped):
    root, state = shipped
    got, arch, path = W.load_weights("depth", "upright")
    assert arch == {"width": 8} and path == root / "depth_upright" / W.FILE
    assert set(got) == set(state) and all(torch.equal(got[k], state[k]) for k in state)
    assert W.shipped_names("depth") == ["upright"]
    assert W.load_weights("depth", str(root / "depth_upright"))[1] == arch  # a folder works too
    line = (root / "SHA256SUMS").read_text().split()
    assert line == [W.sha256(path), "depth_upright/model.safetensors"]


def test_unknown_shipped_name_lists_the_known(shipped):
    with pytest.raises(RotenvInputError, match=r"sideways.*upright"):
        W.load_weights("depth", "sideways")


def test_changed_byte_fails_the_checksum(shipped):
    root, _ = shipped
    p = root / "depth_upright" / W.FILE
    b = bytearray(p.read_bytes())
    b[-1] ^= 1
    p.write_bytes(bytes(b))
    with pytest.raises(W.WeightsError, match=r"model.safetensors: SHA-256 .* does not match"):
        W.load_weights("depth", "upright")


def test_shipped_file_without_checksum_is_refused(shipped):
    root, _ = shipped
    (root / "SHA256SUMS").write_text("")
    with pytest.raises(W.WeightsError, match="no checksum"):
        W.load_weights("depth", "upright")


@pytest.mark.parametrize("damage", ["truncated", "text", "missing"])
def test_damaged_user_files_name_the_file(shipped, tmp_path, damage):
    root, state = shipped
    p = tmp_path / "mine" / W.FILE
    W.save_weights(state, "depth", {"width": 8}, p)
    if damage == "truncated":
        p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    elif damage == "text":
        p.write_text("not weights\n")
    else:
        p.unlink()
    with pytest.raises(W.WeightsError, match=str(p).replace("\\", "\\\\")):
        W.load_weights("depth", str(p))


def test_wrong_family_is_refused(shipped, tmp_path):
    _, state = shipped
    p = tmp_path / "r.safetensors"
    W.save_weights(state, "recon", {}, p)
    with pytest.raises(W.WeightsError, match=r"holds 'recon' weights, expected 'depth'"):
        W.load_weights("depth", str(p))
