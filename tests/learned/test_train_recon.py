"""rotenv.learned.train_recon: a tiny training run learns and is reproducible; bad training settings are
clear errors."""
from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from rotenv.learned.train_recon import ReconTrainConfig, train  # noqa: E402
from rotenv.learned.weights import load_weights
from rotenv.recon.learned import LearnedReconstructor

#: slow: training runs
pytestmark = pytest.mark.slow


def test_tiny_training_runs_learns_and_is_reproducible(tmp_path):
    cfg = ReconTrainConfig.tiny()
    data = tmp_path / "data"
    a = train(cfg, tmp_path / "a", data_dir=data, progress=False)
    train(cfg, tmp_path / "b", data_dir=data, progress=False)
    for f in ("model.safetensors", "model_card.json", "model_card.md", "loss.png"):
        assert (tmp_path / "a" / f).is_file()
    hist = a["losses"]["train"]
    assert len(hist) == cfg.epochs and hist[-1] < hist[0]
    sa, _, _ = load_weights("recon", tmp_path / "a")
    sb, _, _ = load_weights("recon", tmp_path / "b")
    assert set(sa) == set(sb) and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a["validation"]["overall"]["objects"] > 0 and a["model"]["parameters"] > 0
    rec = LearnedReconstructor(str(tmp_path / "a"))
    assert rec.labels == a["data"]["labels"]


def test_config_errors_are_clear():
    from rotenv.errors import InvalidConfigError, UnknownNameError

    with pytest.raises(UnknownNameError, match="camera"):
        ReconTrainConfig(camera="sideways")
    with pytest.raises(InvalidConfigError, match="n_points"):
        ReconTrainConfig(n_points=1024)
    with pytest.raises(InvalidConfigError, match="min_points"):
        LearnedReconstructor("upright", min_points=0)
