"""Commands: library functions behind each CLI verb (no argv parsing, no printing)."""
