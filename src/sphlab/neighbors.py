"""Neighbour lists from the bins, in compressed form (offsets + ids).

Particle j is a neighbour of k iff j != k and ||x_k - x_j|| < h (strict). Candidates
are searched only in the bin of k and its adjacent bins (the adjacency table of
:func:`sphlab.grid.adjacency_table`, computed once).

Because bins are numbered down each column (seed Eq. 1), the adjacent bins in one column
are consecutive numbers, so after the counting sort their particles form one contiguous
run: each bin's neighbourhood is at most three runs (``column_runs``, also computed once).

The simulation keeps its particle arrays in bin order (:meth:`NeighborSearch.sort`
returns the permutation; the caller applies it); :meth:`NeighborSearch.build` then scans
contiguous memory, in one pass (into padded per-particle slots, then compacted). The
neighbours of k are ``ids[offsets[k]:offsets[k + 1]]`` in the order
of the (bin-sorted) arrays: that order depends only on the positions and the previous
order, never on the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from sphlab.grid import Grid, adjacency_table, bin_index, counting_sort


def column_runs(adj: np.ndarray, n_adj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge each bin's ascending adjacent bins into runs of consecutive numbers.

    Returns (runs, n_runs): bins runs[b, r, 0] .. runs[b, r, 1] (inclusive), r < n_runs[b].
    """
    n_bins = adj.shape[0]
    runs = np.full((n_bins, 9, 2), -1, dtype=np.int64)
    n_runs = np.zeros(n_bins, dtype=np.int64)
    _merge_runs(adj, n_adj, runs, n_runs)
    return runs, n_runs


@njit(cache=True)
def _merge_runs(adj, n_adj, runs, n_runs):
    for b in range(adj.shape[0]):
        r = -1
        for a in range(n_adj[b]):
            c = adj[b, a]
            if r >= 0 and c == runs[b, r, 1] + 1:
                runs[b, r, 1] = c
            else:
                r += 1
                runs[b, r, 0] = c
                runs[b, r, 1] = c
        n_runs[b] = r + 1


@njit(parallel=True, cache=True)
def _collect_neighbors(x, y, h2, bins, runs, n_runs, bin_start, cap, slots, counts):
    """One pass over the candidates (arrays in bin order): the neighbours of k go to
    slots[k*cap : k*cap + cap]; counts[k] is their number. The row is exact only when
    counts[k] < cap (the last slot doubles as the write target of misses); otherwise the
    caller grows cap and calls again."""
    for k in prange(x.shape[0]):
        b = bins[k]
        xk = x[k]
        yk = y[k]
        base = k * cap
        last = cap - 1
        c = 0
        for r in range(n_runs[b]):
            for j in range(bin_start[runs[b, r, 0]], bin_start[runs[b, r, 1] + 1]):
                dx = xk - x[j]
                dy = yk - y[j]
                # branch-free: always write, advance only on a hit (a miss is overwritten)
                slots[base + min(c, last)] = j
                c += (dx * dx + dy * dy < h2) & (j != k)
        counts[k] = c


@njit(parallel=True, cache=True)
def _compact(slots, cap, offsets, ids):
    """Copy the padded slots into the compressed lists ids[offsets[k]:offsets[k+1]]."""
    for k in prange(offsets.shape[0] - 1):
        base = k * cap
        o = offsets[k]
        for c in range(offsets[k + 1] - o):
            ids[o + c] = slots[base + c]


@njit(cache=True)
def _exclusive_cumsum(counts, offsets):
    offsets[0] = 0
    for k in range(counts.shape[0]):
        offsets[k + 1] = offsets[k] + counts[k]


@njit(parallel=True, cache=True)
def take(src, order, out):
    """out[i] = src[order[i]] in parallel (a permutation gather)."""
    for p in prange(order.shape[0]):
        out[p] = src[order[p]]


class NeighborSearch:
    """Bins and neighbour lists for a fixed box and h; buffers reused step after step.

    Per step: ``order = sort(x, y)`` (bins by Eq. 1 + counting sort), the caller
    reorders its arrays with ``order``, then ``offsets, ids = build(x, y)`` on the
    reordered arrays. The adjacency table and its column runs are built once, here.
    """

    def __init__(self, grid: Grid, h: float, n: int):
        tol = 1 + 1e-12  # dx = L / floor(L / h) >= h up to rounding; a single bin needs none
        if (grid.nx > 1 and h > grid.dx * tol) or (grid.ny > 1 and h > grid.dy * tol):
            raise ValueError(f"bins of {grid.dx} x {grid.dy} are smaller than h = {h}")
        self.grid = grid
        self.h = float(h)
        self.adj, self.n_adj = adjacency_table(grid)
        self.runs, self.n_runs = column_runs(self.adj, self.n_adj)
        self.bins = np.empty(n, dtype=np.int64)
        self.bin_start = np.empty(grid.n_bins + 2, dtype=np.int64)  # + the 'nowhere' bin
        self.order = np.empty(n, dtype=np.int64)
        self.sorted_bins = np.empty(n, dtype=np.int64)
        self.counts = np.empty(n, dtype=np.int64)
        self.offsets = np.empty(n + 1, dtype=np.int64)
        self.ids = np.empty(8 * max(n, 1), dtype=np.int32)
        self.max_count = 0
        self.n_finite = n
        self.cap = 16  # slots per particle in the one-pass search; grows when needed
        self.slots = np.empty(n * self.cap, dtype=np.int32)

    def sort(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bin the positions and return the permutation that puts them in bin order."""
        g = self.grid
        bin_index(x, y, g.xmin, g.ymax, g.dx, g.dy, g.nx, g.ny, self.bins)
        counting_sort(self.bins, g.n_bins + 1, self.bin_start, self.order)
        take(self.bins, self.order, self.sorted_bins)
        self.n_finite = int(self.bin_start[g.n_bins])
        return self.order

    def build(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Neighbour lists of positions already in the order returned by :meth:`sort`.

        Only the first n_finite entries (the particles with finite positions) are searched;
        x and y may be that prefix or the whole arrays.
        """
        h2 = self.h * self.h
        n = min(x.shape[0], self.n_finite)
        x, y = x[:n], y[:n]
        while True:
            _collect_neighbors(x, y, h2, self.sorted_bins[:n], self.runs, self.n_runs,
                               self.bin_start, self.cap, self.slots, self.counts[:n])
            most = int(self.counts[:n].max()) if n else 0
            self.max_count = most
            # a full row (count == cap) is not trustworthy: once c reaches cap - 1 every later
            # candidate is written to the last slot, so a row is exact only if count < cap
            if most < self.cap:
                break
            self.cap = most + most // 4 + 2
            self.slots = np.empty(self.counts.shape[0] * self.cap, dtype=np.int32)
        _exclusive_cumsum(self.counts[:n], self.offsets[: n + 1])
        total = int(self.offsets[n])
        if total > self.ids.shape[0]:
            self.ids = np.empty(int(total * 1.25) + 1, dtype=np.int32)
        _compact(self.slots, self.cap, self.offsets[: n + 1], self.ids)
        return self.offsets[: n + 1], self.ids[:total]


def find_neighbors(x, y, grid: Grid, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (offsets, ids) of positions x, y (m) in their given order.

    Same binned search as the simulation, mapped back to the caller's particle ids:
    the neighbours of k are ids[offsets[k]:offsets[k + 1]].
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    n = x.shape[0]
    search = NeighborSearch(grid, h, n)
    order = search.sort(x, y).copy()
    s_off, s_ids = search.build(x[order], y[order])
    counts = np.empty(n, dtype=np.int64)
    counts[order] = np.diff(s_off)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    ids = np.empty(int(offsets[-1]), dtype=np.int64)
    for p in range(n):
        k = order[p]
        ids[offsets[k]: offsets[k + 1]] = order[s_ids[s_off[p]: s_off[p + 1]]]
    return offsets, ids


def brute_force_neighbors(x, y, h: float) -> list[np.ndarray]:
    """Reference: for each k, the sorted ids j != k with ||x_k - x_j|| < h (all pairs)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    r2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    close = r2 < h * h
    np.fill_diagonal(close, False)
    return [np.flatnonzero(row) for row in close]
