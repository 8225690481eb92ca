"""Spatial hashing of particles into bins (seed Eq. 1).

The box [xmin, xmax] x [ymin, ymax] is cut into N_X columns and N_Y rows of bins,

    N_X = max(1, floor((xmax - xmin) / h)),   dx = (xmax - xmin) / N_X >= h,

and likewise N_Y, dy. The 1-based bin number of a position is (seed Eq. 1)

    binNum = (ceil((x - xmin) / dx) - 1) * N_Y + ceil((ymax - y) / dy),

so bins run down each column from the top, column by column; both ceil terms are
clamped to [1, N_X] and [1, N_Y], so a particle exactly on a wall belongs to the edge bin.
Internally bins are 0-based (``binNum - 1``). Because dx, dy >= h, every neighbour of a
particle (distance < h) lies in its own bin or one of the (at most 8) adjacent bins.

Bins hold the ids of their particles through a stable counting sort rebuilt every step:
``bin_start[b] : bin_start[b + 1]`` indexes ``bin_particles`` (:func:`counting_sort`,
over every bin). In a sparse box (many more bins than particles) a run sorts over a
table of the bins near its particles instead (:func:`table_sort`): for each column, the
row indices from one less than the smallest of that column and its two neighbours to two
more than the largest. The same order, and the same starts at every bin a neighbour
search reads, in O(N + N_X) whatever the number of empty bins.
:func:`adjacency_table` lists every bin's neighbours, for tests.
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


# The largest grid a run may use: the bin starts take 8 bytes a bin (every bin, or in a sparse
# box the table of bins near the particles, which reaches every bin only when they do).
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
    all real bins, so a sort by bin puts empty slots last.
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
def counting_sort(bins, n_bins, bin_start, bin_particles, sorted_bins):
    """Stable counting sort of particles by bin.

    bins: (N,) 0-based bin of each particle. Fills bin_start (n_bins + 2,; the last entry
    is work space), bin_particles (N,) and sorted_bins (N,) so that the ids in bin b,
    ascending, are bin_particles[bin_start[b]:bin_start[b + 1]], and sorted_bins[p] is the
    bin of bin_particles[p].
    """
    bin_start[: n_bins + 2] = 0
    for k in range(bins.shape[0]):
        bin_start[bins[k] + 2] += 1
    for b in range(1, n_bins + 1):
        bin_start[b + 1] += bin_start[b]
    # bin_start[b + 1] now holds the start of bin b. Filling from the first particle
    # forwards moves it to the end of bin b, i.e. the start of bin b + 1, and keeps ids
    # ascending within a bin.
    for k in range(bins.shape[0]):
        b = bins[k]
        p = bin_start[b + 1]
        bin_particles[p] = k
        sorted_bins[p] = b
        bin_start[b + 1] = p + 1


@njit(cache=True)
def column_and_row(b, ny, inv_ny):
    """(column, row) of 0-based bin b (b = column x ny + row): b // ny from the float
    reciprocal inv_ny = 1 / ny with one correction either way (exact for b < 2**32)."""
    col = np.int64(np.float64(b) * inv_ny)
    if col * ny > b:
        col -= 1
    elif (col + 1) * ny <= b:
        col += 1
    return col, b - col * ny


@njit(cache=True)
def table_sort(bins, nx, ny, rmin, rmax, base, keys, bin_start, order, sorted_bins):
    """Stable counting sort of the particles by bin over a table of the bins near them:
    the order of :func:`counting_sort` and the starts a neighbour search reads, in
    O(N + N_X) whatever the number of empty bins. Returns the table's size T (then
    bin_start[T] is the number of particles with a real bin), or -T if bin_start has
    fewer than T + 2 entries (then only rmin, rmax and base are written).

    Column c's table rows are lo_c .. hi_c: from one less than the smallest row index of the
    particles of columns c - 1 .. c + 1 to two more than the largest, clamped to 0 .. ny
    (row ny: the end of the column); none if the three columns are empty. Row r of column c
    is entry base[c] + r, entries rising with the bin; the 'nowhere' bin (bins[k] >= nx ny)
    is entry T. The sort counts the entries (keys[k], as :func:`counting_sort` counts bins),
    so bin_start[base[c] + r] is the number of particles in bins before (c, r): every start
    a search from an occupied bin (i, j) reads (rows j - 1 .. j + 2 of columns i - 1 ..
    i + 1, within the box) is in the table. order[p] is the particle at sorted position p,
    sorted_bins[p] its bin. rmin, rmax, base (nx,) and keys (N,) are work space (base is
    kept for the search).
    """
    n = bins.shape[0]
    n_bins = nx * ny
    inv_ny = 1.0 / ny
    rmin[:] = ny
    rmax[:] = -1
    # Particles come nearly in bin order (a run keeps its arrays sorted), so the passes
    # keep the current column's bins [first, first + ny) and compute a column only when a
    # bin leaves them (the 'nowhere' bin always does; after it, any bin does). The test
    # for it is the only branch of the hot loop.
    col = np.int64(-1)
    first = np.int64(-2) * ny
    lo = ny
    hi = np.int64(-1)
    for k in range(n):
        b = np.int64(bins[k])
        row = b - first
        if np.uint64(row) >= np.uint64(ny):
            if col >= 0:
                rmin[col] = min(rmin[col], lo)
                rmax[col] = max(rmax[col], hi)
            if b >= n_bins:
                col = -1
                first = np.int64(-2) * ny
                continue
            col, row = column_and_row(b, ny, inv_ny)
            first = col * ny
            lo = row
            hi = row
        lo = lo if lo < row else row
        hi = hi if hi > row else row
    if col >= 0:
        rmin[col] = min(rmin[col], lo)
        rmax[col] = max(rmax[col], hi)
    t = np.int64(0)
    for c in range(nx):
        lo = ny
        hi = -1
        for cc in range(max(c - 1, 0), min(c + 2, nx)):
            lo = min(lo, rmin[cc])
            hi = max(hi, rmax[cc])
        base[c] = t - max(lo - 1, 0)
        if hi >= 0:
            t += min(hi + 2, ny) - max(lo - 1, 0) + 1
    if t + 2 > bin_start.shape[0]:
        return -t
    bin_start[: t + 2] = 0
    first = np.int64(-2) * ny
    shift = np.int64(0)  # entry - bin in the current column
    for k in range(n):  # the keys, counted as they are made
        b = np.int64(bins[k])
        if np.uint64(b - first) >= np.uint64(ny):
            if b >= n_bins:
                first = np.int64(-2) * ny
                keys[k] = t
                bin_start[t + 1] += 1
                continue
            col, _ = column_and_row(b, ny, inv_ny)
            first = col * ny
            shift = base[col] - first
        key = b + shift
        keys[k] = key
        bin_start[key + 1] += 1
    for e in range(t + 1):
        bin_start[e + 1] += bin_start[e]
    # bin_start[e + 1] now holds the end of entry e. Filling from the last particle
    # backwards moves it to the start of e and keeps ids ascending within an entry.
    for k in range(n - 1, -1, -1):
        e = keys[k]
        p = bin_start[e + 1] - 1
        bin_start[e + 1] = p
        order[p] = k
        sorted_bins[p] = bins[k]
    for e in range(t + 1):
        bin_start[e] = bin_start[e + 1]
    bin_start[t + 1] = n
    return t
