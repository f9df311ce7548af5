"""Adapters for external models (monocular depth, single-view reconstruction, pose stages) and their
clients; heavy imports happen inside each module, when its model is built."""
