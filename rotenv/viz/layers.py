"""The layers every picture and scene file of a view shows, with one colour and one legend text each (the 2D
overlay, the GLB scene, the third-person picture and the rerun recording use the same)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Layer:
    """``name``: the node/entity prefix; ``rgb``: 0..255; ``label``: the legend text."""

    name: str
    rgb: tuple[int, int, int]
    label: str


REFERENCE = Layer("reference", (40, 220, 60), "reference layout carried into this view")
CURRENT = Layer("recon", (235, 50, 40), "this view's layout")
INVALID = Layer("invalid", (150, 150, 150), "layout of an object not valid for the pair")
GAR = Layer("gar", (60, 120, 255), "GAR-refined layout")
TRUTH = Layer("truth", (230, 230, 230), "true object")
#: the layouts drawn as placed meshes (or boxes in 2D), in drawing order
LAYOUT_LAYERS = (REFERENCE, GAR, CURRENT)

__all__ = ["CURRENT", "GAR", "INVALID", "LAYOUT_LAYERS", "Layer", "REFERENCE", "TRUTH"]
