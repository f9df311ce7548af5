"""rotenv's build backend: setuptools' own, with one change to editable installs.

setuptools installs an editable package through a finder that ``.pth`` code appends to ``sys.meta_path``,
after Python's ``PathFinder``. A folder named ``rotenv`` in the current directory (the clone itself, seen
from the folder that holds it) is then found first, as an empty namespace package, and ``import rotenv``
gives a module without the package's code (pypa/setuptools#3557). Here the editable wheel's ``.pth`` line
moves that finder to the front of ``sys.meta_path``, so the installed package wins wherever Python starts.
The finder maps folders, not files: modules added under ``rotenv/`` later need no reinstall.

Every other hook is setuptools' unchanged (``pip install .``, ``pip wheel .``, sdists).
"""
from __future__ import annotations

import base64
import csv
import hashlib
import io
import os
import re
import warnings
import zipfile

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F401,F403  (every PEP 517/660 hook not redefined below)

#: setuptools' line: ``import <finder>; <finder>.install()``
_PTH_LINE = re.compile(r"import (?P<m>[A-Za-z_][A-Za-z0-9_]*); (?P=m)\.install\(\)\s*")


def finder_first_line(line: str) -> str | None:
    """The ``.pth`` line that installs setuptools' editable finder and then moves it to the front of
    ``sys.meta_path``; None if ``line`` is not setuptools' finder line (another strategy or version)."""
    m = _PTH_LINE.fullmatch(line)
    if m is None:
        return None
    mod = m["m"]
    return (f"import sys, {mod}; {mod}.install(); sys.meta_path.remove({mod}._EditableFinder); "
            f"sys.meta_path.insert(0, {mod}._EditableFinder)\n")


def _record_hash(data: bytes) -> str:
    return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


def _put_finder_first(wheel_path: str) -> bool:
    """Rewrite the editable wheel's finder ``.pth`` (and its RECORD line) in place; False if none matched."""
    with zipfile.ZipFile(wheel_path) as zin:
        infos = zin.infolist()
        files = {i.filename: zin.read(i.filename) for i in infos}
    changed = {}
    for name, data in files.items():
        if "/" not in name and name.startswith("__editable__.") and name.endswith(".pth"):
            new = finder_first_line(data.decode("utf-8"))
            if new is not None:
                changed[name] = new.encode("utf-8")
    if not changed:
        return False
    files.update(changed)
    record = next(n for n in files if n.endswith(".dist-info/RECORD"))
    rows = list(csv.reader(io.StringIO(files[record].decode("utf-8"))))
    rows = [[r[0], _record_hash(files[r[0]]), str(len(files[r[0]]))] if r and r[0] in changed else r for r in rows]
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    files[record] = out.getvalue().encode("utf-8")
    tmp = wheel_path + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in infos:
            zout.writestr(info, files[info.filename])
    os.replace(tmp, wheel_path)
    return True


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    """PEP 660 hook: setuptools' editable wheel with its finder moved to the front of ``sys.meta_path``."""
    with warnings.catch_warnings():
        # setuptools' notice that same-named folders in the working directory may shadow the install:
        # the rewritten finder below is what makes that notice obsolete.
        warnings.filterwarnings("ignore", message="Editable installation")
        name = _setuptools.build_editable(wheel_directory, config_settings, metadata_directory)
    if not _put_finder_first(os.path.join(wheel_directory, name)):
        warnings.warn("rotenv's build backend did not find setuptools' editable finder line (another setuptools "
                      "strategy or version): the editable install works, but a folder named rotenv in the "
                      "directory Python starts in may shadow it", stacklevel=2)
    return name
