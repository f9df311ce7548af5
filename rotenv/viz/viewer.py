"""``rotenv view RUN``: open a sweep's rerun recording in the rerun viewer (a process of its own)."""
from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, MutableMapping
from pathlib import Path

from rotenv.errors import InvalidOutputError, RotenvInputError
from rotenv.sim.gl_backend import has_display
from rotenv.viz.rerun_log import import_rerun

#: the recording a sweep writes into its folder by default
RECORDING_NAME = "recording.rrd"


class NoDisplayError(RotenvInputError):
    """The viewer is a window: there is no display to open it on."""


def find_recording(run: str | Path) -> Path:
    """The ``.rrd`` of ``run``: the file itself, or a sweep folder's ``recording.rrd`` (else its one ``.rrd``)."""
    p = Path(run)
    if p.is_file():
        if p.suffix != ".rrd":
            raise InvalidOutputError(f"{p} is not a rerun recording (.rrd); give a sweep folder or an .rrd file")
        return p
    if not p.is_dir():
        raise InvalidOutputError(f"{p} does not exist; give a sweep folder written with --rerun, or an .rrd file")
    if (p / RECORDING_NAME).is_file():
        return p / RECORDING_NAME
    found = sorted(p.glob("*.rrd"))
    if len(found) == 1:
        return found[0]
    what = f"several ({', '.join(f.name for f in found)}): name one" if found else \
        "none: run the sweep with --rerun FILE.rrd (rotenv sweep --rerun RUN/recording.rrd)"
    raise InvalidOutputError(f"{p} holds no single rerun recording (.rrd) — {what}")


def open_viewer(path: Path, environ: MutableMapping[str, str] | None = None,
                popen: Callable = subprocess.Popen):
    """Start the rerun viewer on ``path`` (``python -m rerun FILE``) and return its process; a
    :class:`NoDisplayError` where there is no display to show it on."""
    environ = os.environ if environ is None else environ
    import_rerun("rotenv view")
    if not has_display(environ):
        raise NoDisplayError(f"no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the rerun viewer cannot "
                             f"open; copy {path} to a machine with a display and run `rerun {path.name}` there, or "
                             f"serve it to a browser with `rerun --web-viewer {path}`")
    return popen([sys.executable, "-m", "rerun", str(path)])


__all__ = ["NoDisplayError", "RECORDING_NAME", "find_recording", "open_viewer"]
