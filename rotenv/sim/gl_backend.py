"""Which OpenGL backend MuJoCo renders rotenv's images with: headless by itself where there is no display.

MuJoCo picks its backend from ``MUJOCO_GL`` once, when ``mujoco`` is first imported (its
``rendering/classic/gl_context.py``); unset, on Linux that is GLFW, which needs a display. rotenv renders
offscreen only, so where ``MUJOCO_GL`` is unset and there is no display (``DISPLAY`` and ``WAYLAND_DISPLAY``
unset) :func:`configure` sets ``MUJOCO_GL`` and ``PYOPENGL_PLATFORM`` (mujoco's ``egl`` and ``osmesa``
modules refuse a PyOpenGL platform other than their own) to the first headless backend whose library
loads: EGL, then OSMesa. A ``MUJOCO_GL`` the user set is kept.

When it runs: ``import rotenv`` calls :func:`configure` before any rotenv module imports MuJoCo, so the
library, the CLI, spawned sweep workers and vector-env subprocesses (which import rotenv, and inherit the
variables) all get it. :func:`create_gl_context` (used by ``rotenv.sim.render``) creates the context for
the backend in effect, also when ``mujoco`` was imported before rotenv, and where that cannot work raises
:class:`GLBackendError` saying what is wrong and what to set or install.

Nothing here imports MuJoCo or PyOpenGL at module level.
"""
from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import MutableMapping

from rotenv.errors import RotenvInputError

#: headless backends, in the order rotenv tries them
HEADLESS = ("egl", "osmesa")
#: backend -> (the library PyOpenGL loads for it, as ``lib<name>.so``; the Debian package that ships it)
SYSTEM_LIBRARY = {"egl": ("EGL", "libegl1"), "osmesa": ("OSMesa", "libosmesa6")}
#: MUJOCO_GL values that mean "no context from MuJoCo's Python side: the caller makes one current"
DISABLED = ("disable", "disabled", "off", "false", "0")
#: MUJOCO_GL values that open a (hidden) window through GLFW: on Linux they need a display
WINDOWED = ("glfw", "glx", "enable", "enabled", "on", "true", "1")


class GLBackendError(RotenvInputError):
    """The OpenGL backend in effect cannot render here; the message says why and what to set or install.
    (A set-up problem the user fixes, reported like bad input: one line, no traceback, in the CLI.)"""


def has_display(environ: MutableMapping[str, str] | None = None) -> bool:
    """True unless this is Linux with neither ``DISPLAY`` nor ``WAYLAND_DISPLAY`` set (macOS and Windows
    render offscreen through their own backends, CGL and WGL)."""
    env = os.environ if environ is None else environ
    if not sys.platform.startswith("linux"):
        return True
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def find_gl_library(name: str) -> str | None:
    """The file name under which the dynamic linker loads ``lib<name>.so`` (tried as PyOpenGL tries it:
    unversioned, then ``.so.9`` down to ``.so.0``), or None where none loads."""
    for filename in (f"lib{name}.so", *(f"lib{name}.so.{i}" for i in range(9, -1, -1))):
        try:
            ctypes.CDLL(filename)
        except OSError:
            continue
        return filename
    return None


def available_headless(candidates: tuple[str, ...] = HEADLESS) -> str | None:
    """The first of ``candidates`` whose system library loads, or None."""
    for backend in candidates:
        if find_gl_library(SYSTEM_LIBRARY[backend][0]) is not None:
            return backend
    return None


def _get(environ: MutableMapping[str, str], key: str) -> str:
    return environ.get(key, "").strip().lower()


def choose(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """The variables :func:`configure` adds to ``environ`` (none when nothing needs choosing): a set
    ``MUJOCO_GL`` is kept (and a headless one gets its matching ``PYOPENGL_PLATFORM``); an unset one with
    no display becomes the first headless backend that loads (only the one ``PYOPENGL_PLATFORM`` names, if
    the user set that to ``egl`` or ``osmesa``)."""
    env = os.environ if environ is None else environ
    gl, platform = _get(env, "MUJOCO_GL"), _get(env, "PYOPENGL_PLATFORM")
    if gl:
        return {"PYOPENGL_PLATFORM": gl} if gl in HEADLESS and not platform else {}
    if has_display(env):
        return {}
    if platform and platform not in HEADLESS:
        return {}  # the user's PyOpenGL platform rules out both; create_gl_context explains
    backend = available_headless((platform,) if platform else HEADLESS)
    return {} if backend is None else {"MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}


def configure(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Add :func:`choose`'s variables to ``environ`` (default ``os.environ``); returns what was added.
    Must run before ``mujoco`` is imported to reach MuJoCo's own ``gl_context`` (``import rotenv`` does)."""
    env = os.environ if environ is None else environ
    added = choose(env)
    env.update(added)
    return added


def gl_environ() -> dict[str, str]:
    """The GL variables in effect in this process (after :func:`configure`), for worker processes."""
    configure()
    return {k: os.environ[k] for k in ("MUJOCO_GL", "PYOPENGL_PLATFORM") if os.environ.get(k)}


def headless_environ(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """``MUJOCO_GL`` and ``PYOPENGL_PLATFORM`` for headless rendering whatever ``environ`` holds (a test
    suite's set-up): its own ``MUJOCO_GL`` if that is a headless backend whose library loads, else the
    first that loads. Raises :class:`GLBackendError` naming the packages where none does."""
    env = os.environ if environ is None else environ
    gl = _get(env, "MUJOCO_GL")
    backend = available_headless((gl,) if gl in HEADLESS else ()) or available_headless()
    if backend is None:
        raise GLBackendError(f"headless rendering needs EGL or OSMesa, and neither library loads: {_install_hint()}")
    return {"MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}


def _install_hint() -> str:
    return ("install one as root: apt-get install libegl1 (EGL) or apt-get install libosmesa6 (OSMesa), "
            "on Debian/Ubuntu")


def _headless_instead() -> str:
    """What to set for headless rendering, naming the backend that loads here if one does."""
    found = available_headless()
    if found is not None:
        return f"set MUJOCO_GL={found} (its library loads here) for headless rendering"
    return (f"for headless rendering {_install_hint()}, then set MUJOCO_GL=egl or MUJOCO_GL=osmesa")


def problem(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Why the GL backend in ``environ`` cannot render here, and what to do instead; None if nothing is
    visibly wrong (the context may still fail to start: :func:`create_gl_context` reports that too)."""
    env = os.environ if environ is None else environ
    gl, platform = _get(env, "MUJOCO_GL"), _get(env, "PYOPENGL_PLATFORM")
    no_display = "there is no display (DISPLAY and WAYLAND_DISPLAY are unset)"
    if gl in DISABLED:
        return None
    if gl in HEADLESS:
        lib, package = SYSTEM_LIBRARY[gl]
        if platform and platform != gl:
            return (f"MUJOCO_GL={gl} needs PYOPENGL_PLATFORM={gl} or unset, but PYOPENGL_PLATFORM={platform}; "
                    f"unset PYOPENGL_PLATFORM or set it to {gl}")
        if find_gl_library(lib) is None:
            other = next(b for b in HEADLESS if b != gl)
            instead = (f"or set MUJOCO_GL={other} (its library loads here)" if available_headless((other,))
                       else f"or install {SYSTEM_LIBRARY[other][1]} and set MUJOCO_GL={other}")
            return (f"MUJOCO_GL={gl} needs the system library lib{lib}.so, which does not load here: "
                    f"install it as root with apt-get install {package} (Debian/Ubuntu), {instead}")
        return None
    if has_display(env):
        return None
    if gl in WINDOWED:
        return f"MUJOCO_GL={gl} opens a window and {no_display}: {_headless_instead()}"
    if not gl:
        if platform and platform not in HEADLESS:
            return (f"{no_display} and PYOPENGL_PLATFORM={platform} rules out headless rendering: unset "
                    f"PYOPENGL_PLATFORM (rotenv then picks EGL or OSMesa) or set MUJOCO_GL=egl with "
                    f"PYOPENGL_PLATFORM=egl")
        if available_headless() is None:
            return (f"{no_display}, and neither headless OpenGL library loads (libEGL.so for EGL, libOSMesa.so "
                    f"for OSMesa): {_install_hint()}")
        return None  # configure() has not run since the environment changed: create_gl_context runs it
    return None  # another platform's value (cgl, wgl): MuJoCo checks it


def describe_failure(error: BaseException, environ: MutableMapping[str, str] | None = None) -> str:
    """One line for a GL context or ``MjrContext`` that failed to start under the backend in effect."""
    env = os.environ if environ is None else environ
    gl = _get(env, "MUJOCO_GL") or "(unset)"
    detail = " ".join(str(error).split()) or type(error).__name__
    if gl in HEADLESS:
        other = next(b for b in HEADLESS if b != gl)
        lib, package = SYSTEM_LIBRARY[gl]
        advice = (f"check that lib{lib}.so and its driver are installed (apt-get install {package}), or try "
                  f"MUJOCO_GL={other} (apt-get install {SYSTEM_LIBRARY[other][1]})")
    else:
        shown = env.get("WAYLAND_DISPLAY") or env.get("DISPLAY")
        advice = (f"if the display {shown} cannot be reached, " if shown else "") + _headless_instead()
    return f"MuJoCo could not start an OpenGL context with MUJOCO_GL={gl} ({detail}); {advice}"


def _context_class(gl: str):
    """MuJoCo's GL context class for ``gl``: the headless ones imported directly (so they work even when
    ``mujoco`` was imported before rotenv chose them), any other value through MuJoCo's own choice."""
    if gl == "egl":
        from mujoco.egl import GLContext
    elif gl == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco import gl_context

        GLContext = getattr(gl_context, "GLContext", None)
    return GLContext


def create_gl_context(width: int, height: int):
    """A GL context (current) for offscreen rendering up to ``width`` x ``height`` pixels with the backend
    in effect, or None where ``MUJOCO_GL`` disables MuJoCo's contexts (the caller has made one current).
    Raises :class:`GLBackendError` where the backend cannot work here."""
    configure()  # the environment may have changed since rotenv was imported
    gl = _get(os.environ, "MUJOCO_GL")
    if gl in DISABLED:
        return None
    why = problem()
    if why is not None:
        raise GLBackendError(why)
    try:
        cls = _context_class(gl)
        if cls is None:
            return None
        ctx = cls(width, height)
        if gl not in HEADLESS and not getattr(ctx, "_context", True):  # GLFW: no window, and no exception
            raise RuntimeError("GLFW could not create a window")
        ctx.make_current()
    except GLBackendError:
        raise
    except Exception as e:  # ImportError, RuntimeError, PyOpenGL errors: all mean "this backend fails here"
        raise GLBackendError(describe_failure(e)) from e
    return ctx
