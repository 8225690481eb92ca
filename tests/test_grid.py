import numpy as np
import pytest

from sphlab.grid import (adjacency_table, bin_numbers, column_and_row, counting_sort, make_grid,
                         table_sort)


def test_grid_sizes_follow_eq1():
    g = make_grid(0, 1, 0, 1, 0.3)
    assert (g.nx, g.ny) == (3, 3)
    assert g.dx == pytest.approx(1 / 3) and g.dx >= 0.3
    g = make_grid(-1, 1, 0, 0.5, 0.7)  # wider than tall; h larger than the height
    assert (g.nx, g.ny) == (2, 1)
    assert g.dy == 0.5


@pytest.mark.parametrize(
    "x, y, expected",
    [
        (0.1, 0.9, 1),  # top-left bin: column 1, row 1 from the top
        (0.1, 0.1, 4),  # bottom of the first column
        (0.3, 0.9, 5),  # top of the second column
        (0.5, 0.5, 6),  # on a bin corner: ceil(2) = 2 in both -> (2-1)*4 + 2
        (0.25, 0.75, 1),  # on the edge between bins 1, 2, 5, 6: ceil picks bin 1
        (0.9, 0.1, 16),  # bottom-right bin
        (0.0, 1.0, 1),  # corner on the walls: clamped into the edge bin
        (0.0, 0.0, 4),
        (1.0, 1.0, 13),
        (1.0, 0.0, 16),
        (0.0, 0.6, 2),  # on the left wall
        (0.6, 0.0, 12),  # on the floor
    ],
)
def test_bin_number_eq1_hand_computed(x, y, expected):
    g = make_grid(0, 1, 0, 1, 0.25)  # 4 x 4 bins of 0.25
    assert bin_numbers([x], [y], g)[0] == expected


def test_bin_number_offset_domain():
    g = make_grid(-2, 2, -1, 1, 1.0)  # 4 columns, 2 rows
    # x = -1.5 -> column 1; y = 0.5 -> ceil((1 - 0.5)/1) = 1 -> bin 1; y = -0.5 -> bin 2
    assert list(bin_numbers([-1.5, -1.5, 1.9, 1.9], [0.5, -0.5, 0.9, -0.9], g)) == [1, 2, 7, 8]


def test_bin_numbers_cover_every_bin_once_on_cell_centres():
    g = make_grid(0, 2, 0, 1, 0.2)
    i, j = np.meshgrid(np.arange(g.nx), np.arange(g.ny), indexing="ij")
    x = (i.ravel() + 0.5) * g.dx
    y = g.ymax - (j.ravel() + 0.5) * g.dy
    b = bin_numbers(x, y, g)
    assert sorted(b) == list(range(1, g.n_bins + 1))
    assert np.array_equal(b, i.ravel() * g.ny + j.ravel() + 1)


def test_adjacency_table_against_brute_force():
    g = make_grid(0, 1.3, 0, 0.7, 0.1)
    adj, n_adj = adjacency_table(g)
    for b in range(g.n_bins):
        i, j = divmod(b, g.ny)
        expected = sorted(
            c for c in range(g.n_bins)
            if abs(c // g.ny - i) <= 1 and abs(c % g.ny - j) <= 1
        )
        assert list(adj[b, : n_adj[b]]) == expected
        assert np.all(adj[b, n_adj[b]:] == -1)
    assert n_adj[0] == 4 and n_adj[g.ny + 1] == 9 and n_adj[1] == 6


def test_adjacency_single_bin():
    g = make_grid(0, 1, 0, 1, 5.0)
    adj, n_adj = adjacency_table(g)
    assert g.n_bins == 1 and n_adj[0] == 1 and adj[0, 0] == 0


def test_counting_sort_is_a_stable_sort():
    rng = np.random.default_rng(1)
    for n_bins, n in [(1, 10), (7, 100), (50, 30), (200, 5000)]:
        bins = rng.integers(0, n_bins, n).astype(np.int64)
        start = np.full(n_bins + 2, -7, dtype=np.int64)
        order = np.empty(n, dtype=np.int64)
        sorted_bins = np.empty(n, dtype=np.int64)
        counting_sort(bins, n_bins, start, order, sorted_bins)
        assert np.array_equal(order, np.argsort(bins, kind="stable"))
        assert np.array_equal(start[:-1], np.concatenate([[0], np.cumsum(np.bincount(bins, minlength=n_bins))]))
        assert np.array_equal(sorted_bins, np.sort(bins))


@pytest.mark.parametrize("ny", [1, 2, 3, 7, 1000, 65_537, 2**31 - 1])
def test_column_and_row_is_exact_integer_division(ny):
    rng = np.random.default_rng(ny)
    top = min(2**32 - 1, ny * 70_000)
    for b in [0, 1, ny - 1, ny, ny + 1, top - 1, *rng.integers(0, top, 2000).tolist()]:
        if b < top:
            assert column_and_row(b, ny, 1.0 / ny) == divmod(b, ny)


@pytest.mark.parametrize("nx, ny", [(1, 1), (1, 9), (9, 1), (6, 7), (300, 40), (40, 300)])
def test_table_sort_gives_the_order_and_the_starts_of_the_dense_sort(nx, ny):
    """The table sort gives the dense counting sort's order (and the bins in that order),
    and its start of every bin a search from an occupied bin reads (rows j - 1 .. j + 2,
    columns i - 1 .. i + 1, within the box) is the dense start of that bin; dense and
    sparse occupation, an isolated particle, and empty slots (the 'nowhere' bin). A table
    that does not fit is refused, nothing sorted."""
    rng = np.random.default_rng(nx * ny)
    n_bins = nx * ny
    for occupied in (n_bins, max(1, n_bins // 40)):
        first = rng.integers(0, n_bins - occupied + 1)
        bins = rng.integers(first, first + occupied, 80)
        bins[3] = rng.integers(0, n_bins)  # one far away
        bins[[5, 40]] = n_bins  # nowhere
        dense, order = np.empty(n_bins + 3, np.int64), np.empty(80, np.int64)
        counting_sort(bins, n_bins + 1, dense, order, np.empty(80, np.int64))
        rmin, rmax, base = (np.empty(nx, np.int64) for _ in range(3))
        keys, sorted_bins = np.empty(80, np.uint32), np.empty(80, np.uint32)
        work = (bins.astype(np.uint32), nx, ny, rmin, rmax, base, keys)
        got = np.full(80, -1, np.int64)
        small = np.zeros(2, np.int64)
        size = -table_sort(*work, small, got, sorted_bins)  # too small: nothing sorted
        assert size > 0 and np.all(got == -1) and np.all(small == 0)
        assert size <= n_bins + nx
        if occupied < n_bins // 10:
            assert size < n_bins / 2  # the table follows the particles, not the box
        start = np.empty(size + 2, np.int64)
        assert table_sort(*work, start, got, sorted_bins) == size
        assert np.array_equal(got, order)
        assert np.array_equal(sorted_bins, bins[order])
        assert start[size] == 78 and start[size + 1] == 80  # nowhere particles come last
        for b in set(bins[bins < n_bins].tolist()):
            i, j = divmod(b, ny)
            for c in range(max(i - 1, 0), min(i + 2, nx)):
                for r in range(max(j - 1, 0), min(j + 2, ny) + 1):
                    assert start[base[c] + r] == dense[c * ny + r], (b, c, r)
