"""Closest pair and contacts among N robots, for both simulation loops (any dimension).

A contact is a pair whose centres are strictly closer than ``contact`` (2 r). The loops hand
over the positions at every integration step of a sample interval (a block); each block's
closest distance is the per-sample value both traces keep, and each pair's first contact time
is logged. Exact, and linear in N at fixed density: per block, every robot's displacement from
its last position bounds how much closer any pair can have been, so only the pairs whose lower
bound can beat the block's best (or reach contact) are checked at every step; up to ``DENSE``
robots the last positions' pair distances are computed at once, beyond a k-d tree finds them.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["DENSE", "ContactLog", "block_closest", "pair_distances"]

DENSE = 64  # up to this many robots all pairs are cheaper than building a k-d tree
_MARGIN = 1e-9  # m: bounds widened by this so that round-off never drops a pair that matters


def pair_distances(positions: np.ndarray, contact: float) -> tuple[float, np.ndarray]:
    """(smallest centre distance, the pairs (P, 2) i < j closer than ``contact``) among N points (N, d)."""
    closest, pairs, _ = block_closest(np.asarray(positions, dtype=float)[None, None], contact)
    return float(closest[0]), pairs


def _candidates(last: np.ndarray, reach: np.ndarray, contact: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (rows, cols, block) that may be the block's closest or in contact at some step.

    ``last`` (B, N, d) the positions at each block's last step, ``reach`` (B, N) how far each
    robot was from there at any step of the block."""
    blocks, n = last.shape[:2]
    if n <= DENSE:
        rows, cols = np.triu_indices(n, 1)
        diff = last[:, rows] - last[:, cols]
        distance = np.sqrt(np.einsum("bpk,bpk->bp", diff, diff))
        lower = distance - reach[:, rows] - reach[:, cols]
        best = distance.min(axis=1, keepdims=True)
        b, p = np.nonzero((lower <= best + _MARGIN) | (lower < contact + _MARGIN))
        return rows[p], cols[p], b
    found_rows, found_cols, found_blocks = [], [], []
    for b in range(blocks):
        tree = cKDTree(last[b])
        nearest = tree.query(last[b], k=2)[0][:, 1].min()
        radius = max(nearest, contact) + 2 * reach[b].max() + _MARGIN
        pairs = tree.query_pairs(radius, output_type="ndarray")
        found_rows.append(pairs[:, 0])
        found_cols.append(pairs[:, 1])
        found_blocks.append(np.full(len(pairs), b))
    return np.concatenate(found_rows), np.concatenate(found_cols), np.concatenate(found_blocks)


def block_closest(positions: np.ndarray, contact: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Over blocks of steps, positions (B, S, N, d): (closest centre distance per block (B,)
    (inf below two robots), the pairs (P, 2) i < j closer than ``contact`` at some step, and for
    each the flat index b S + s of the first step at which it was)."""
    blocks, steps, n = positions.shape[:3]
    closest = np.full(blocks, np.inf)
    if n < 2 or blocks == 0:
        return closest, np.empty((0, 2), dtype=int), np.empty(0, dtype=int)
    last = positions[:, -1]
    offset = positions - last[:, None]
    reach = np.sqrt(np.einsum("bsnk,bsnk->bsn", offset, offset)).max(axis=1)  # (B, N)
    rows, cols, b = _candidates(last, reach, contact)
    diff = positions[b, :, rows] - positions[b, :, cols]  # (C, S, d)
    distance = np.sqrt(np.einsum("csk,csk->cs", diff, diff))
    np.minimum.at(closest, b, distance.min(axis=1))
    touching = distance < contact
    hit = np.nonzero(touching.any(axis=1))[0]
    if len(hit) == 0:
        return closest, np.empty((0, 2), dtype=int), np.empty(0, dtype=int)
    first = b[hit] * steps + np.argmax(touching[hit], axis=1)
    pairs = np.column_stack([rows[hit], cols[hit]])
    order = np.lexsort((first, pairs[:, 1], pairs[:, 0]))  # per pair its earliest step first
    pairs, first = pairs[order], first[order]
    keep = np.ones(len(pairs), dtype=bool)
    keep[1:] = np.any(pairs[1:] != pairs[:-1], axis=1)
    return closest, pairs[keep], first[keep]


class ContactLog:
    """Every pair that came closer than ``contact``, with the time it first did."""

    def __init__(self, contact: float):
        self.contact = contact
        self._first: dict[tuple[int, int], float] = {}

    def blocks(self, positions: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Log the steps of B sample intervals, positions (B, S, N, d) at ``times`` (B, S) [s];
        returns each interval's closest distance (B,)."""
        closest, pairs, first = block_closest(positions, self.contact)
        flat = np.asarray(times, dtype=float).ravel()
        for (i, j), index in zip(pairs.tolist(), first.tolist()):
            self._first.setdefault((i, j), float(flat[index]))
        return closest

    def instant(self, positions: np.ndarray, t: float) -> float:
        """Log one instant, positions (N, d); returns its closest distance."""
        return float(self.blocks(np.asarray(positions, dtype=float)[None, None], np.array([[t]]))[0])

    @property
    def pairs(self) -> list[tuple[int, int]]:
        """The pairs i < j ever in contact, sorted."""
        return sorted(self._first)

    @property
    def first_contact_s(self) -> dict[str, float]:
        """"i-j" -> the time of the pair's first contact [s], sorted by pair."""
        return {f"{i}-{j}": self._first[(i, j)] for i, j in self.pairs}
