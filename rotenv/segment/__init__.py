"""Geometry-only scene segmentation: supporting planes and the objects that stand on them."""
