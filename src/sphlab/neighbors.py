"""Neighbour lists from the bins, in compressed form (offsets + ids).

Particle j is a neighbour of k iff j != k and ||x_k - x_j|| < h (strict). Candidates
are searched only in the bin of k and its adjacent bins.

Because bins are numbered down each column (seed Eq. 1), the adjacent bins in one column
are consecutive numbers, so after the counting sort their particles form one contiguous
run: the neighbourhood of a bin is at most three runs, one per column, which the search
computes from the bin number as it goes (:func:`column_runs` gives the same runs as a
table, for tests). In a sparse geometry (more than TABLE_ABOVE_BINS_PER_PARTICLE bins a
particle) the counting sort runs over a table of the bins near the particles only
(:func:`sphlab.grid.table_sort`), so its many empty bins cost O(N + N_X) a step, not
O(number of bins); otherwise over every bin.

The simulation keeps its particle arrays in bin order (:meth:`NeighborSearch.sort`
returns the permutation; the caller applies it), so :meth:`NeighborSearch.build` scans
contiguous memory, without branches on the distance test. Three ways to take the runs
(the search paths) give the same lists bit for bit: blocks of eight consecutive
candidates at once, their hits packed by one vector compress
(:func:`sphlab.simd.search_block8`, ``block``) or by a lookup table of hit lanes
(:func:`sphlab.simd.search_block8_lut`, ``lut``), both with masked contiguous loads; or
the three runs joined end to end and taken in two loops, the distances and density terms
(vectorised by LLVM, with gathers), then branch-free appends (``plain``). Which one a CPU
runs is measured once per CPU and cached (:func:`search_path`; override
SPHLAB_SEARCH=block|lut|plain|auto). Fixed chunks of particles append their lists to their
own regions of one buffer, which are then joined. The measurements behind these choices
are in docs/performance.md. The neighbours of k are
``ids[offsets[k]:offsets[k + 1]]`` in the order of the (bin-sorted) arrays: that order
depends only on the positions and the previous order, never on the number of threads
(nor on the chunk regions).

The same pass accumulates the density of seed Eq. 2 (:func:`sphlab.physics.density_pair`),
which needs exactly the r_kj^2 of the search.
"""

from __future__ import annotations

from functools import partial

import numpy as np
from numba import njit, prange

from sphlab.calibrate import choose, time_paths
from sphlab.grid import Grid, adjacency_table, bin_index, counting_sort, make_grid, table_sort
from sphlab.physics import density_constants, density_pair
from sphlab.simd import (
    LANES,
    has_compress,
    search_block8,
    search_block8_inside,
    search_block8_inside_other,
    search_block8_lut,
    search_block8_lut_inside,
    search_block8_lut_inside_other,
)

# Above this many bins a particle, the counting sort runs over the table of bins near the
# particles (sphlab.grid.table_sort), below it over every bin (sphlab.grid.counting_sort):
# the same order and starts; measured, the table costs more per particle and less per bin
# (docs/performance.md).
TABLE_ABOVE_BINS_PER_PARTICLE = 4.0
_CHUNKS = 64  # fixed particle chunks of the search (each writes its own buffer region)
# The hot loops index with unsigned integers: numba then skips the wrap-around of
# negative indices on every array access.
_U0 = np.uint64(0)
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U3 = np.uint64(3)


def column_runs(adj: np.ndarray, n_adj: np.ndarray, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Merge each bin's ascending adjacent bins into runs of consecutive numbers in the
    same column (ny bins per column).

    Returns (runs, n_runs): bins runs[b, r, 0] .. runs[b, r, 1] (inclusive), r < n_runs[b];
    each run is one column's adjacent bins, so n_runs[b] <= 3, in column order. Unused
    entries are 0 (runs uint32, n_runs uint8). The search computes the same runs from
    the bin number; this table is for tests.
    """
    n_bins = adj.shape[0]
    if n_bins >= 2**32:
        raise ValueError(f"{n_bins} bins; the run table is uint32 (< 2**32)")
    runs = np.full((n_bins, 3, 2), -1, dtype=np.int64)
    n_runs = np.zeros(n_bins, dtype=np.int64)
    _merge_runs(adj, n_adj, ny, runs, n_runs)
    return np.maximum(runs, 0).astype(np.uint32), n_runs.astype(np.uint8)


@njit(cache=True)
def _merge_runs(adj, n_adj, ny, runs, n_runs):
    for b in range(adj.shape[0]):
        r = -1
        for a in range(n_adj[b]):
            c = adj[b, a]
            if r >= 0 and c == runs[b, r, 1] + 1 and c // ny == runs[b, r, 0] // ny:
                runs[b, r, 1] = c
            else:
                r += 1
                runs[b, r, 0] = c
                runs[b, r, 1] = c
        n_runs[b] = r + 1


_BUF = 128  # candidates per block of the two-loop search (a particle may have more blocks)
_UBUF = np.uint64(_BUF)
_ULANES = np.uint64(LANES)  # candidates per block of search_block8 (paths block and lut)
# the search paths, as _collect_neighbors takes them (its `pack` argument)
SEARCH_PATHS = ("block", "lut", "plain")
PACK = {"block": 1, "lut": 2, "plain": 0}


@njit(parallel=True, cache=True)
def _collect_neighbors(x, y, h, bins, nx, ny, base, bin_start, region, gapped, chunk_end,
                       offsets, mass, rho, pack):
    """One pass over the candidates (arrays in bin order), in _CHUNKS fixed chunks of
    particles: chunk c writes its lists one after another into its own region
    gapped[region[c]:region[c + 1]], the list of k from offsets[k]; chunk_end[c] is where
    the chunk's lists end, or -1 if they did not fit (before each particle, its region
    must have room for what it may write; the caller then grows the regions and calls
    again). :func:`_close_gaps` joins the chunks into the compressed lists. rho[k] gets
    the density of seed Eq. 2 from the same distances, summed in candidate order (a
    non-neighbour adds an exact 0). Returns the largest neighbour count.

    The candidates of k are its (up to) three column runs, in order: column c's run
    starts at bin_start[base[c] + row] (the table of :func:`sphlab.grid.table_sort`;
    base[c] may be negative: the sum wraps in unsigned arithmetic). Three ways to take
    them (``pack``, PACK of the path :func:`search_path` measured fastest), which give the
    same lists and densities, bit for bit:

    - pack 1 (block) or 2 (lut): each run in blocks of eight consecutive candidates, each
      block at once with :func:`sphlab.simd.search_block8` (the hits packed with one
      vector compress) or :func:`sphlab.simd.search_block8_lut` (packed by a lookup
      table), masked contiguous loads either way. A block writes 8 ids from the list's
      current end, so a particle needs room for its candidates + 8. In the common case
      (three columns, no run longer than eight, the last run's eight lanes inside the
      arrays) the three blocks are written out, with plain loads (``..._inside``), the
      two of the other columns without the test j != k (``..._inside_other``).
    - pack 0 (plain): the runs joined end to end, per particle two loops: the first
      computes every candidate's hit flag, id and density term into small buffers (LLVM
      vectorises it: gathers and 4-wide arithmetic), the second appends branch-free (every
      candidate is written, the position advances only on a hit) and sums the terms.
      A particle needs room for its candidates. Blocks of _BUF candidates keep the
      buffers small.

    (chunk_end is stored per particle on purpose: keeping the running position live after
    the particle loop stops LLVM from vectorising the first loop; checked in the asm.)
    """
    h2 = h * h
    c_self, c_pair = density_constants(h)
    n = x.shape[0]
    un = np.uint64(min(n, y.shape[0], mass.shape[0]))  # lanes below it may be loaded
    unx = np.uint64(nx)
    uny = np.uint64(ny)
    inv_ny = 1.0 / ny
    most = 0
    for chunk in prange(_CHUNKS):
        hit_buf = np.empty(_BUF, dtype=np.uint32)
        id_buf = np.empty(_BUF, dtype=np.uint32)
        term_buf = np.empty(_BUF)
        chunk_most = 0
        o = np.uint64(region[chunk])  # where the next list starts
        room = np.uint64(region[chunk + 1])
        chunk_end[chunk] = np.int64(o)
        for kk in range(chunk * n // _CHUNKS, (chunk + 1) * n // _CHUNKS):
            k = np.uint64(kk)  # unsigned indices: no negative-index wrap-around per access
            b = np.uint64(bins[k])
            xk = x[k]
            yk = y[k]
            # the (up to) three runs, one per column i - 1, i, i + 1 inside the box: bins
            # (c, j - 1) .. (c, j + 1) clamped to the column, candidates a_r .. a_r + n_r - 1
            col = np.uint64(np.float64(b) * inv_ny)  # b // ny without a 64-bit divide
            if col * uny > b:  # (exact for b < 2**32 after one correction either way)
                col -= _U1
            elif (col + _U1) * uny <= b:
                col += _U1
            row = b - col * uny
            lo = row - _U1 if row > _U0 else _U0
            hi = row + _U1 if row + _U1 < uny else uny - _U1
            c0 = col - _U1 if col > _U0 else _U0
            nr = (col + _U1 if col + _U1 < unx else unx - _U1) - c0 + _U1
            first = np.uint64(base[c0])
            a0 = np.uint64(bin_start[first + lo])
            n0 = np.uint64(bin_start[first + hi + _U1]) - a0
            a1 = a0
            n1 = _U0
            a2 = a0
            n2 = _U0
            if nr > _U1:
                first = np.uint64(base[c0 + _U1])
                a1 = np.uint64(bin_start[first + lo])
                n1 = np.uint64(bin_start[first + hi + _U1]) - a1
            if nr > _U2:
                first = np.uint64(base[c0 + _U2])
                a2 = np.uint64(bin_start[first + lo])
                n2 = np.uint64(bin_start[first + hi + _U1]) - a2
            n_real = n0 + n1 + n2
            if o + n_real + (_ULANES if pack else _U0) > room:
                chunk_end[chunk] = -1
                break
            c = o
            s = 0.0
            if (pack and nr == _U3 and n0 <= _ULANES and n1 <= _ULANES and n2 <= _ULANES
                    and a2 + _ULANES <= un):
                # the common case: three runs of at most eight candidates, one block each,
                # whose eight lanes lie inside the arrays (plain loads); only the middle
                # one (k's own column) can hold k
                if pack == 2:
                    hits, s = search_block8_lut_inside_other(x, y, mass, a0, n0, k, xk, yk,
                                                             h2, gapped, c, s)
                    c += hits
                    hits, s = search_block8_lut_inside(x, y, mass, a1, n1, k, xk, yk, h2,
                                                       gapped, c, s)
                    c += hits
                    hits, s = search_block8_lut_inside_other(x, y, mass, a2, n2, k, xk, yk,
                                                             h2, gapped, c, s)
                    c += hits
                else:
                    hits, s = search_block8_inside_other(x, y, mass, a0, n0, k, xk, yk, h2,
                                                         gapped, c, s)
                    c += hits
                    hits, s = search_block8_inside(x, y, mass, a1, n1, k, xk, yk, h2,
                                                   gapped, c, s)
                    c += hits
                    hits, s = search_block8_inside_other(x, y, mass, a2, n2, k, xk, yk, h2,
                                                         gapped, c, s)
                    c += hits
            elif pack:
                for r in range(np.int64(nr)):
                    a = a0 if r == 0 else (a1 if r == 1 else a2)
                    m = n0 if r == 0 else (n1 if r == 1 else n2)
                    done = _U0
                    while True:  # one block for a run of up to eight candidates
                        if pack == 2:
                            hits, s = search_block8_lut(x, y, mass, a + done, m - done, k, xk,
                                                        yk, h2, gapped, c, s)
                        else:
                            hits, s = search_block8(x, y, mass, a + done, m - done, k, xk,
                                                    yk, h2, gapped, c, s)
                        c += hits
                        done += _ULANES
                        if done >= m:
                            break
            else:
                # joined: candidate t < n0 is a0 + t, t < n01 is a1 + (t - n0), else
                # a2 + (t - n01) (unsigned offsets wrap consistently)
                n01 = n0 + n1
                d1 = a1 - n0
                d2 = a2 - n01
                for start in range(_U0, n_real, _UBUF):  # blocks of at most _BUF candidates
                    stop = min(start + _UBUF, n_real)
                    for t in range(start, stop):  # vectorised: no stores that depend on c
                        j = t + (a0 if t < n0 else (d1 if t < n01 else d2))
                        dx = xk - x[j]
                        dy = yk - y[j]
                        r2 = dx * dx + dy * dy
                        hit_buf[t - start] = np.uint32((r2 < h2) & (j != k))
                        id_buf[t - start] = np.uint32(j)
                        # a non-neighbour's term is m_j (h^2 - h^2)^3 = 0 exactly
                        term_buf[t - start] = density_pair(mass[j], h2,
                                                           min(r2, h2) if j != k else h2)
                    for i in range(stop - start):
                        # branch-free: always write, advance only on a hit
                        gapped[c] = id_buf[i]
                        c += np.uint64(hit_buf[i])
                        s += term_buf[i]
            rho[k] = c_self * mass[k] + c_pair * s
            offsets[k] = o
            chunk_most = max(chunk_most, np.int64(c - o))
            o = c
            chunk_end[chunk] = np.int64(o)
        most = max(most, chunk_most)
    return most


@njit(parallel=True, cache=True)
def _close_gaps(region, chunk_end, gapped, offsets, ids, next_region, slack):
    """The compressed lists from the chunk regions of :func:`_collect_neighbors`: each
    chunk's lists, gapped[region[c]:chunk_end[c]], are copied to ids closed up, and its
    offsets shifted by as much; offsets[n] = the total, which is returned. next_region:
    regions for the next search, each chunk's total times slack plus 64 entries."""
    n = offsets.shape[0] - 1
    dest = np.zeros(_CHUNKS + 1, dtype=np.int64)
    for c in range(_CHUNKS):
        dest[c + 1] = dest[c] + chunk_end[c] - region[c]
    for c in prange(_CHUNKS):
        src = np.uint64(region[c])
        dst = np.uint64(dest[c])
        for i in range(np.uint64(chunk_end[c]) - src):
            ids[dst + i] = gapped[src + i]
        shift = region[c] - dest[c]
        for k in range(c * n // _CHUNKS, (c + 1) * n // _CHUNKS):
            offsets[k] -= shift
    offsets[n] = dest[_CHUNKS]
    next_region[0] = 0
    for c in range(_CHUNKS):
        next_region[c + 1] = (next_region[c] + np.int64((chunk_end[c] - region[c]) * slack)
                              + 64)
    return dest[_CHUNKS]


class NeighborSearch:
    """Bins and neighbour lists for a fixed box and h; buffers reused step after step.

    Per step: ``order = sort(x, y)`` (bins by Eq. 1 + a counting sort), the caller reorders
    its arrays with ``order``, then ``offsets, ids = build(x, y, mass, rho)`` on the
    reordered arrays (with the density of Eq. 2 from the same pass). path: the way the
    search takes its candidates, one of SEARCH_PATHS (see :func:`_collect_neighbors`);
    None (default): as measured for this CPU (:func:`search_path`). Results are the same,
    bit for bit, on every path (for finite masses: the plain way adds m_j x 0 for
    non-neighbours, NaN for an infinite mass). table: sort over the table of bins near the
    particles (True) or over every bin (False); None (default): the table above
    TABLE_ABOVE_BINS_PER_PARTICLE bins a particle. The same order and lists either way.
    """

    def __init__(self, grid: Grid, h: float, n: int, path: str | None = None,
                 table: bool | None = None):
        if n >= 2**32:
            raise ValueError(f"{n} particles; the neighbour ids are uint32 (< 2**32)")
        if grid.n_bins + grid.nx >= 2**32:
            raise ValueError(f"{grid.n_bins} bins in {grid.nx} columns; the bins and the "
                             "table entries are uint32 (bins + columns < 2**32)")
        tol = 1 + 1e-12  # dx = L / floor(L / h) >= h up to rounding; a single bin needs none
        if (grid.nx > 1 and h > grid.dx * tol) or (grid.ny > 1 and h > grid.dy * tol):
            raise ValueError(f"bins of {grid.dx} x {grid.dy} are smaller than h = {h}")
        self.grid = grid
        self.h = float(h)
        if path is not None and path not in available_paths():
            raise ValueError(f"path: got {path!r}; expected one of "
                             f"{', '.join(available_paths())} or None"
                             + (" (block needs numba's LLVM >= 19, its vector compress)"
                                if path == "block" else ""))
        self.path = search_path() if path is None else path
        self.bins = np.empty(n, dtype=np.uint32)  # 0-based bins (uint32: less to move)
        # the starts of the bins (+ the 'nowhere' bin): column c's row r is entry
        # base[c] + r, of every bin (c ny + r) or of the table of bins near the particles,
        # which grows when they spread (table_sort)
        self.table = (grid.n_bins > TABLE_ABOVE_BINS_PER_PARTICLE * max(n, 1)
                      if table is None else bool(table))
        self.base = np.arange(grid.nx, dtype=np.int64) * grid.ny
        if self.table:
            self.keys = np.empty(n, dtype=np.uint32)
            self.rmin = np.empty(grid.nx, dtype=np.int64)
            self.rmax = np.empty(grid.nx, dtype=np.int64)
            size = min(grid.n_bins + grid.nx, 4 * n + 4 * grid.nx)
        else:
            size = grid.n_bins
        self.bin_start = np.empty(size + 3, dtype=np.int64)  # counting_sort: bins + 2
        self.order = np.empty(n, dtype=np.int64)
        self.sorted_bins = np.empty(n, dtype=np.uint32)
        self.offsets = np.empty(n + 1, dtype=np.int64)
        # chunk c of the search writes into gapped[region[c]:region[c + 1]]; the regions
        # follow the chunk totals of the last search (+25 %) and grow when a chunk overflows
        self.region = np.arange(_CHUNKS + 1, dtype=np.int64) * (16 * (n // _CHUNKS) + 64)
        self.next_region = np.empty(_CHUNKS + 1, dtype=np.int64)
        self.chunk_end = np.empty(_CHUNKS, dtype=np.int64)
        self.gapped = np.empty(int(self.region[-1]), dtype=np.uint32)
        self.ids = np.empty(int(self.region[-1]), dtype=np.uint32)
        self.max_count = 0
        self.n_finite = n
        self._unit_mass = np.zeros(0)
        self.rho = np.zeros(0)  # the density of the last build without masses

    @property
    def runs(self) -> np.ndarray:
        """The column runs of every bin (:func:`column_runs`): what the search computes
        from a particle's bin as it goes, as a table (for tests; a run never builds it)."""
        return column_runs(*adjacency_table(self.grid), self.grid.ny)[0]

    @property
    def n_runs(self) -> np.ndarray:
        """The number of column runs of every bin (see :attr:`runs`)."""
        return column_runs(*adjacency_table(self.grid), self.grid.ny)[1]

    def _set_regions(self, size: np.ndarray) -> None:
        """Chunk regions of the given sizes (entries); the buffer grows to hold them."""
        self.region = np.concatenate([[0], np.cumsum(size)]).astype(np.int64)
        if self.region[-1] > self.gapped.shape[0]:
            self.gapped = np.empty(int(self.region[-1] * 1.25), dtype=np.uint32)

    def sort(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bin the positions and return the permutation that puts them in bin order: a
        stable counting sort over every bin, or over the table of bins near the particles
        (``self.table``), the same order either way."""
        g = self.grid
        bin_index(x, y, g.xmin, g.ymax, g.dx, g.dy, g.nx, g.ny, self.bins)
        if not self.table:
            counting_sort(self.bins, g.n_bins + 1, self.bin_start, self.order,
                          self.sorted_bins)
            self.n_finite = int(self.bin_start[g.n_bins])
            return self.order
        args = (self.bins, g.nx, g.ny, self.rmin, self.rmax, self.base, self.keys)
        size = int(table_sort(*args, self.bin_start, self.order, self.sorted_bins))
        if size < 0:  # the particles spread: a larger table
            self.bin_start = np.empty(min(int(-size * 1.25), g.n_bins + g.nx) + 2,
                                      dtype=np.int64)
            size = int(table_sort(*args, self.bin_start, self.order, self.sorted_bins))
        self.n_finite = int(self.bin_start[size])
        return self.order

    def build(self, x: np.ndarray, y: np.ndarray, mass: np.ndarray | None = None,
              rho: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Neighbour lists of positions already in the order returned by :meth:`sort`.

        Only the first n_finite entries (the particles with finite positions) are searched;
        x and y may be that prefix or the whole arrays. The same pass computes the density
        of seed Eq. 2, summed over the neighbours in list order (the same value as
        :func:`sphlab.physics.compute_density`, for finite masses): rho[k] for
        k < n_finite, given the masses (without them the search uses unit masses and keeps
        the result in ``self.rho``).
        Returns (offsets, ids), ids as uint32.
        """
        if x.shape[0] < self.n_finite or y.shape[0] < self.n_finite:
            raise ValueError(f"build: {x.shape[0]} positions, fewer than the {self.n_finite} "
                             "finite ones binned by sort()")
        if (mass is None) != (rho is None):
            raise ValueError("build: give both mass and rho, or neither")
        n = self.n_finite
        x, y = x[:n], y[:n]
        if mass is None or rho is None:
            if self._unit_mass.shape[0] < n:
                self._unit_mass = np.ones(n)
                self.rho = np.empty(n)
            mass, rho = self._unit_mass, self.rho
        while True:
            self.max_count = _collect_neighbors(
                x, y, self.h, self.sorted_bins[:n], self.grid.nx, self.grid.ny, self.base,
                self.bin_start,
                self.region, self.gapped, self.chunk_end, self.offsets[: n + 1], mass[:n],
                rho[:n], PACK[self.path])
            full = self.chunk_end < 0
            if not full.any():
                break
            size = np.diff(self.region)  # double the regions that overflowed, and retry
            size[full] = 2 * size[full] + 64
            self._set_regions(size)
        if self.ids.shape[0] < self.gapped.shape[0]:  # the lists fit in what the regions hold
            self.ids = np.empty(self.gapped.shape[0], dtype=np.uint32)
        total = int(_close_gaps(self.region, self.chunk_end, self.gapped,
                                self.offsets[: n + 1], self.ids, self.next_region, 1.25))
        self.region, self.next_region = self.next_region, self.region
        if self.region[-1] > self.gapped.shape[0]:
            self._set_regions(np.diff(self.region))
        return self.offsets[: n + 1], self.ids[:total]


def find_neighbors(x, y, grid: Grid, h: float, path: str | None = None,
                   table: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour lists (offsets, ids) of positions x, y (m) in their given order.

    Same binned search as the simulation, mapped back to the caller's particle ids:
    the neighbours of k are ids[offsets[k]:offsets[k + 1]]. path, table: as for
    :class:`NeighborSearch`.
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    n = x.shape[0]
    search = NeighborSearch(grid, h, n, path, table)
    order = search.sort(x, y).copy()
    s_off, s_ids = search.build(x[order], y[order])
    n_finite = search.n_finite  # a particle with a non-finite position has no neighbours
    counts = np.zeros(n, dtype=np.int64)
    counts[order[:n_finite]] = np.diff(s_off)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    ids = np.empty(int(offsets[-1]), dtype=np.int64)
    for p in range(n_finite):
        k = order[p]
        ids[offsets[k]: offsets[k + 1]] = order[s_ids[s_off[p]: s_off[p + 1]]]
    return offsets, ids


SEARCH_ENV = "SPHLAB_SEARCH"


def _blocks_compile() -> bool:
    """Whether numba's LLVM has the generic vector compress of search_block8 (>= 19)."""
    return has_compress()


def available_paths() -> tuple[str, ...]:
    """The search paths this process can compile: SEARCH_PATHS, without ``block`` where
    numba's LLVM is older than 19 (no vector compress)."""
    return SEARCH_PATHS if _blocks_compile() else tuple(p for p in SEARCH_PATHS
                                                         if p != "block")


def search_path() -> str:
    """The way :class:`NeighborSearch` takes its candidates by default, one of
    :func:`available_paths`: SPHLAB_SEARCH if set to one of them, else the fastest on this
    CPU, measured once by :func:`calibrate_search` and cached
    (:func:`sphlab.calibrate.choose`)."""
    check_search_setting()
    paths = available_paths()
    return choose("search", paths, lambda: calibrate_search(paths=paths), SEARCH_ENV)


def check_search_setting() -> None:
    """Raise ValueError, naming SPHLAB_SEARCH, if it is set to what this process cannot
    use (not block, lut, plain or auto; block where numba's LLVM is older than 19)."""
    from sphlab.calibrate import setting

    if setting(SEARCH_ENV, SEARCH_PATHS) == "block" and not _blocks_compile():
        raise ValueError(f"{SEARCH_ENV}: got 'block'; it needs numba's LLVM >= 19 (its "
                         "vector compress): expected lut, plain or auto")


def calibration_lattice(n: int) -> tuple[np.ndarray, np.ndarray, float, Grid]:
    """The state the calibrations time (:func:`calibrate_search`,
    :func:`sphlab.codepaths.calibrate_forces`): a lattice of about n particles in the unit
    box, every particle moved by up to half a spacing (seeded), so about half the
    candidate tests are hits, as in a moving fluid. Returns (x, y, h, grid) with the
    default h = 1.3 spacings."""
    side = max(8, round(n**0.5))
    s = 1.0 / side
    g = (np.arange(side) + 0.5) * s
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    rng = np.random.default_rng(15)
    x = np.clip(x + rng.uniform(-0.5, 0.5, x.size) * s, 0.0, 1.0)
    y = np.clip(y + rng.uniform(-0.5, 0.5, y.size) * s, 0.0, 1.0)
    h = 1.3 * s
    return x, y, h, make_grid(0, 1, 0, 1, h)


def calibrate_search(n: int = 20000, rounds: int = 7, builds: int = 3,
                     paths: tuple[str, ...] | None = None) -> dict:
    """Time the search ``paths`` (default: :func:`available_paths`) on the same
    disordered state (:func:`calibration_lattice` of about n particles). One thread
    (on a shared machine two threads wait on each other's time slices: measured 4x
    noisier), interleaved rounds, best of each; about 0.3 s.
    Returns {"choice": the fastest path, "<path>_s": its best seconds a build, ...}."""
    paths = available_paths() if paths is None else paths
    x, y, h, grid = calibration_lattice(n)
    m = np.ones(x.size)
    rho = np.empty(x.size)
    searches = {}
    for path in paths:
        search = NeighborSearch(grid, h, x.size, path)
        order = search.sort(x, y).copy()
        searches[path] = (search, x[order].copy(), y[order].copy())
        search.build(*searches[path][1:], m, rho)  # compile or load, size the buffers
    calls = {path: partial(search.build, xs, ys, m, rho)
             for path, (search, xs, ys) in searches.items()}
    return {**time_paths(calls, rounds, builds), "n": int(x.size)}
