"""The package as pyproject.toml and the Makefile build it: setuptools' own backend, version ranges in the
metadata, the extras, the wheel's contents (robots/, scenes/, agents/ under rotenv), the strict editable
install's link tree and the imports it serves (from the clone's parent folder and from the repository root),
the console script."""
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.slow  # a fresh interpreter with the console script
def test_console_script_runs():
    exe = Path(sys.executable).parent / "rotenv"
    r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "sweep" in r.stdout


class ZipMetadata:
    """The METADATA of a wheel: its torch requirements and extras."""

    def __init__(self, z: zipfile.ZipFile):
        (name,) = [n for n in z.namelist() if n.endswith(".dist-info/METADATA")]
        lines = z.read(name).decode().splitlines()
        self.torch = [ln for ln in lines if ln.startswith("Requires-Dist: torch")]
        self.extras = [ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("Provides-Extra:")]


@pytest.mark.slow  # builds a wheel
def test_wheel_ships_robots_scenes_and_agents(tmp_path):
    wheel_dir = tmp_path / "wheel"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "--no-build-isolation",
                        "-q", "-w", str(wheel_dir)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Warning" not in r.stdout + r.stderr, r.stderr[-3000:]  # setuptools' license / package-data warnings
    whl = next(wheel_dir.glob("rotenv-*.whl"))
    names = set(zipfile.ZipFile(whl).namelist())
    for f in ("rotenv/robots/panda/panda.xml", "rotenv/scenes/tabletop/scene.json",
              "rotenv/scenes/tabletop/objects.json", "rotenv/agents/sweep.py", "rotenv/envs/franka.py",
              "rotenv/learned/weights/SHA256SUMS", "rotenv/learned/weights/depth_upright/model.safetensors",
              "rotenv/learned/weights/recon_upright/model.safetensors",
              "rotenv/learned/weights/recon_augmented/model_card.md"):
        assert f in names, f
    assert not any(n.startswith("agents/") for n in names)  # no top-level `agents` package
    meta = ZipMetadata(zipfile.ZipFile(whl))
    assert meta.torch and all(">=" in r and "==" not in r for r in meta.torch), meta.torch
    assert {"all", "test", "hf", "moge", "da3"} <= set(meta.extras), meta.extras
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(whl)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    code = ("import rotenv, rotenv.sim.assets as a, rotenv.agents.sweep; "
            "from rotenv.sim.scene import load_scene_spec; s = load_scene_spec('tabletop'); "
            "from rotenv.learned.weights import load_weights; "
            "[load_weights(f, w) for f, w in (('depth', 'upright'), ('recon', 'upright'), ('recon', 'augmented'))]; "
            "print(rotenv.__file__); print(a.scenes_dir()); print(a.robots_dir())")
    # -S: no .pth files, so an editable install of rotenv in this venv (whose finder comes first) stays out;
    # the dependencies come from the venv's site-packages, after the wheel's folder.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), sysconfig.get_paths()["purelib"]])}
    (tmp_path / "rotenv").mkdir()  # a same-named folder in the working directory does not shadow the install
    r = subprocess.run([sys.executable, "-S", "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.split()
    assert all(str(site) in ln for ln in lines), lines


def _editable_install_of_this_checkout() -> bool:
    import json
    from importlib import metadata

    # the installed distribution (not a rotenv.egg-info that a build left in the checkout)
    dists = list(metadata.distributions(name="rotenv", path=[sysconfig.get_paths()["purelib"]]))
    if not dists:
        return False
    direct = json.loads(dists[0].read_text("direct_url.json") or "{}")
    url = direct.get("url", "")
    return bool(direct.get("dir_info", {}).get("editable")) and Path(url.removeprefix("file://")).resolve() == REPO


editable_here = pytest.mark.skipif(not _editable_install_of_this_checkout(),
                                   reason="rotenv is not installed editable from here")


def _pyproject() -> dict:
    import tomllib  # Python >= 3.11 (the suite's own venv)

    return tomllib.loads((REPO / "pyproject.toml").read_text())


@editable_here
def test_editable_install_wins_over_the_clone_seen_from_its_parent_folder(tmp_path):
    """From the folder that holds the clone (a folder named rotenv without __init__.py), `import rotenv`
    is the installed package, not an empty namespace package, and gym.make finds the env."""
    (tmp_path / "rotenv").symlink_to(REPO, target_is_directory=True)
    code = ("import rotenv, gymnasium as gym, rotenv.agents.sweep as s, rotenv.sim.assets as a; gym.make(rotenv.ENV_ID); "
            "print(rotenv.__file__); print(s.__file__); print(a.robots_dir() / 'panda' / 'panda.xml')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    init, sweep, panda = r.stdout.split()[-3:]
    # the strict install's link tree: each file a symlink to the checkout's own
    assert Path(init).resolve() == REPO / "rotenv" / "__init__.py"
    assert Path(sweep).resolve() == REPO / "agents" / "sweep.py"
    assert Path(panda).resolve() == REPO / "robots" / "panda" / "panda.xml"


def _link_tree() -> Path:
    """The folder the editable install's .pth puts on sys.path (setuptools' strict mode: build/__editable__.*)."""
    (pth,) = Path(sysconfig.get_paths()["purelib"]).glob("__editable__.rotenv-*.pth")
    lines = [ln.strip() for ln in pth.read_text().splitlines() if ln.strip()]
    assert len(lines) == 1 and not lines[0].startswith("import"), (
        f"{pth} is not a static path (setuptools' default finder, which a folder named rotenv in the current "
        f"directory shadows): reinstall with `make install`: {lines}")
    tree = Path(lines[0])
    assert tree.parent == REPO / "build" and tree.name.startswith("__editable__.rotenv-"), tree
    return tree


@editable_here
def test_editable_link_tree_is_symlinks_to_the_checkout_and_up_to_date():
    """Every file of the link tree is a symlink into the checkout (a hard link would keep the old file once an
    editor, sed -i or git checkout replaces it, and import stale code), none dangles (a removed file), and every
    module of the checkout is linked (a new file needs `make install`, which the Makefile redoes when the file
    set changes)."""
    tree = _link_tree()
    files = [p for p in tree.rglob("*") if not p.is_dir() and "__pycache__" not in p.parts]
    assert files
    not_links = [str(p) for p in files if not p.is_symlink()]
    assert not not_links, f"hard links or copies, not symlinks: {not_links[:5]}"
    dangling = [str(p) for p in files if not p.exists()]
    assert not dangling, f"files removed since the install (run `make install`): {dangling[:5]}"
    assert all(p.resolve().is_relative_to(REPO) for p in files)
    linked = {p.resolve() for p in files}
    roots = {"rotenv": "rotenv", **{f"rotenv.{d}": d for d in ("agents", "robots", "scenes")}}
    assert _pyproject()["tool"]["setuptools"]["package-dir"] == roots
    modules = {p for d in roots.values() for p in (REPO / d).rglob("*.py") if "__pycache__" not in p.parts}
    missing = sorted(str(p.relative_to(REPO)) for p in modules - linked)
    assert not missing, f"modules added since the install, not importable until `make install`: {missing[:5]}"


@editable_here
def test_python_started_in_the_repository_root_imports_the_mapped_subpackages():
    """Started in the repository root, Python finds the source folder rotenv/ first, which has no agents/, robots/
    or scenes/ (the install maps them into rotenv): rotenv/__init__.py extends its package path with the link
    tree's, so a script, ``python -c``, a sweep worker or a Ray worker started there imports them."""
    code = ("import pathlib, rotenv, rotenv.agents.sweep, rotenv.robots, rotenv.scenes; "
            "print(pathlib.Path(rotenv.__file__).resolve().parent); "
            "print(pathlib.Path(rotenv.agents.sweep.__file__).resolve()); "
            "print((pathlib.Path(rotenv.robots.__path__[0]) / 'panda' / 'panda.xml').resolve())")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert r.returncode == 0, r.stderr
    pkg, sweep, robots = r.stdout.split()
    assert Path(pkg) == REPO / "rotenv" and Path(sweep) == REPO / "agents" / "sweep.py"
    assert Path(robots) == REPO / "robots" / "panda" / "panda.xml"


def test_build_backend_is_setuptools_own():
    """No in-tree build backend: setuptools' own, with nothing of the old rotenv_backend left behind."""
    from packaging.requirements import Requirement

    bs = _pyproject()["build-system"]
    assert bs["build-backend"] == "setuptools.build_meta"
    assert "backend-path" not in bs
    assert [Requirement(r).name for r in bs["requires"]] == ["setuptools"], bs["requires"]
    assert not (REPO / "_build_backend").exists()
    manifest = REPO / "MANIFEST.in"
    assert not manifest.exists() or "_build_backend" not in manifest.read_text()
    assert "_build_backend" not in (REPO / "Makefile").read_text()
    assert "rotenv_backend" not in (REPO / "pyproject.toml").read_text()


def _requirements() -> dict[str, list]:
    """pyproject's requirements, by group: "dependencies" and each extra."""
    from packaging.requirements import Requirement

    project = _pyproject()["project"]
    groups = {"dependencies": project["dependencies"], **project["optional-dependencies"]}
    return {g: [Requirement(r) for r in reqs] for g, reqs in groups.items()}


def test_metadata_takes_ranges_not_pins():
    """rotenv installs into a model's own environment (a CUDA torch, an older or newer release) and keeps what
    it finds there: no requirement is an exact pin, and torch's admits every release from 2.3 on, local
    builds (+cpu, +cu128) included. The exact versions of rotenv's own venv are in the Makefile's constraints."""
    pins = [f"{g}: {r}" for g, reqs in _requirements().items() for r in reqs
            if any(s.operator in ("==", "===") for s in r.specifier)]
    assert not pins, pins
    (torch,) = [r for r in _requirements()["dependencies"] if r.name == "torch"]
    for v in ("2.3.0", "2.5.1+cu124", "2.13.0+cpu", "2.13.0+cu128", "2.20.0", "3.0"):
        assert torch.specifier.contains(v), (str(torch), v)
    assert not torch.specifier.contains("2.2.2")


def test_all_extra_is_every_other_extra_and_test_builds_on_it():
    """`all` names every other extra (so a new extra cannot be left out of it), `test` installs `all` and does
    not list an extra's packages a second time."""
    from packaging.utils import canonicalize_name

    reqs = _requirements()
    extras = set(reqs) - {"dependencies", "all", "test"}
    assert {"hf", "moge", "da3", "rl", "ray", "yaml", "video", "adt", "realsense"} <= extras  # none dropped
    (all_,) = reqs["all"]
    assert all_.name == "rotenv" and set(all_.extras) == extras and not all_.specifier, all_
    selfs = [r for r in reqs["test"] if r.name == "rotenv"]
    assert [set(r.extras) for r in selfs] == [{"all"}], reqs["test"]
    in_extras = {canonicalize_name(r.name) for g in extras for r in reqs[g]}
    again = [str(r) for r in reqs["test"] if canonicalize_name(r.name) in in_extras]
    assert not again, again


def test_makefile_installs_strict_editable_with_the_constraints():
    """`make install`: the strict editable install (a link tree: see the editable tests above) with the
    constraints file that pins this venv's torch; the stamp is redone when pyproject.toml, the constraints or
    the package files change."""
    import re

    from packaging.requirements import Requirement

    make = (REPO / "Makefile").read_text()
    (path,) = re.findall(r"^CONSTRAINTS \?= (\S+)$", make, re.MULTILINE)
    assert "/" in path, "the constraints file lives under .ci/ or scripts/, not at the top level"
    pins = {r.name: str(r.specifier) for r in (Requirement(ln) for ln in (REPO / path).read_text().splitlines()
                                               if ln.strip() and not ln.startswith("#"))}
    assert pins.get("torch", "").startswith("=="), pins
    (install,) = [ln for ln in make.splitlines() if "-e '.[test]'" in ln]
    assert "-c $(CONSTRAINTS)" in install and "--config-settings editable_mode=strict" in install, install
    (stamp,) = re.findall(r"^\$\(STAMP\):(.*)$", make, re.MULTILINE)
    for dep in ("pyproject.toml", "$(CONSTRAINTS)", "$(PKG_FILES)"):
        assert dep in stamp.split("|")[0], stamp
    for pkg in ("dlr-moge==", "depth-anything-3=="):
        assert any(pkg in ln and "--no-deps" in ln for ln in make.splitlines()), pkg


def test_makefile_says_when_the_disk_is_too_full_to_install(tmp_path):
    """A first install needs room for torch and open3d; with less free space than that `make` stops before pip
    with the space needed and the space there, not half-way with pip's "No space left on device". A venv that
    already holds torch needs only room for an update."""
    venv = tmp_path / "venv"
    stamp = venv / ".installed-stamp"

    def make(**need_mb):
        args = [f"{k}={v}" for k, v in need_mb.items()]
        # PIP=false: were the check to let it through, the install fails at once instead of fetching torch
        return subprocess.run(["make", "-C", str(REPO), str(stamp), f"VENV={venv}", "PIP=false", *args],
                              capture_output=True, text=True, timeout=120)

    r = make(DISK_NEED_MB_FIRST=10**9, DISK_NEED_MB_AGAIN=1)
    assert r.returncode != 0 and not stamp.exists()
    assert f"installing needs about {10**9} MB free in {venv}; its file system has" in r.stdout, r.stdout + r.stderr
    assert "install -q" not in r.stdout  # make echoes the pip line when it reaches it
    (site,) = (venv / "lib").glob("python3*/site-packages")
    (site / "torch").mkdir()
    r = make(DISK_NEED_MB_FIRST=1, DISK_NEED_MB_AGAIN=10**9 + 1)
    assert r.returncode != 0 and f"needs about {10**9 + 1} MB free" in r.stdout, r.stdout + r.stderr
