"""Closest pair and contacts among N robots, for both simulation loops (any dimension).

A contact is a pair whose centres are strictly closer than ``contact`` (2 r). The loops hand
over the positions at every integration step of one or more sample intervals (blocks); each
block's closest distance is the per-sample value both traces keep, and each pair's first
contact time is logged. For a few robots every pair is checked at every step. Beyond, exactly
and in time linear in N at fixed density: every robot's distance from its last position over
the steps (its reach) bounds how much closer any pair can have come, and one pair's distance at
each block's end bounds every block's closest, so only the pairs whose lower bound can beat that
(or reach contact) are checked at every step. The last positions' pair distances are computed
at once up to ``DENSE`` robots; beyond, a k-d tree finds the pairs within the bound. Up to
``COMPILED`` robots in 2 or 3 dimensions the same check runs as compiled C
(``contacts_driver.c``, the same bits: tests/test_sim.py), where there is a C compiler.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from curvetrack.codegen import CompileError, compile_library
from curvetrack.starts import all_pairs

__all__ = ["COMPILED", "DENSE", "DIRECT", "ContactLog", "ObstacleLog", "block_closest"]

COMPILED = 256  # up to this many robots the compiled check (every pair's bound measured at once)

DENSE = 64  # up to this many robots all pairs are cheaper than building a k-d tree
DIRECT = 20000  # up to this many pair-steps per call every pair is checked at every step directly
_MARGIN = 1e-9  # m: bounds widened by this so that round-off never drops a pair that matters


def _distances(flat: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """|p_i - p_j| of the pairs (rows, cols) at every step: flat (T, N, d) -> (T, P)."""
    diff = np.take(flat, rows, axis=1) - np.take(flat, cols, axis=1)
    return np.sqrt(np.einsum("tpk,tpk->tp", diff, diff))


def _reach(flat: np.ndarray, last: np.ndarray) -> np.ndarray:
    """An upper bound of each robot's distance from its ``last`` position over the steps of
    ``flat`` (T, N, d): to the farthest corner of the box its positions span (N,)."""
    far = np.maximum(flat.max(axis=0) - last, last - flat.min(axis=0))
    return np.sqrt(np.einsum("nk,nk->n", far, far))


def _candidates(flat: np.ndarray, ends: np.ndarray, contact: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (rows, cols) that may be some block's closest or in contact at some step, of
    positions ``flat`` (T, N, d) whose blocks end at the step indices ``ends``."""
    n = flat.shape[1]
    last = flat[-1]
    reach = _reach(flat, last)
    if n <= DENSE:
        from scipy.spatial.distance import pdist  # in the pairs' order (i < j, by i then j)

        rows, cols = all_pairs(n)
        distance = pdist(last)
        best = int(np.argmin(distance))
        # Every block's closest is at most this pair's distance at that block's end.
        bound = _distances(flat[ends], rows[best : best + 1], cols[best : best + 1]).max()
        lower = distance - reach[rows] - reach[cols]
        keep = (lower <= bound + _MARGIN) | (lower < contact + _MARGIN)
        return rows[keep], cols[keep]
    from scipy.spatial import cKDTree  # imported where it is needed (beyond DENSE robots)

    tree = cKDTree(last)
    distance, neighbour = tree.query(last, k=2)
    best = int(np.argmin(distance[:, 1]))
    pair = (np.array([best]), np.array([neighbour[best, 1]]))
    bound = _distances(flat[ends], *pair).max()
    found = tree.query_pairs(max(bound, contact) + 2 * reach.max() + _MARGIN, output_type="ndarray")
    return found[:, 0], found[:, 1]


_DRIVER = Path(__file__).with_name("contacts_driver.c")
_LIBRARY: dict = {}  # "library": the compiled check, or None where it cannot be built


def _library():
    if "library" not in _LIBRARY:
        try:
            library = ctypes.CDLL(str(compile_library("contacts", [], (_DRIVER,))))
        except CompileError:  # no C compiler: the arrays
            library = None
        else:
            library.ct_block_closest.restype = ctypes.c_longlong
            library.ct_block_closest.argtypes = ([ctypes.c_int] * 5 + [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]
                                                 + [ctypes.c_void_p] * 3 + [ctypes.c_longlong])
        _LIBRARY["library"] = library
    return _LIBRARY["library"]


def _compiled_closest(positions: np.ndarray, contact: float, compiled: bool):
    """:func:`block_closest` by the compiled check, or None (not built, or a position not finite)."""
    blocks, steps, n, dim = positions.shape
    library = _library() if compiled and dim in (2, 3) and n <= COMPILED else None
    if library is None:
        return None
    by_robot = positions.transpose(0, 2, 1, 3)  # (B, N, S, 3): as the cascade's engine records them
    if dim == 3 and positions.dtype == float and by_robot.flags.c_contiguous:
        flat, layout = by_robot, 1
    else:
        flat, layout = np.ascontiguousarray(positions, dtype=float), 0
    closest = np.empty(blocks)
    cap = 16
    while True:
        pairs, first = np.empty((cap, 2), dtype=np.int64), np.empty(cap, dtype=np.int64)
        found = library.ct_block_closest(blocks, steps, n, dim, layout, flat.ctypes.data, float(contact), _MARGIN,
                                         closest.ctypes.data, pairs.ctypes.data, first.ctypes.data, cap)
        if found == -1:
            raise MemoryError("ct_block_closest: out of memory")
        if found < 0:
            return None
        if found <= cap:
            return closest, pairs[:found].astype(int, copy=False), first[:found].astype(int, copy=False)
        cap = int(found)


def block_closest(positions: np.ndarray, contact: float, compiled: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Over blocks of steps, positions (B, S, N, d): (closest centre distance per block (B,)
    (inf below two robots), the pairs (P, 2) i < j closer than ``contact`` at some step, and for
    each the flat index b S + s of the first step at which it was). ``compiled``: by the
    compiled check where it can run (the same result), else on arrays."""
    blocks, steps, n = positions.shape[:3]
    if n < 2 or blocks == 0:
        return np.full(blocks, np.inf), np.empty((0, 2), dtype=int), np.empty(0, dtype=int)
    done = _compiled_closest(positions, contact, compiled)
    if done is not None:
        return done
    flat = positions.reshape(blocks * steps, n, -1)
    if n * (n - 1) // 2 * blocks * steps <= DIRECT:  # few pairs: every pair at every step, at once
        rows, cols = all_pairs(n)
    else:
        rows, cols = _candidates(flat, np.arange(1, blocks + 1) * steps - 1, contact)
    distance = _distances(flat, rows, cols)  # (B S, C)
    touching = distance < contact
    closest = distance.reshape(blocks, -1).min(axis=1)
    if not touching.any():
        return closest, np.empty((0, 2), dtype=int), np.empty(0, dtype=int)
    hit = np.nonzero(touching.any(axis=0))[0]
    pairs = np.column_stack([rows[hit], cols[hit]]).astype(int)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    first = np.argmax(touching[:, hit], axis=0)
    return closest, pairs[order], first[order]


class _FirstContacts:
    """What both logs keep: each pair's first contact time, by the pair."""

    def __init__(self):
        self._first: dict[tuple[int, int], float] = {}

    def blocks(self, positions: np.ndarray, times: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def instant(self, positions: np.ndarray, t: float) -> float:
        """Log one instant, positions (N, d); returns its closest distance."""
        return float(self.blocks(np.asarray(positions, dtype=float)[None, None], np.array([[t]]))[0])

    @property
    def pairs(self) -> list[tuple[int, int]]:
        """The pairs ever in contact, sorted: (i, j), i < j, of robots; (robot, obstacle)."""
        return sorted(self._first)

    @property
    def first_contact_s(self) -> dict[str, float]:
        """"i-j" (or "robot-obstacle") -> the time of the pair's first contact [s], sorted by pair."""
        return {f"{i}-{j}": self._first[(i, j)] for i, j in self.pairs}


class ContactLog(_FirstContacts):
    """Every pair that came closer than ``contact``, with the time it first did."""

    def __init__(self, contact: float):
        super().__init__()
        self.contact = contact
        _library()  # the compiled check built (or loaded) now, before a loop's first step

    def blocks(self, positions: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Log the steps of B sample intervals, positions (B, S, N, d) at ``times`` (B, S) [s];
        returns each interval's closest distance (B,)."""
        closest, pairs, first = block_closest(positions, self.contact)
        flat = np.asarray(times, dtype=float).ravel()
        for (i, j), index in zip(pairs.tolist(), first.tolist()):
            self._first.setdefault((i, j), float(flat[index]))
        return closest


class ObstacleLog(_FirstContacts):
    """Robot-obstacle contacts and clearances at every integration step: a robot of radius
    ``radius`` touches an obstacle when its centre is closer than ``radius`` to the obstacle's
    surface (inside counts: the signed distance is negative there). Keeps the closest approach
    per obstacle, per sample block, and each (robot, obstacle) pair's first contact time."""

    def __init__(self, obstacles, radius: float):
        super().__init__()
        self.obstacles, self.radius = obstacles, radius
        self.closest = np.full(len(obstacles), np.inf)  # (O,) [m], centre to surface

    def blocks(self, positions: np.ndarray, times: np.ndarray) -> np.ndarray:
        """Log the steps of B sample intervals, positions (B, S, N, dim) at ``times`` (B, S);
        returns each interval's closest centre-to-surface distance (B,) (inf without obstacles)."""
        blocks, steps, n = positions.shape[:3]
        out = np.full(blocks, np.inf)
        if not len(self.obstacles) or n == 0:
            return out
        flat_t = np.asarray(times, dtype=float).ravel()
        flat = positions.reshape(blocks * steps, n, -1)[..., : self.obstacles.dim]
        signed = self.obstacles.distances_at(flat, flat_t)  # (T, N, O), every step at once
        self.closest = np.minimum(self.closest, signed.min(axis=(0, 1)))
        touching = signed < self.radius  # (T, N, O)
        if touching.any():
            hit = np.nonzero(touching.any(axis=0))
            first = np.argmax(touching[:, hit[0], hit[1]], axis=0)
            for robot, obstacle, index in zip(hit[0].tolist(), hit[1].tolist(), first.tolist()):
                self._first.setdefault((robot, obstacle), float(flat_t[index]))
        return signed.reshape(blocks, steps * n * len(self.obstacles)).min(axis=1)
