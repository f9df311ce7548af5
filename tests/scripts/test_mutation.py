"""scripts/mutation.py's copy of the working tree: the copy, not the editable install, is what its tests import."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(not (REPO / ".git").exists(), reason="copy_tree lists the files with git: not a git checkout")
def test_mutation_copy_is_imported_before_the_editable_install(tmp_path):
    """scripts/mutation.py's copy_tree: with its sitecustomize folder on PYTHONPATH, rotenv and the folders it
    maps (agents/, robots/, scenes/) are imported from the copy, not from the editable install of the checkout."""
    sys.path.insert(0, str(REPO / "scripts"))
    try:
        import mutation
    finally:
        sys.path.remove(str(REPO / "scripts"))
    root = tmp_path / "copy"
    site = mutation.copy_tree(REPO, root)
    assert mutation.redirect_ok(root, site) is None
    code = ("import rotenv.sim.assets as a, rotenv.scenes; print(a.robots_dir()); print(a.scenes_dir()); "
            "print(*rotenv.scenes.__path__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(site)})
    assert r.returncode == 0, r.stderr[-3000:]
    root = root.resolve()
    assert [Path(x).resolve() for x in r.stdout.split()] == [root / "robots", root / "scenes", root / "scenes"]
