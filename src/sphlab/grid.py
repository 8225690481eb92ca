"""Spatial hashing of particles into bins (seed Eq. 1).

The box [xmin, xmax] x [ymin, ymax] is cut into N_X columns and N_Y rows of bins,

    N_X = max(1, floor((xmax - xmin) / h)),   dx = (xmax - xmin) / N_X >= h,

and likewise N_Y, dy. The 1-based bin number of a position is (seed Eq. 1)

    binNum = (ceil((x - xmin) / dx) - 1) * N_Y + ceil((ymax - y) / dy),

so bins run down each column from the top, column by column; both ceil terms are
clamped to [1, N_X] and [1, N_Y], so a particle exactly on a wall belongs to the edge bin.
Internally bins are 0-based (``binNum - 1``). Because dx, dy >= h, every neighbour of a
particle (distance < h) lies in its own bin or one of the (at most 8) adjacent bins.

Bins hold the ids of their particles through a counting sort rebuilt every step:
``bin_start[b] : bin_start[b + 1]`` indexes ``bin_particles``. The adjacency table is
computed once at set-up.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange


class Grid(NamedTuple):
    """Bin layout of a box (all lengths in m)."""

    xmin: float
    ymax: float
    dx: float
    dy: float
    nx: int
    ny: int

    @property
    def n_bins(self) -> int:
        return self.nx * self.ny


# The largest grid a run may use: the counting sort's bin starts take 8 bytes a bin.
MAX_BINS = 50_000_000


def make_grid(xmin: float, xmax: float, ymin: float, ymax: float, h: float) -> Grid:
    """Bins of side >= h covering the box (seed Eq. 1)."""
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"empty box [{xmin}, {xmax}] x [{ymin}, {ymax}]")
    if not h > 0:
        raise ValueError(f"h = {h!r}; expected h > 0")
    nx = max(1, math.floor((xmax - xmin) / h))
    ny = max(1, math.floor((ymax - ymin) / h))
    return Grid(float(xmin), float(ymax), (xmax - xmin) / nx, (ymax - ymin) / ny, nx, ny)


@njit(cache=True)
def _bin_of(x, y, xmin, ymax, dx, dy, nx, ny):
    """0-based bin of one position: Eq. 1 minus one, ceil terms clamped to the box.

    A non-finite position (an empty particle slot) goes to the extra bin nx * ny, after
    all real bins, so a counting sort puts empty slots last.
    """
    if not (math.isfinite(x) and math.isfinite(y)):
        return nx * ny
    cx = math.ceil((x - xmin) / dx)
    cy = math.ceil((ymax - y) / dy)
    i = min(max(int(cx), 1), nx)
    j = min(max(int(cy), 1), ny)
    return (i - 1) * ny + (j - 1)


@njit(parallel=True, cache=True)
def bin_index(x, y, xmin, ymax, dx, dy, nx, ny, out):
    """Write the 0-based bin (Eq. 1 minus one) of each position (x[k], y[k]) into out[k]."""
    for k in prange(x.shape[0]):
        out[k] = _bin_of(x[k], y[k], xmin, ymax, dx, dy, nx, ny)


def bin_numbers(x, y, grid: Grid) -> np.ndarray:
    """The 1-based bin numbers of seed Eq. 1 for arrays of positions (m)."""
    x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)
    y = np.ascontiguousarray(y, dtype=np.float64).reshape(-1)
    out = np.empty(x.shape[0], dtype=np.int64)
    bin_index(x, y, grid.xmin, grid.ymax, grid.dx, grid.dy, grid.nx, grid.ny, out)
    if np.any(out == grid.n_bins):
        raise ValueError("bin_numbers: positions must be finite")
    return out + 1


def adjacency_table(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Adjacent bins of every bin (itself included), computed once at set-up.

    Returns ``(adj, n_adj)``: ``adj[b, :n_adj[b]]`` are the 0-based bins touching bin b
    (including b), in ascending order; unused slots hold -1.
    """
    adj = np.full((grid.n_bins, 9), -1, dtype=np.int64)
    n_adj = np.zeros(grid.n_bins, dtype=np.int64)
    _fill_adjacency(grid.nx, grid.ny, adj, n_adj)
    return adj, n_adj


@njit(cache=True)
def _fill_adjacency(nx, ny, adj, n_adj):
    for i in range(nx):
        for j in range(ny):
            b = i * ny + j
            c = 0
            for di in range(-1, 2):  # ascending bin numbers: columns outer, rows inner
                for dj in range(-1, 2):
                    ii = i + di
                    jj = j + dj
                    if 0 <= ii < nx and 0 <= jj < ny:
                        adj[b, c] = ii * ny + jj
                        c += 1
            n_adj[b] = c


@njit(cache=True)
def counting_sort(bins, n_bins, bin_start, bin_particles):
    """Stable counting sort of particles by bin.

    bins: (N,) 0-based bin of each particle. Fills bin_start (n_bins + 1,) and
    bin_particles (N,) so that the ids in bin b, ascending, are
    bin_particles[bin_start[b]:bin_start[b + 1]].
    """
    bin_start[:] = 0
    for k in range(bins.shape[0]):
        bin_start[bins[k] + 1] += 1
    for b in range(n_bins):
        bin_start[b + 1] += bin_start[b]
    # bin_start[b + 1] now holds the end of bin b. Filling from the last particle
    # backwards moves it to the start of bin b and keeps ids ascending within a bin.
    for k in range(bins.shape[0] - 1, -1, -1):
        b = bins[k]
        bin_start[b + 1] -= 1
        bin_particles[bin_start[b + 1]] = k
    for b in range(n_bins):
        bin_start[b] = bin_start[b + 1]
    bin_start[n_bins] = bins.shape[0]
