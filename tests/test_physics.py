import numpy as np
import pytest
import reference
from support import compute_forces

from sphlab.grid import make_grid
from sphlab.neighbors import SEARCH_PATHS, NeighborSearch, find_neighbors
from sphlab.physics import compute_density


def _density(x, y, m, h, box=(0, 1, 0, 1)):
    offsets, ids = find_neighbors(x, y, make_grid(*box, h), h)
    rho = np.empty(x.size)
    compute_density(x, y, m, h, offsets, ids, rho)
    return rho


def _forces(x, y, u, v, m, rho, rho0, h, kappa, mu, g, fixed=None, box=(0, 1, 0, 1),
            blocks=False):
    n = x.size
    fixed = np.zeros(n, bool) if fixed is None else fixed
    offsets, ids = find_neighbors(x, y, make_grid(*box, h), h)
    fx, fy = np.empty(n), np.empty(n)
    compute_forces(x, y, u, v, m, rho, rho0, fixed, h, kappa, mu, g[0], g[1], offsets, ids,
                   fx, fy, blocks)
    return fx, fy


BLOCKS = [False, True]  # pair_forces one pair at a time, or four (sphlab.codepaths.FORCE_PATHS)


def test_density_single_particle_is_self_term():
    h, m = 0.1, 2.5
    rho = _density(np.array([0.5]), np.array([0.5]), np.array([m]), h)
    assert rho[0] == pytest.approx(4 * m / (np.pi * h**2), rel=1e-15)


def test_density_pair_hand_computed():
    h, r = 0.1, 0.06
    m = np.array([1.0, 3.0])
    rho = _density(np.array([0.5, 0.5 + r]), np.array([0.5, 0.5]), m, h)
    pair = 4 / (np.pi * h**8) * (h**2 - r**2) ** 3
    assert rho[0] == pytest.approx(4 * 1.0 / (np.pi * h**2) + 3.0 * pair, rel=1e-13)
    assert rho[1] == pytest.approx(4 * 3.0 / (np.pi * h**2) + 1.0 * pair, rel=1e-13)


def test_density_on_a_lattice_against_the_formula():
    s, h, m = 0.02, 0.02 * 1.8, 0.4
    i, j = np.meshgrid(np.arange(20), np.arange(15))
    x = 0.2 + s * i.ravel()
    y = 0.3 + s * j.ravel()
    rho = _density(x, y, np.full(x.size, m), h)
    # an interior particle: neighbours at distances s (4), s sqrt 2 (4) -- 2 s = 0.04 > h
    k = 7 * 20 + 10
    expected = 4 * m / (np.pi * h**2) + 4 * m / (np.pi * h**8) * (
        4 * (h**2 - s**2) ** 3 + 4 * (h**2 - 2 * s**2) ** 3
    )
    assert rho[k] == pytest.approx(expected, rel=1e-13)
    assert np.allclose(rho, reference.density(x, y, np.full(x.size, m), h), rtol=1e-13)


def test_density_random_against_reference():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 1, (2, 600))
    m = rng.uniform(0.5, 2.0, 600)
    assert np.allclose(_density(x, y, m, 0.08), reference.density(x, y, m, 0.08), rtol=1e-13)


def _random_state(rng, n, lo=0.3, hi=0.7):
    x, y = rng.uniform(lo, hi, (2, n))
    u, v = rng.normal(0, 1, (2, n))
    m = rng.uniform(0.5, 2.0, n)
    rho0 = rng.choice([1000.0, 2000.0], n)
    return x, y, u, v, m, rho0


@pytest.mark.parametrize("blocks", BLOCKS)
def test_forces_random_against_reference(blocks):
    rng = np.random.default_rng(1)
    x, y, u, v, m, rho0 = _random_state(rng, 400)
    h = 0.05
    rho = reference.density(x, y, m, h) * 3000  # any positive densities will do
    fixed = rng.random(400) < 0.1
    got = _forces(x, y, u, v, m, rho, rho0, h, 100.0, 0.3, (0.5, -9.81), fixed,
                  blocks=blocks)
    exp = reference.forces(x, y, u, v, m, rho, rho0, h, 100.0, 0.3, (0.5, -9.81), fixed)
    scale = np.abs(exp[0]).max() + np.abs(exp[1]).max()
    assert np.abs(got[0] - exp[0]).max() <= 1e-12 * scale
    assert np.abs(got[1] - exp[1]).max() <= 1e-12 * scale
    assert np.all(got[0][fixed] == 0) and np.all(got[1][fixed] == 0)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("blocks", BLOCKS)
def test_pair_force_antisymmetry(seed, blocks):
    """m_k f_kj / rho_k = - m_j f_jk / rho_j for an isolated pair (seed Eq. 3)."""
    rng = np.random.default_rng(seed)
    h = 0.1
    x = np.array([0.5, 0.5 + rng.uniform(-0.07, 0.07)])
    y = np.array([0.5, 0.5 + rng.uniform(-0.07, 0.07)])
    u, v = rng.normal(0, 1, (2, 2))
    m = rng.uniform(0.5, 2, 2)
    rho = rng.uniform(900, 2500, 2)
    rho0 = np.array([1000.0, 2000.0])
    fx, fy = _forces(x, y, u, v, m, rho, rho0, h, 250.0, 0.7, (0.0, 0.0), blocks=blocks)
    px = m * fx / rho
    py = m * fy / rho
    assert abs(px[0]) > 0
    assert px[0] + px[1] == pytest.approx(0, abs=1e-14 * abs(px[0]))
    assert py[0] + py[1] == pytest.approx(0, abs=1e-14 * abs(py[0]))


@pytest.mark.parametrize("blocks", BLOCKS)
def test_coincident_particles_give_no_nan_and_no_pressure(blocks):
    x = np.array([0.5, 0.5, 0.52])
    y = np.array([0.5, 0.5, 0.5])
    u = np.array([1.0, -1.0, 0.0])
    v = np.zeros(3)
    m = np.ones(3)
    h = 0.05
    rho = _density(x, y, m, h)
    assert np.all(np.isfinite(rho))
    fx, fy = _forces(x, y, u, v, m, rho, np.full(3, 1.0), h, 100.0, 0.1, (0.0, 0.0),
                     blocks=blocks)
    assert np.all(np.isfinite(fx)) and np.all(np.isfinite(fy))
    exp = reference.forces(x, y, u, v, m, rho, np.full(3, 1.0), h, 100.0, 0.1, (0.0, 0.0))
    assert np.allclose(fx, exp[0], rtol=1e-13) and np.allclose(fy, exp[1], rtol=1e-13)


@pytest.mark.parametrize("blocks", BLOCKS)
def test_total_momentum_conserved_to_round_off_without_gravity_and_walls(blocks):
    """200 steps of Eq. 2-6 (no walls reached, g = 0): sum m v stays put to round-off."""
    from sphlab.integrate import semi_implicit_euler

    rng = np.random.default_rng(7)
    n, h, dt = 300, 0.05, 1e-4
    x, y, u, v, m, rho0 = _random_state(rng, n, 0.45, 0.55)
    fixed = np.zeros(n, bool)
    box = (-1.0, 2.0, -1.0, 2.0)
    search = NeighborSearch(make_grid(*box, h), h, n)
    rho, fx, fy = np.empty(n), np.empty(n), np.empty(n)
    p0 = np.array([np.sum(m * u), np.sum(m * v)])
    scale = np.sum(m * np.hypot(u, v))
    for _ in range(200):
        order = search.sort(x, y)
        x, y, u, v, m, rho0 = (a[order] for a in (x, y, u, v, m, rho0))
        offsets, ids = search.build(x, y)
        compute_density(x, y, m, h, offsets, ids, rho)
        compute_forces(x, y, u, v, m, rho, rho0, fixed, h, 100.0, 0.5, 0.0, 0.0, offsets, ids,
                       fx, fy, blocks)
        semi_implicit_euler(x, y, u, v, fx, fy, rho, fixed, dt)
    p1 = np.array([np.sum(m * u), np.sum(m * v)])
    assert np.abs(p1 - p0).max() <= 1e-12 * scale
    assert x.min() > box[0] and x.max() < box[1]


def test_particle_factors_and_the_density_check():
    """vol = m/rho, dev = rho - rho0 elementwise, and the count of particles with
    rho/rho0 above the limit equals numpy's; a NaN ratio counts (the check must fire)."""
    from sphlab.physics import particle_factors

    rng = np.random.default_rng(2)
    n = 5000
    m, rho, rho0 = rng.uniform(0.5, 2, n), rng.uniform(800, 1200, n), rng.uniform(900, 1100, n)
    vol, dev = np.empty(n), np.empty(n)
    for limit in (0.5, 1.0, 1.2, np.max(rho / rho0), 2.0):
        assert particle_factors(m, rho, rho0, limit, vol, dev) == np.sum(rho / rho0 > limit)
    assert np.array_equal(vol, m / rho) and np.array_equal(dev, rho - rho0)
    for where in (0, 1234, n - 1):
        bad = rho.copy()
        bad[where] = np.nan
        assert particle_factors(m, bad, rho0, 2.0, vol, dev) == 1
    assert particle_factors(m[:0], rho[:0], rho0[:0], 1.0, vol[:0], dev[:0]) == 0


@pytest.mark.parametrize("seed", range(3))
def test_every_copy_of_eq2_agrees(seed):
    """Eq. 2 is written three times: compute_density over lists, the plain search pass and
    the 8-candidate LLVM block of the search (sphlab.simd, on the paths block and lut).
    All give the same bits, and agree with the all-pairs reference to round-off."""
    from sphlab.grid import make_grid
    from sphlab.neighbors import NeighborSearch

    rng = np.random.default_rng(seed)
    h, n = 0.07, 700
    x, y = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    m = rng.uniform(0.5, 2.0, n)
    results = []
    for path in SEARCH_PATHS:  # the vector blocks (compress, lookup table), plain appends
        search = NeighborSearch(make_grid(0, 1, 0, 1, h), h, n, path)
        order = search.sort(x, y).copy()
        xs, ys, ms = x[order], y[order], m[order]
        rho = np.empty(n)
        offsets, ids = search.build(xs, ys, ms, rho)
        lists = np.empty(n)
        compute_density(xs, ys, ms, h, offsets, ids, lists)
        back = np.empty(n)
        back[order] = rho
        results.append(back)
        assert np.array_equal(rho, lists)
    assert all(np.array_equal(results[0], other) for other in results[1:])
    assert np.allclose(results[0], reference.density(x, y, m, h), rtol=1e-13, atol=0)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("id_dtype", [np.uint32, np.int64])
def test_both_force_paths_give_the_same_bits(seed, id_dtype):
    """pair_forces four neighbours at a time (the vector block) and one by one: the same
    fx, fy bit for bit, on lists of every length 0 .. 13 (so every tail of a block of
    four), coincident particles (r = 0), a pair whose r^2 underflows to 0 while dx != 0,
    fixed particles and any list order."""
    from sphlab.physics import pair_forces

    rng = np.random.default_rng(seed)
    n = 600
    x, y = rng.uniform(0, 1, (2, n))
    x[1], y[1] = x[0], y[0]  # coincident
    x[2], x[3], y[3] = 0.0, 1e-200, y[2]  # r^2 underflows: r = 0 with dx != 0
    u, v = rng.normal(0, 1, (2, n))
    vol = rng.uniform(1e-4, 1e-3, n)
    dev = rng.normal(0, 20, n)
    rho = rng.uniform(900, 1100, n)
    fixed = rng.random(n) < 0.05
    counts = (np.arange(n) + 1) % 14
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    ids = rng.integers(0, n, offsets[-1]).astype(id_dtype)  # any ids, in any order
    ids[offsets[0]:offsets[1]] = 1  # particle 0's list holds its coincident partner
    ids[offsets[2]:offsets[3]] = 3
    assert offsets[1] > offsets[0] and offsets[3] > offsets[2]
    assert x[3] != x[2] and (x[3] - x[2]) ** 2 == 0.0
    h = 0.3
    got = {}
    for blocks in BLOCKS:
        fx, fy = np.full(n, np.nan), np.full(n, np.nan)
        pair_forces(x, y, u, v, vol, dev, rho, fixed, h, 100.0, 0.7, 0.3, -9.81, offsets, ids,
                    fx, fy, blocks)
        got[blocks] = (fx, fy)
    for a, b in zip(got[False], got[True], strict=True):
        assert np.all(np.isfinite(a))
        assert np.array_equal(a.view(np.int64), b.view(np.int64))
