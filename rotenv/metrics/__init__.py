"""Pure metric functions (docs/metrics.md)."""
