"""Experiments: running scenarios, metrics, results, sweeps (block 8)."""
