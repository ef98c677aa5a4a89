"""Closest pair and contacts among N robots, for both simulation loops (any dimension).

A contact is a pair whose centres are strictly closer than ``contact`` (2 r). Up to
``DENSE`` robots all pairs are computed at once; beyond, a k-d tree keeps the cost linear in N.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["DENSE", "pair_distances", "pair_distances_over"]

DENSE = 64  # up to this many robots all pairs are cheaper than building a k-d tree


def pair_distances(positions: np.ndarray, contact: float) -> tuple[float, np.ndarray]:
    """(smallest centre distance, the pairs (P, 2) i < j closer than ``contact``) among N points."""
    n = len(positions)
    if n < 2:
        return np.inf, np.empty((0, 2), dtype=int)
    if n <= DENSE:
        rows, cols = np.triu_indices(n, 1)
        diff = positions[rows] - positions[cols]
        distance = np.sqrt(np.einsum("pk,pk->p", diff, diff))
        close = distance < contact
        return float(distance.min()), np.column_stack([rows[close], cols[close]])
    tree = cKDTree(positions)
    distance, _ = tree.query(positions, k=2)
    close = tree.query_pairs(np.nextafter(contact, 0.0), output_type="ndarray")  # strictly closer
    return float(distance[:, 1].min()), close


def pair_distances_over(steps: np.ndarray, contact: float) -> tuple[float, np.ndarray]:
    """:func:`pair_distances` over many instants at once: positions (S, N, d) -> (smallest
    distance over all, the pairs closer than ``contact`` at any instant)."""
    n = steps.shape[1]
    if n < 2 or n > DENSE:
        found = [pair_distances(p, contact) for p in steps]
        pairs = [p for _, p in found if len(p)]
        return min((d for d, _ in found), default=np.inf), (np.unique(np.concatenate(pairs), axis=0) if pairs
                                                          else np.empty((0, 2), dtype=int))
    rows, cols = np.triu_indices(n, 1)
    diff = steps[:, rows] - steps[:, cols]
    distance = np.sqrt(np.einsum("spk,spk->sp", diff, diff))
    close = np.any(distance < contact, axis=0)
    return float(distance.min()), np.column_stack([rows[close], cols[close]])
