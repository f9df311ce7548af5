"""``rotenv train``: the tiny configurations end to end from the command line, and what they write."""
from __future__ import annotations

import json

import pytest

from rotenv.cli.main import main

pytest.importorskip("torch")


@pytest.mark.parametrize("model", ["depth", "recon"])
def test_train_tiny_writes_a_loadable_model_folder(model, tmp_path, capsys):
    from rotenv.learned.weights import load_weights

    out = tmp_path / model
    assert main(["train", model, "--tiny", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    for name in ("model.safetensors", "model_card.md", "model_card.json", "loss.png"):
        assert (out / name).is_file() and str(out / name) in text, name
    card = json.loads((out / "model_card.json").read_text())
    assert "validation" in json.dumps(card)
    state, arch, path = load_weights(model, str(out))  # a folder written by train is a valid weights= value
    assert path == out / "model.safetensors" and state and arch


def test_train_refuses_an_unknown_model_and_camera(capsys):
    with pytest.raises(SystemExit):
        main(["train", "normals"])
    assert "invalid choice: 'normals'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "depth", "--camera", "sideways"])
    assert "invalid choice: 'sideways'" in capsys.readouterr().err
