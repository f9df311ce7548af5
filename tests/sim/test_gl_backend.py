"""rotenv renders in a plain shell: no MUJOCO_GL, no PYOPENGL_PLATFORM, no display (rotenv.sim.gl_backend).

The end-to-end checks run in subprocesses with those variables removed, because MuJoCo reads MUJOCO_GL
once, when it is first imported, and this test process has imported it already (headless, conftest.py).
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rotenv.sim import gl_backend
from rotenv.agents import executors

REPO = Path(__file__).resolve().parents[2]
GL_VARS = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display rules are Linux's")


def plain_shell_env(**extra: str) -> dict[str, str]:
    """This process's environment as a plain shell would give it: no GL variables, no display."""
    env = {k: v for k, v in os.environ.items() if k not in GL_VARS}
    return {**env, **extra}


def run_python(parts: list[str], tmp_path: Path, timeout: int = 300, **extra: str) -> subprocess.CompletedProcess:
    """Run the code ``parts`` (each dedented) as a script, so that spawned children can import its
    functions, from ``tmp_path`` in a plain-shell environment."""
    script = tmp_path / "probe.py"
    script.write_text("\n".join(textwrap.dedent(part) for part in parts))
    return subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path,
                          env=plain_shell_env(**extra), timeout=timeout)


def last_line(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    return r.stdout.strip().splitlines()[-1]


# What a rendered observation must show: a textured image, metric depth on the hit pixels, and every
# scene object's instance id in the segmentation (the scene has 4 objects).
CHECK_OBS = """
def check(obs, n_objects=4):
    rgb, depth, seg = obs["rgb"], obs["depth"], obs["segmentation"]
    assert rgb.std() > 5, rgb.std()
    assert ((depth > 0.05) & (depth < 5)).mean() > 0.5, depth
    assert set(range(1, n_objects + 1)) <= set(np.unique(seg).tolist()), np.unique(seg)
"""


@pytest.mark.slow
@linux_only
def test_gym_make_reset_step_renders_in_a_plain_shell(tmp_path):
    code = ["""
    import os
    import gymnasium as gym
    import numpy as np
    import rotenv
    """, CHECK_OBS, """
    # MuJoCo imported after rotenv takes rotenv's choice: its own Renderer works too (before rotenv renders)
    import mujoco
    r = mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16)
    assert r.render().shape == (16, 16, 3)
    r.close()
    env = gym.make(rotenv.ENV_ID, width=160, height=120, num_objects=4, reconstructor="oracle", gar=False)
    obs, info = env.reset(seed=0)
    check(obs)
    obs, *_ = env.step(np.array([0.2, 0.0, 0.0]))
    check(obs)
    print(os.environ["MUJOCO_GL"], os.environ["PYOPENGL_PLATFORM"])
    """]
    backend, platform = last_line(run_python(code, tmp_path)).split()
    assert backend in gl_backend.HEADLESS and platform == backend


@pytest.mark.slow
@linux_only
def test_renders_when_mujoco_was_imported_before_rotenv(tmp_path):
    """MuJoCo then chose GLFW at its import; rotenv's renderer still makes its own headless context."""
    code = ["""
    import mujoco
    import gymnasium as gym
    import numpy as np
    import rotenv
    """, CHECK_OBS, """
    assert mujoco.GLContext.__module__ == "mujoco.glfw", mujoco.GLContext
    env = gym.make(rotenv.ENV_ID, width=160, height=120, num_objects=4, reconstructor="oracle", gar=False)
    check(env.reset(seed=1)[0])
    print("ok")
    """]
    assert last_line(run_python(code, tmp_path)) == "ok"


@pytest.mark.slow
@linux_only
def test_spawned_sweep_worker_and_async_vector_env_render_in_a_plain_shell(tmp_path):
    code = ["""
    import os
    import gymnasium as gym
    import numpy as np
    import rotenv
    from rotenv.agents.executors import run_tasks
    """, CHECK_OBS, """
    def work(seed, emit):
        env = gym.make(rotenv.ENV_ID, width=160, height=120, num_objects=4, reconstructor="oracle", gar=False)
        check(env.reset(seed=seed)[0])
        emit((os.getpid(), os.environ["MUJOCO_GL"]))

    if __name__ == "__main__":
        got = []
        run_tasks(work, [0], lambda task, item: got.append(item), executor="process", workers=1)
        (pid, backend), = got
        assert pid != os.getpid() and backend in ("egl", "osmesa"), got
        venv = gym.make_vec(rotenv.ENV_ID, num_envs=1, vectorization_mode="async",
                            vector_kwargs={"context": "spawn"}, width=160, height=120, num_objects=4,
                            reconstructor="oracle", gar=False)
        obs, _ = venv.reset(seed=2)
        check({k: v[0] for k, v in obs.items()})
        venv.close()
        print("ok")
    """]
    assert last_line(run_python(code, tmp_path, timeout=600)) == "ok"


@pytest.mark.slow
@linux_only
def test_cli_sweep_renders_in_a_plain_shell(tmp_path):
    exe = Path(sys.executable).parent / "rotenv"
    out = tmp_path / "run"
    r = subprocess.run([str(exe), "sweep", "--axes", "roll", "--step-deg", "30", "--episodes", "1", "--width", "160",
                        "--height", "120", "--out", str(out), "--quiet"], capture_output=True, text=True,
                       cwd=tmp_path, env=plain_shell_env(), timeout=600)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    import pandas as pd

    df = pd.read_parquet(out / "records.parquet")
    assert sorted(df["angle_deg"].unique()) == [-30, 0, 30]
    assert df["valid"].any()


@pytest.mark.slow
@linux_only
def test_missing_gl_libraries_name_the_debian_packages(tmp_path):
    """No libEGL and no libOSMesa (the dynamic loader refuses both): the library and the CLI say which
    packages to install, in one line, instead of MuJoCo's FatalError."""
    code = """
    import ctypes, sys
    _cdll = ctypes.CDLL.__init__
    def refuse(self, name, *a, **k):
        if str(name).startswith(("libEGL", "libOSMesa")):
            raise OSError(f"{name}: cannot open shared object file")
        _cdll(self, name, *a, **k)
    ctypes.CDLL.__init__ = refuse

    import gymnasium as gym
    import rotenv
    from rotenv.sim.gl_backend import GLBackendError
    env = gym.make(rotenv.ENV_ID, width=160, height=120, num_objects=4)
    try:
        env.reset(seed=0)
    except GLBackendError as e:
        print("LIB", e)
    from rotenv.cli.main import main
    sys.exit(main(["sweep", "--axes", "roll", "--step-deg", "30", "--episodes", "1", "--width", "160",
                   "--height", "120", "--out", "run", "--quiet"]))
    """
    r = run_python([code], tmp_path)
    assert r.returncode == 2, (r.stdout + r.stderr)[-3000:]
    lib = [ln for ln in r.stdout.splitlines() if ln.startswith("LIB ")]
    assert len(lib) == 1, r.stdout
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rotenv sweep: error:"), r.stderr
    for text in (lib[0], err[0]):
        assert "libegl1" in text and "libosmesa6" in text and "apt-get install" in text, text


@pytest.mark.slow
@linux_only
@pytest.mark.skipif(gl_backend.find_gl_library("OSMesa") is None, reason="libOSMesa is not installed here")
def test_osmesa_renders_the_scene_that_egl_renders(tmp_path):
    """The fallback backend: with OSMesa forced, the same view has the same objects where EGL puts them and
    the same depth (both rasterise the same scene; a GPU may differ in the last bits)."""
    import numpy as np

    from helpers import make_env

    code = """
    import os, sys
    import gymnasium as gym
    import numpy as np
    import rotenv
    env = gym.make(rotenv.ENV_ID, width=160, height=120, num_objects=4, reconstructor="oracle", gar=False)
    obs, _ = env.reset(seed=0)
    assert os.environ["MUJOCO_GL"] == "osmesa"
    np.savez(sys.argv[0] + ".npz", depth=obs["depth"], seg=obs["segmentation"])
    """
    r = run_python([code], tmp_path, MUJOCO_GL="osmesa")
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    got = np.load(tmp_path / "probe.py.npz")
    env = make_env(width=160, height=120, num_objects=4, reconstructor="oracle", gar=False)
    obs, _ = env.reset(seed=0)
    env.close()
    assert (got["seg"] == obs["segmentation"]).mean() > 0.99
    assert np.median(np.abs(got["depth"] - obs["depth"])) < 1e-3


@linux_only
def test_windowed_backend_without_a_display_says_what_to_set(monkeypatch):
    """A MUJOCO_GL the user set is kept; glfw with no display fails with the fix, before any GL call."""
    from helpers import make_env

    monkeypatch.setenv("MUJOCO_GL", "glfw")
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = make_env(width=160, height=120, num_objects=4)
    with pytest.raises(gl_backend.GLBackendError) as e:
        env.reset(seed=0)
    env.close()
    msg = str(e.value)
    assert "MUJOCO_GL=glfw" in msg and "no display" in msg
    assert f"set MUJOCO_GL={gl_backend.available_headless()}" in msg
    assert os.environ["MUJOCO_GL"] == "glfw"  # kept, not replaced


def fake_libraries(monkeypatch, *present: str) -> None:
    """Make gl_backend's library lookup find only ``present`` (library names: "EGL", "OSMesa")."""
    monkeypatch.setattr(gl_backend, "find_gl_library", lambda name: f"lib{name}.so" if name in present else None)


@linux_only
@pytest.mark.parametrize("present, want", [(("EGL", "OSMesa"), "egl"), (("OSMesa",), "osmesa"), ((), None)])
def test_choice_without_a_display_is_egl_then_osmesa(monkeypatch, present, want):
    fake_libraries(monkeypatch, *present)
    got = gl_backend.choose({})
    assert got == ({} if want is None else {"MUJOCO_GL": want, "PYOPENGL_PLATFORM": want})
    if want is None:
        why = gl_backend.problem({})
        assert "libegl1" in why and "libosmesa6" in why


@linux_only
def test_choice_respects_the_user_and_the_display(monkeypatch):
    fake_libraries(monkeypatch, "EGL", "OSMesa")
    assert gl_backend.choose({"MUJOCO_GL": "glfw"}) == {}
    assert gl_backend.choose({"MUJOCO_GL": "osmesa"}) == {"PYOPENGL_PLATFORM": "osmesa"}
    assert gl_backend.choose({"DISPLAY": ":0"}) == {}  # a display: MuJoCo's own default (GLFW)
    assert gl_backend.choose({"WAYLAND_DISPLAY": "wayland-0"}) == {}
    assert gl_backend.choose({"PYOPENGL_PLATFORM": "osmesa"}) == {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    assert gl_backend.problem({"MUJOCO_GL": "egl"}) is None
    assert gl_backend.problem({"MUJOCO_GL": "glfw", "DISPLAY": ":0"}) is None
    mismatch = gl_backend.problem({"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"})
    assert "PYOPENGL_PLATFORM=osmesa" in mismatch and "MUJOCO_GL=egl" in mismatch
    fake_libraries(monkeypatch, "EGL")
    missing = gl_backend.problem({"MUJOCO_GL": "osmesa"})
    assert "libosmesa6" in missing and "MUJOCO_GL=egl" in missing


@linux_only
def test_configure_sets_only_what_is_missing(monkeypatch):
    fake_libraries(monkeypatch, "EGL", "OSMesa")
    environ = {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    assert gl_backend.configure(environ) == {} and environ == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    environ = {}
    gl_backend.configure(environ)
    assert environ == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}


@linux_only
def test_workers_get_the_backend_this_process_chose(monkeypatch):
    """Where EGL is missing the parent renders with OSMesa, and so must its workers (not a fixed egl)."""
    for k in GL_VARS:
        monkeypatch.delenv(k, raising=False)
    fake_libraries(monkeypatch, "OSMesa")
    env = executors.worker_env(2)
    assert env["MUJOCO_GL"] == "osmesa" and env["PYOPENGL_PLATFORM"] == "osmesa"


def test_headless_environ_replaces_a_windowed_choice(monkeypatch):
    fake_libraries(monkeypatch, "EGL", "OSMesa")
    assert gl_backend.headless_environ({"MUJOCO_GL": "glfw"}) == {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    assert gl_backend.headless_environ({"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "glx"}) == {
        "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    fake_libraries(monkeypatch)
    with pytest.raises(gl_backend.GLBackendError, match="libegl1"):
        gl_backend.headless_environ({})


@pytest.mark.slow
@linux_only
def test_suite_runs_headless_when_the_caller_set_glfw(tmp_path):
    """conftest.py replaces a caller's MUJOCO_GL=glfw: MuJoCo's own Renderer (which takes MUJOCO_GL at
    import) renders in the suite with no display."""
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "tests/sim/test_render.py::test_two_pass_render_matches_mujoco_renderer"],
                       capture_output=True, text=True, cwd=REPO, env=plain_shell_env(MUJOCO_GL="glfw"), timeout=600)
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]


def test_found_library_is_loadable():
    """The real lookup: the backend this suite renders with has its library found by the same finder."""
    lib, _package = gl_backend.SYSTEM_LIBRARY[os.environ["MUJOCO_GL"]]
    name = gl_backend.find_gl_library(lib)
    assert name is not None and name.startswith(f"lib{lib}.so")
    assert gl_backend.find_gl_library("rotenv-no-such-library") is None
