"""Scorer backends, one file each: gl, cpu, reference."""
