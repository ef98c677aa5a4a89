"""Simulation loops (block 7)."""
