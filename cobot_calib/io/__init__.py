"""Readers and writers (the imperative shell's edges)."""
