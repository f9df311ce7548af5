"""rotenv.learned.train_depth: tiny training runs end to end, its loss falls, and it is reproducible from
its seed."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from rotenv.depth.learned import LearnedDepth
from rotenv.learned import weights as W
from rotenv.learned.train_depth import DepthTrainConfig, train
from rotenv.observation import Observation

#: slow: training runs
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    """The tiny preset trained twice with the same seed (the second run reuses the rendered data)."""
    root = tmp_path_factory.mktemp("tiny_depth")
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    try:
        cfg = DepthTrainConfig.tiny()
        cards = [train(cfg, root / f"run{k}", data_dir=root / "data", progress=False) for k in (0, 1)]
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)
    return root, cards


def test_tiny_training_runs_end_to_end_and_its_loss_falls(tiny_runs):
    root, (card, _) = tiny_runs
    for name in ("model.safetensors", "model_card.json", "model_card.md", "loss.png"):
        assert (root / "run0" / name).is_file()
    train_loss = card["loss history"]["train"]
    assert train_loss[-1] < train_loss[0]
    assert card["data"]["train scene seeds"].startswith("1000000")
    rows = card["validation (angle 0, full resolution)"]
    assert {"all", "table/background", "objects"} <= set(rows) and any(k.startswith("kind: ") for k in rows)
    obs = Observation(rgb=np.zeros((120, 160, 3), np.uint8), instance=np.zeros((120, 160), np.int32),
                      K=np.array([[154.3, 0, 79.5], [0, 154.3, 59.5], [0, 0, 1.0]]), n_objects=0)
    assert LearnedDepth(weights=str(root / "run0")).predict_depth(obs.rgb, obs.K).shape == (120, 160)


def test_tiny_training_is_reproducible_from_its_seed(tiny_runs):
    root, _ = tiny_runs
    a, b = (load_file(str(root / f"run{k}" / W.FILE)) for k in (0, 1))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
