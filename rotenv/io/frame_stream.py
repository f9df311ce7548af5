"""A frame folder written from a stream of frames read once (a long recording never sits in memory), for the
importers that read one frame at a time (plain RGB-D folders, RealSense recordings)."""
from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

from rotenv.io.frames import FrameData, FrameFolderError, write_frame_folder


def write_frame_stream(root: str | Path, frames: Iterator[FrameData], empty: str, **kwargs) -> tuple[Path, int]:
    """:func:`write_frame_folder` of a stream read once (a long recording never sits in memory): the index path
    and the number of frames written; ``FrameFolderError(empty)`` before anything is written when it yields none."""
    first = next(frames, None)
    if first is None:
        raise FrameFolderError(empty)
    n = 0

    def counted():
        nonlocal n
        for fr in itertools.chain([first], frames):
            n += 1
            yield fr

    return write_frame_folder(root, counted(), **kwargs), n


__all__ = ["write_frame_stream"]
