"""Pure metric functions (DESIGN section 5)."""
