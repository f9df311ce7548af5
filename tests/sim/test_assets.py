"""rotenv.sim.assets: the robots/ and scenes/ data folders are found, with a fallback next to the package."""
from __future__ import annotations

import pytest

from rotenv.sim import assets


def test_assets_find_the_data_folders():
    """robots_dir / scenes_dir are the repository's robots/ and scenes/ (editable install) or the installed
    package's copies; either way they hold the shipped files."""
    assert (assets.robots_dir() / "panda").is_dir()
    assert (assets.scenes_dir() / "tabletop" / "objects.json").is_file()


def test_assets_fallback_and_missing_folder(monkeypatch, tmp_path):
    """Without the package mapping, the folders next to the package are used; a missing one is named."""
    def no_spec(name):
        raise ModuleNotFoundError(name)

    monkeypatch.setattr(assets.importlib.util, "find_spec", no_spec)
    assert assets.robots_dir() == assets._REPO / "robots"
    monkeypatch.setattr(assets, "_REPO", tmp_path)
    with pytest.raises(FileNotFoundError, match="'scenes' not found"):
        assets.scenes_dir()
