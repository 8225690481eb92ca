"""Neighbour lists from the bins, in compressed form (offsets + ids).

Particle j is a neighbour of k iff j != k and ||x_k - x_j|| < h (strict). Candidates
are searched only in the bin of k and its adjacent bins (the adjacency table of
:func:`sphlab.grid.adjacency_table`). The neighbours of k are
``ids[offsets[k]:offsets[k + 1]]``, in ascending bin order and, inside a bin, ascending
id: the order depends only on the positions, never on the number of threads.

Because bins are numbered down each column (seed Eq. 1), the adjacent bins of one column
are consecutive numbers, so their particles form one contiguous run of the counting-sorted
array: the search scans at most three contiguous runs per particle.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from sphlab.grid import Grid, adjacency_table, bin_index, counting_sort


@njit(cache=True)
def _gather(src, order, out):
    for p in range(order.shape[0]):
        out[p] = src[order[p]]


@njit(parallel=True, cache=True)
def _count_neighbors(xs, ys, h2, bins, adj, n_adj, bin_start, bin_particles, counts):
    """counts[k] = number of neighbours of k (pass 1 of 2)."""
    for p in prange(xs.shape[0]):
        k = bin_particles[p]
        b = bins[k]
        xk = xs[p]
        yk = ys[p]
        c = 0
        a = 0
        na = n_adj[b]
        while a < na:
            lo = adj[b, a]
            hi = lo
            while a + 1 < na and adj[b, a + 1] == hi + 1:
                a += 1
                hi += 1
            a += 1
            for q in range(bin_start[lo], bin_start[hi + 1]):
                dx = xk - xs[q]
                dy = yk - ys[q]
                if dx * dx + dy * dy < h2 and q != p:
                    c += 1
        counts[k] = c


@njit(parallel=True, cache=True)
def _fill_neighbors(xs, ys, h2, bins, adj, n_adj, bin_start, bin_particles, offsets, ids):
    """ids[offsets[k]:offsets[k+1]] = neighbours of k (pass 2 of 2)."""
    for p in prange(xs.shape[0]):
        k = bin_particles[p]
        b = bins[k]
        xk = xs[p]
        yk = ys[p]
        w = offsets[k]
        a = 0
        na = n_adj[b]
        while a < na:
            lo = adj[b, a]
            hi = lo
            while a + 1 < na and adj[b, a + 1] == hi + 1:
                a += 1
                hi += 1
            a += 1
            for q in range(bin_start[lo], bin_start[hi + 1]):
                dx = xk - xs[q]
                dy = yk - ys[q]
                if dx * dx + dy * dy < h2 and q != p:
                    ids[w] = bin_particles[q]
                    w += 1


@njit(cache=True)
def _exclusive_cumsum(counts, offsets):
    offsets[0] = 0
    for k in range(counts.shape[0]):
        offsets[k + 1] = offsets[k] + counts[k]


class NeighborSearch:
    """Bins and neighbour lists for a fixed box and h; buffers reused step after step.

    ``update(x, y)`` rebuilds the bins (counting sort) and the neighbour lists and
    returns ``(offsets, ids)``; the adjacency table is built once, here.
    """

    def __init__(self, grid: Grid, h: float, n: int):
        self.grid = grid
        self.h = float(h)
        self.adj, self.n_adj = adjacency_table(grid)
        self.bins = np.empty(n, dtype=np.int64)
        self.bin_start = np.empty(grid.n_bins + 1, dtype=np.int64)
        self.bin_particles = np.empty(n, dtype=np.int64)
        self.xs = np.empty(n)
        self.ys = np.empty(n)
        self.counts = np.empty(n, dtype=np.int64)
        self.offsets = np.empty(n + 1, dtype=np.int64)
        self.ids = np.empty(16 * max(n, 1), dtype=np.int64)

    def update(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid
        bin_index(x, y, g.xmin, g.ymax, g.dx, g.dy, g.nx, g.ny, self.bins)
        counting_sort(self.bins, g.n_bins, self.bin_start, self.bin_particles)
        _gather(x, self.bin_particles, self.xs)
        _gather(y, self.bin_particles, self.ys)
        h2 = self.h * self.h
        args = (self.xs, self.ys, h2, self.bins, self.adj, self.n_adj, self.bin_start,
                self.bin_particles)
        _count_neighbors(*args, self.counts)
        _exclusive_cumsum(self.counts, self.offsets)
        total = int(self.offsets[-1])
        if total > self.ids.shape[0]:
            self.ids = np.empty(int(total * 1.5) + 1, dtype=np.int64)
        _fill_neighbors(*args, self.offsets, self.ids)
        return self.offsets, self.ids[:total]


def find_neighbors(x, y, grid: Grid, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (offsets, ids) of positions x, y (m) with the binned search."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    offsets, ids = NeighborSearch(grid, h, x.shape[0]).update(x, y)
    return offsets.copy(), ids.copy()


def brute_force_neighbors(x, y, h: float) -> list[np.ndarray]:
    """Reference: for each k, the sorted ids j != k with ||x_k - x_j|| < h (all pairs)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    r2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    close = r2 < h * h
    np.fill_diagonal(close, False)
    return [np.flatnonzero(row) for row in close]
