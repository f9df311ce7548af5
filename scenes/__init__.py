"""Data package: scene definitions."""
