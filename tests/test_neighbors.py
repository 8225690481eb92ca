import numpy as np
import pytest
from reference import brute_force_neighbors

from sphlab.grid import make_grid
from sphlab.neighbors import SEARCH_PATHS, NeighborSearch, find_neighbors


def _as_lists(offsets, ids):
    return [ids[offsets[k]: offsets[k + 1]] for k in range(offsets.size - 1)]


def _random_points(rng, n, box, h):
    """Random points plus points exactly on walls, corners, bin edges and duplicates."""
    xmin, xmax, ymin, ymax = box
    x = rng.uniform(xmin, xmax, n)
    y = rng.uniform(ymin, ymax, n)
    g = make_grid(xmin, xmax, ymin, ymax, h)
    edges_x = xmin + g.dx * np.arange(g.nx + 1)
    edges_y = ymax - g.dy * np.arange(g.ny + 1)
    m = n // 4
    x[:m] = rng.choice(edges_x, m)  # on vertical bin edges and the side walls
    y[m: 2 * m] = rng.choice(edges_y, m)  # on horizontal bin edges, floor and ceiling
    x[2 * m: 2 * m + 4] = [xmin, xmin, xmax, xmax]  # the four corners
    y[2 * m: 2 * m + 4] = [ymin, ymax, ymin, ymax]
    x[-3:] = x[-6:-3]  # coincident particles
    y[-3:] = y[-6:-3]
    # pairs at a distance of exactly h (excluded by the strict <) and just below it
    x[2 * m + 4], y[2 * m + 4] = x[2 * m + 5] + h, y[2 * m + 5]
    x[2 * m + 6], y[2 * m + 6] = x[2 * m + 7] + h * (1 - 1e-12), y[2 * m + 7]
    return np.clip(x, xmin, xmax), np.clip(y, ymin, ymax)


def _uniform_sorted(rng, h, n, path):
    """n uniform points in the unit box, a search over them and the points in bin order:
    (search, x, y, x sorted, y sorted)."""
    x, y = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n, path)
    order = search.sort(x, y).copy()
    return search, x, y, x[order], y[order]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(
    "box, h, n",
    [((0, 1, 0, 1), 0.1, 400), ((0, 1, 0, 1), 0.25, 300), ((-1, 2, 0.5, 1.2), 0.07, 800),
     ((0, 1, 0, 1), 2.0, 50), ((0, 1, 0, 1), 0.3333333333333333, 200)],
)
@pytest.mark.parametrize("path", SEARCH_PATHS)
@pytest.mark.parametrize("table", [False, True])
def test_neighbor_lists_equal_brute_force(seed, box, h, n, path, table):
    """Every search path (block, lut, plain) and both sorts (over every
    bin, over the table of bins near the particles) give the exact lists."""
    rng = np.random.default_rng(seed)
    x, y = _random_points(rng, n, box, h)
    offsets, ids = find_neighbors(x, y, make_grid(*box, h), h, path, table)
    expected = brute_force_neighbors(x, y, h)
    got = _as_lists(offsets, ids)
    assert len(got) == len(expected)
    for k, (a, b) in enumerate(zip(got, expected)):
        assert np.array_equal(np.sort(a), b), f"particle {k}"


def test_neighbors_strict_inequality_and_symmetry():
    h = 0.1
    x = np.array([0.2, 0.3, 0.2 + 0.1 * (1 - 1e-9)])
    y = np.array([0.5, 0.5, 0.5])
    offsets, ids = find_neighbors(x, y, make_grid(0, 1, 0, 1, h), h)
    lists = _as_lists(offsets, ids)
    # |x0 - x1| = 0.1 exactly (in floating point 0.3 - 0.2 < 0.1, so test the computed value)
    d01 = np.hypot(x[0] - x[1], 0.0)
    assert (1 in lists[0]) == (d01 < h)
    assert 2 in lists[0] and 0 in lists[2]
    assert 0 not in lists[0]


@pytest.mark.parametrize("path", SEARCH_PATHS)
def test_neighbor_search_reuses_buffers_and_grows(path):
    """Second call: all 500 particles in one bin, so more than _BUF candidates each."""
    rng = np.random.default_rng(3)
    h = 0.2
    search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, 500, path)
    for spread in (1.0, 0.05):  # second call: everything clumped, many more neighbours
        x = rng.uniform(0, spread, 500)
        y = rng.uniform(0, spread, 500)
        order = search.sort(x, y).copy()
        xs, ys = x[order], y[order]
        offsets, ids = search.build(xs, ys)
        expected = brute_force_neighbors(xs, ys, h)
        assert offsets[-1] == sum(len(e) for e in expected)
        for a, b in zip(_as_lists(offsets, ids), expected):
            assert np.array_equal(np.sort(a), b)
        # bin order: the bins of the sorted positions never decrease
        assert np.all(np.diff(search.sorted_bins.astype(np.int64)) >= 0)



def test_crowded_particle_gets_its_exact_list():
    """A particle with 16 neighbours, with non-neighbour candidates after them in the
    bins, gets its exact list."""
    h = 0.1
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.c_[0.5 + 0.05 * np.cos(ang), 0.5 + 0.05 * np.sin(ang)]
    far_ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    far = np.c_[0.5 + 0.13 * np.cos(far_ang), 0.5 + 0.13 * np.sin(far_ang)]
    pts = np.vstack([[0.5, 0.5], ring, far])
    search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, len(pts))
    order = search.sort(pts[:, 0], pts[:, 1]).copy()
    xs, ys = pts[order, 0], pts[order, 1]
    offsets, ids = search.build(xs, ys)
    for a, b in zip(_as_lists(offsets, ids), brute_force_neighbors(xs, ys, h)):
        assert np.array_equal(np.sort(a), b)
    centre = int(np.flatnonzero(order == 0)[0])
    assert offsets[centre + 1] - offsets[centre] == 16


@pytest.mark.parametrize("path", SEARCH_PATHS)
@pytest.mark.parametrize("size", [0, 1, 7])
def test_overflowing_chunk_regions_grow_and_give_the_same_lists(size, path, monkeypatch):
    """The search writes each chunk's lists into a region sized from the last search; a
    region too small for a particle's candidates makes the search grow it and start
    again. Tiny regions (all chunks overflow, several times) give the same lists and
    densities as the default regions."""
    import sphlab.neighbors as nb

    rng = np.random.default_rng(11)
    h, n = 0.05, 3000
    ref, x, y, xs, ys = _uniform_sorted(rng, h, n, path)
    mass = rng.uniform(0.5, 2.0, n)
    rho_ref = np.empty(n)
    off_ref, ids_ref = (a.copy() for a in ref.build(xs, ys, mass, rho_ref))
    small = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n, path)
    small.sort(x, y)
    small.region = np.arange(nb._CHUNKS + 1, dtype=np.int64) * size
    calls = []
    search_pass = nb._collect_neighbors
    monkeypatch.setattr(nb, "_collect_neighbors", lambda *a: calls.append(1) or search_pass(*a))
    rho = np.empty(n)
    off, ids = small.build(xs, ys, mass, rho)
    assert len(calls) > 1  # it overflowed and started again
    assert np.array_equal(off, off_ref) and np.array_equal(ids, ids_ref)
    assert np.array_equal(rho, rho_ref)
    expected = brute_force_neighbors(xs, ys, h)
    for a, b in zip(_as_lists(off, ids), expected):
        assert np.array_equal(np.sort(a), b)


@pytest.mark.parametrize("path", SEARCH_PATHS)
@pytest.mark.parametrize("seed", range(4))
def test_density_of_the_search_pass_equals_the_list_density(seed, path):
    """build() sums Eq. 2 while it searches (non-neighbours add an exact 0): bit-identical
    to compute_density on the lists it returns, with per-particle masses."""
    from sphlab.physics import compute_density

    rng = np.random.default_rng(seed)
    h, n = 0.08, 600
    x, y = _random_points(rng, n, (0, 1, 0, 1), h)
    m = rng.uniform(0.5, 2.0, n)
    search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n, path)
    order = search.sort(x, y).copy()
    xs, ys, ms = x[order], y[order], m[order]
    rho_search = np.empty(n)
    offsets, ids = search.build(xs, ys, ms, rho_search)
    rho_lists = np.empty(n)
    compute_density(xs, ys, ms, h, offsets, ids, rho_lists)
    assert np.array_equal(rho_search, rho_lists)
    assert search.max_count == np.diff(offsets).max()
    for a, b in zip(_as_lists(offsets, ids), brute_force_neighbors(xs, ys, h)):
        assert np.array_equal(np.sort(a), b)


def test_non_finite_positions_have_no_neighbours_and_build_checks_its_input():
    rng = np.random.default_rng(5)
    h, n = 0.1, 300
    x, y = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    x[::7] = np.nan
    y[3::11] = np.inf
    offsets, ids = find_neighbors(x, y, make_grid(0, 1, 0, 1, h), h)
    bad = ~(np.isfinite(x) & np.isfinite(y))
    good = np.flatnonzero(~bad)
    lists = _as_lists(offsets, ids)
    expected = brute_force_neighbors(x[good], y[good], h)
    for k in np.flatnonzero(bad):
        assert lists[k].size == 0
    for i, k in enumerate(good):
        assert np.array_equal(np.sort(lists[k]), good[expected[i]])
    search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n)
    order = search.sort(x, y).copy()
    with pytest.raises(ValueError, match="both mass and rho"):
        search.build(x[order], y[order], mass=np.ones(n))
    with pytest.raises(ValueError, match="fewer than"):
        search.build(x[order][:10], y[order][:10])


@pytest.mark.parametrize("nx, ny", [(1, 1), (1, 5), (4, 1), (3, 4), (7, 6)])
def test_column_runs_cover_exactly_the_adjacent_bins(nx, ny):
    """Each bin's runs (at most 3, one per column, consecutive bins in one column, in
    ascending order) list exactly its adjacent bins of the adjacency table."""
    from sphlab.grid import Grid, adjacency_table
    from sphlab.neighbors import column_runs

    g = Grid(0.0, 1.0, 1.0 / nx, 1.0 / ny, nx, ny)
    adj, n_adj = adjacency_table(g)
    runs, n_runs = column_runs(adj, n_adj, ny)
    assert runs.dtype == np.uint32 and n_runs.dtype == np.uint8
    for b in range(g.n_bins):
        assert 1 <= n_runs[b] <= 3
        listed = []
        for r in range(n_runs[b]):
            lo, hi = int(runs[b, r, 0]), int(runs[b, r, 1])
            assert lo <= hi and lo // ny == hi // ny  # one column
            listed += range(lo, hi + 1)
        assert listed == sorted(listed) == list(adj[b, : n_adj[b]])
        assert n_runs[b] == len({c // ny for c in adj[b, : n_adj[b]]})


def _candidates(search, n):
    """Per particle (bin order), the number of candidates the search visits: the
    particles in its bin's column runs (the table of column runs), from the sorted bins."""
    b = search.sorted_bins[:n].astype(np.int64)
    nc = np.zeros(n, dtype=np.int64)
    for r in range(3):
        has = search.n_runs[b] > r
        lo = search.runs[b, r, 0].astype(np.int64)
        hi = search.runs[b, r, 1].astype(np.int64)
        count = (np.searchsorted(search.sorted_bins[:n], hi, side="right")
                 - np.searchsorted(search.sorted_bins[:n], lo, side="left"))
        nc += np.where(has, count, 0)
    return nc


@pytest.mark.parametrize("path", SEARCH_PATHS)
def test_chunk_regions_of_exactly_the_needed_size_fit_one_less_does_not(path, monkeypatch):
    """Before each particle the search needs room for all its candidates (+ LANES with
    the block paths: a block writes LANES ids from the list's end). Regions of exactly that
    size are enough (one pass, the same lists); one entry less in one chunk makes it
    start again (same lists)."""
    import sphlab.neighbors as nb

    rng = np.random.default_rng(4)
    h, n = 0.05, 2000
    ref, _, _, xs, ys = _uniform_sorted(rng, h, n, path)
    off_ref, ids_ref = (a.copy() for a in ref.build(xs, ys))
    nc = _candidates(ref, n)
    if path != "plain":
        nc = nc + nb.LANES
    need = np.zeros(nb._CHUNKS, dtype=np.int64)
    for c in range(nb._CHUNKS):
        k = np.arange(c * n // nb._CHUNKS, (c + 1) * n // nb._CHUNKS)
        need[c] = np.max(off_ref[k] - off_ref[k[0]] + nc[k])
    calls = []
    search_pass = nb._collect_neighbors
    monkeypatch.setattr(nb, "_collect_neighbors", lambda *a: calls.append(1) or search_pass(*a))
    for c_short, passes in ((None, 1), (0, 2), (37, 2), (nb._CHUNKS - 1, 2)):
        size = need.copy()
        if c_short is not None:
            size[c_short] -= 1
        search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n, path)
        search.sort(xs, ys)
        search._set_regions(size)
        calls.clear()
        off, ids = search.build(xs, ys)
        assert len(calls) == passes
        assert np.array_equal(off, off_ref) and np.array_equal(ids, ids_ref)


def test_both_ways_of_appending_give_identical_lists_and_densities():
    """Every search path: the same offsets, ids and densities, bit for bit, on a
    clumped configuration (crowded bins, more than _BUF candidates) and a uniform one."""
    rng = np.random.default_rng(12)
    h, n = 0.04, 4000
    clump = np.clip(rng.normal(0.5, 0.03, (2, n)), 0, 1)
    for x, y in ((rng.uniform(0, 1, n), rng.uniform(0, 1, n)), (clump[0], clump[1])):
        m = rng.uniform(0.5, 2.0, n)
        out = []
        for path in SEARCH_PATHS:
            search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n, path)
            order = search.sort(x, y).copy()
            rho = np.empty(n)
            off, ids = search.build(x[order], y[order], m[order], rho)
            out.append((order, off.copy(), ids.copy(), rho))
        for same in zip(*out):
            assert all(np.array_equal(same[0], other) for other in same[1:])
        assert out[0][1][-1] > 0


def test_one_search_reused_while_the_number_of_finite_particles_changes():
    """The run loop reuses one NeighborSearch; particles with non-finite positions (empty
    slots) come and go. Each build equals a fresh search of the same positions."""
    rng = np.random.default_rng(9)
    h, n = 0.06, 1500
    search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n)
    for frac_empty in (0.0, 0.5, 0.0, 0.9, 0.2):
        x, y = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        empty = rng.random(n) < frac_empty
        x[empty] = np.nan
        order = search.sort(x, y).copy()
        xs, ys = x[order], y[order]
        m = rng.uniform(0.5, 2, n)[order]
        rho = np.empty(n)
        off, ids = (a.copy() for a in search.build(xs, ys, m, rho))
        fresh = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n)
        assert np.array_equal(fresh.sort(x, y), order)
        rho_f = np.empty(n)
        off_f, ids_f = fresh.build(xs, ys, m, rho_f)
        nf = search.n_finite
        assert nf == np.count_nonzero(~empty)
        assert np.array_equal(off, off_f) and np.array_equal(ids, ids_f)
        assert np.array_equal(rho[:nf], rho_f[:nf])
        expected = brute_force_neighbors(xs[:nf], ys[:nf], h)
        for a, b in zip(_as_lists(off, ids), expected):
            assert np.array_equal(np.sort(a), b)


@pytest.mark.parametrize("path", SEARCH_PATHS)
@pytest.mark.parametrize("table", [None, False])
def test_sparse_box_lists_and_densities_equal_brute_force(path, table):
    """A cluster in a box of 25 bins per particle, moved across it (the table of bins
    moves and grows with it; also sorted over every bin): the brute-force lists, and the
    Eq. 2 densities of the lists."""
    from sphlab.physics import compute_density

    rng = np.random.default_rng(11)
    h, n = 0.004, 600
    grid = make_grid(0, 1.6, 0, 0.16, h)
    assert grid.n_bins > 20 * n
    search = NeighborSearch(grid, h, n, path, table)
    assert search.table == (table is None)
    for x0, width in ((0.0, 0.05), (1.5, 0.1), (0.7, 0.9)):
        x = rng.uniform(x0, x0 + width, n)
        y = rng.uniform(0, 0.16, n)
        order = search.sort(x, y)
        xs, ys = x[order], y[order]
        mass = rng.uniform(0.5, 2, n)
        rho = np.empty(n)
        offsets, ids = search.build(xs, ys, mass, rho)
        expected = brute_force_neighbors(xs, ys, h)
        assert sum(len(b) for b in expected) > 100
        for k, (a, b) in enumerate(zip(_as_lists(offsets, ids), expected)):
            assert np.array_equal(np.sort(a), b), f"particle {k}"
        ref = np.empty(n)
        compute_density(xs, ys, mass, h, offsets, ids, ref)
        assert np.array_equal(rho, ref)


def test_a_grid_beyond_uint32_bins_is_refused():
    """Bins and table entries are uint32: a grid of 2**32 bins or more (1e10 here) is an
    error naming the bins, not lists silently missing neighbours."""
    with pytest.raises(ValueError, match="bins in 99999 columns"):
        NeighborSearch(make_grid(0, 1, 0, 1, 1e-5), 1e-5, 2)
