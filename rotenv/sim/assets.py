"""Where the data folders (``robots/``, ``scenes/``) are, in a checkout and in an installed wheel.

``pyproject.toml`` maps them into the wheel as ``rotenv.robots`` / ``rotenv.scenes``;
an editable install maps the same names onto the repository folders.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

_REPO = Path(__file__).resolve().parents[2]


def _package_dir(name: str, fallback: str) -> Path:
    try:
        spec = importlib.util.find_spec(name)
    except ModuleNotFoundError:
        spec = None
    if spec is not None and spec.submodule_search_locations:
        return Path(list(spec.submodule_search_locations)[0])
    path = _REPO / fallback
    if not path.is_dir():
        raise FileNotFoundError(f"rotenv data folder {fallback!r} not found (looked for package {name} and {path})")
    return path


def robots_dir() -> Path:
    return _package_dir("rotenv.robots", "robots")


def scenes_dir() -> Path:
    return _package_dir("rotenv.scenes", "scenes")
