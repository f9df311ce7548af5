"""The plugin registry: lazy factories, clear errors, optional backends, and entry points of an installed package."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rotenv.errors import InvalidConfigError, UnknownNameError
from rotenv.registry import DEPTH_SOURCES, FAMILIES, RECONSTRUCTORS, Registry, describe_all, format_listing
from rotenv.errors import MissingDependencyError


def test_built_ins_are_listed_without_importing_them():
    code = ("import sys, rotenv.registry as r; names = {f: reg.names() for f, reg in r.FAMILIES.items()}; "
            "print(names); print('rotenv.pose.icp' in sys.modules, 'rotenv.protocols.crop' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "'icp'" in out.stdout and "'homography'" in out.stdout and "'sensor'" in out.stdout
    assert out.stdout.strip().splitlines()[-1] == "False False"


def test_unknown_names_list_the_known_ones_and_bad_options_the_allowed_ones():
    with pytest.raises(UnknownNameError, match=r"unknown reconstructor 'sam4d'; known reconstructors: .*geometric.*"
                                               r"oracle.*prior_bias") as e:
        RECONSTRUCTORS.make("sam4d")
    assert "rotenv.reconstructors" in str(e.value)  # where a third-party one would register
    with pytest.raises(InvalidConfigError, match=r"unknown keys \['baseline'\].*baseline_m"):
        DEPTH_SOURCES.make("sensor", baseline=0.05)
    with pytest.raises(InvalidConfigError, match="alpha"):
        RECONSTRUCTORS.make("prior_bias", alpha=2.0)


def test_a_backend_whose_dependency_is_missing_names_the_pip_command():
    reg = Registry("widget")
    reg.register("fancy", "rotenv_no_such_module.models:Fancy", requires=("rotenv_no_such_module",),
                 install="pip install 'rotenv[fancy]'", summary="a widget that needs an extra")
    reg.register("broken", "rotenv_no_such_module:Thing", install="pip install thing")
    reg.register("plain", "rotenv.recon.geometric:Geometric")
    with pytest.raises(MissingDependencyError, match=r"widget 'fancy' needs rotenv_no_such_module, which is not "
                                                     r"installed: pip install 'rotenv\[fancy\]'"):
        reg.make("fancy")
    with pytest.raises(ImportError, match="could not be imported.*pip install thing"):
        reg.load("broken")
    rows = {r["name"]: r for r in (reg.describe(n) for n in reg.names())}
    assert not rows["fancy"]["available"] and "pip install 'rotenv[fancy]'" in rows["fancy"]["reason"]
    assert rows["plain"]["available"] and rows["plain"]["reason"] == ""
    assert dict(rows["plain"]["options"])["min_points"] == "50"
    text = format_listing(list(rows.values()))
    assert "fancy" in text and "not available" in text and "pip install 'rotenv[fancy]'" in text


def test_listing_covers_every_family_with_options():
    rows = describe_all()
    fams = {r["family"] for r in rows}
    assert fams == set(FAMILIES)
    by = {(r["family"], r["name"]): r for r in rows}
    # every built-in runs here except the adapters of models that live in their own CUDA environments, which
    # say what they need
    gpu_only = {("reconstructor", "sam3d"), ("pose stage", "foundationpose")}
    assert all(r["available"] for r in rows if r["source"] == "rotenv" and (r["family"], r["name"]) not in gpu_only)
    assert all(not by[k]["available"] and "own environment" in by[k]["reason"] for k in gpu_only)
    assert ("alpha", "0.5") in by[("reconstructor", "prior_bias")]["options"]
    assert "baseline_m" in dict(by[("depth source", "sensor")]["options"])
    assert "top_k" in dict(by[("pose stage", "icp")]["options"])
    assert "target_hfov_deg" in dict(by[("rotation protocol", "homography")]["options"])
    assert "max_settle_time_s" in dict(by[("rotation protocol", "robot")]["options"])
    text = format_listing(rows)
    for family in FAMILIES:
        assert f"{family}s (entry-point group" in text


PLUGIN = {
    "pyproject.toml": """
        [build-system]
        requires = ["setuptools>=68"]
        build-backend = "setuptools.build_meta"

        [project]
        name = "rotenv-fake-plugin"
        version = "0.0.1"

        [project.entry-points."rotenv.reconstructors"]
        fake_ep = "rotenv_fake_plugin:FakeReconstructor"
        """,
    "rotenv_fake_plugin.py": '''
        """A third-party reconstructor: the geometric baseline with its up prior flipped (for the test)."""
        from dataclasses import dataclass

        from rotenv.recon.geometric import Geometric


        @dataclass(frozen=True)
        class FakeReconstructor:
            """Fake external model for rotenv's tests."""

            flip: bool = True
            name: str = "fake_ep"

            def reconstruct(self, observation, i):
                return Geometric().reconstruct(observation, i)
        ''',
}


@pytest.fixture(scope="module")
def plugin_site(tmp_path_factory) -> Path:
    """A throw-away package installed (pip, no deps, no network) into its own site folder."""
    root = tmp_path_factory.mktemp("plugin")
    src, site = root / "src", root / "site"
    src.mkdir()
    for name, text in PLUGIN.items():
        (src / name).write_text(textwrap.dedent(text))
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                        "--no-index", "--target", str(site), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert list(site.glob("rotenv_fake_plugin-0.0.1.dist-info/entry_points.txt"))
    return site


def _run(code: str, site: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(site)}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)


@pytest.mark.slow
def test_an_entry_point_reconstructor_is_found_by_gym_make_and_the_listing(plugin_site):
    code = textwrap.dedent("""
        import numpy as np, gymnasium as gym, rotenv
        from rotenv.registry import RECONSTRUCTORS, describe_all, format_listing
        env = gym.make(rotenv.ENV_ID, reconstructor="fake_ep", reconstructor_kwargs={"flip": False},
                       width=160, height=120, num_objects=4)
        obs, info = env.reset(seed=0)
        obs, r, *_ , info = env.step(np.radians([10.0, 0.0, 0.0]))
        env.close()
        print("valid", int(info["valid"].sum()), "reward", np.isfinite(r))
        print("source", RECONSTRUCTORS.entry("fake_ep").source)
        print(format_listing(describe_all()))
        """)
    r = _run(code, plugin_site)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("valid ") and int(lines[0].split()[1]) >= 1 and lines[0].endswith("reward True")
    assert lines[1] == "source rotenv-fake-plugin"
    listing = "\n".join(lines[2:])
    assert "fake_ep" in listing and "[from rotenv-fake-plugin]" in listing and "flip=True" in listing
    assert "Fake external model for rotenv's tests." in listing
    # and `rotenv list`, as a user runs it
    env = {**os.environ, "PYTHONPATH": str(plugin_site)}
    cli = subprocess.run([sys.executable, "-m", "rotenv.cli.main", "list", "--family", "reconstructor"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert cli.returncode == 0, cli.stderr
    row = next(line for line in cli.stdout.splitlines() if line.strip().startswith("fake_ep"))
    assert " ok [from rotenv-fake-plugin]" in row
    # every reconstructor, the plugin's among them, can run here but sam3d (CUDA, its own environment), and
    # only reconstructors are listed
    m = re.search(r"\b(\d+) of (\d+) components can run here", cli.stdout)
    assert "depth source" not in cli.stdout and m and int(m.group(2)) - int(m.group(1)) == 1
    assert re.search(r"sam3d +not available", cli.stdout)


@pytest.mark.slow
def test_without_the_package_the_name_is_unknown(plugin_site):
    r = _run("import rotenv.registry as r; print('fake_ep' in r.RECONSTRUCTORS)", plugin_site.parent / "nowhere")
    assert r.stdout.strip() == "False"
