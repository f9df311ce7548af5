"""Data package: robot MJCF models."""
