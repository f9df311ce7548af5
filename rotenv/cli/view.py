"""``rotenv view RUN``: open a sweep's rerun recording (``rotenv sweep --rerun``) in the rerun viewer."""
from __future__ import annotations

import argparse


def add_view_parser(sub) -> None:
    from rotenv.cli.args import HelpFormatter

    v = sub.add_parser("view", help="open a sweep's rerun recording (written with rotenv sweep --rerun FILE.rrd) in "
                       "the rerun viewer; needs pip install 'rotenv[rerun]' and a display",
                       formatter_class=HelpFormatter)
    v.add_argument("run", help="a sweep folder holding recording.rrd (or one .rrd), or an .rrd file")
    v.set_defaults(func=cmd_view)


def cmd_view(a: argparse.Namespace) -> int:
    from rotenv.viz.viewer import find_recording, open_viewer

    path = find_recording(a.run)
    proc = open_viewer(path)
    print(f"rotenv view: opened {path} in the rerun viewer (process {proc.pid})")
    return 0


__all__ = ["add_view_parser", "cmd_view"]
