import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from sphlab.simd import (
    FORCE_LANES,
    LANES,
    force_block4,
    search_block8,
    search_block8_inside,
    search_block8_inside_other,
    search_block8_lut,
    search_block8_lut_inside,
    search_block8_lut_inside_other,
)

# No cache=True here: numba's cache would not see an edit of sphlab/simd.py, and these
# tests must run the intrinsic as it is now.


@njit
def _compress(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    return search_block8(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)


@njit
def _lut(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    return search_block8_lut(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)


@njit
def _compress_inside(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    return search_block8_inside(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)


@njit
def _lut_inside(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    return search_block8_lut_inside(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)


@njit
def _compress_other(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    return search_block8_inside_other(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)


@njit
def _lut_other(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    return search_block8_lut_inside_other(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)


BLOCKS = {"compress": _compress, "lut": _lut}  # the two ways of packing the hits' ids
# the same blocks for eight lanes inside the arrays (plain loads), with and without the
# test j != k (the latter for runs of another column than k's)
INSIDE = {"compress": _compress_inside, "lut": _lut_inside}
OTHER = {"compress": _compress_other, "lut": _lut_other}
NAMES = {"compress": "search_block8", "lut": "search_block8_lut"}  # as their errors say


def _expected(x, y, mass, a, n, k, xk, yk, h2, s):
    """A plain loop over the candidates a .. a + min(n, 8) - 1, in order."""
    ids = []
    for j in range(a, a + min(n, LANES)):
        dx, dy = xk - x[j], yk - y[j]
        r2 = dx * dx + dy * dy
        if r2 < h2 and j != k:
            ids.append(j)
            z = h2 - r2
            s = s + mass[j] * z * z * z
    return ids, s


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("pack", BLOCKS)
def test_block_equals_a_plain_loop(seed, pack):
    """Hits, their ids in order and the density sum, bit for bit; k inside or outside
    the block; runs shorter and longer than a block; nothing written past pos + 8."""
    rng = np.random.default_rng(seed)
    m = 40
    x, y = rng.uniform(0, 0.1, m), rng.uniform(0, 0.1, m)
    mass = rng.uniform(0.5, 2.0, m)
    h2 = 0.05**2
    sentinel = np.uint32(0xDEADBEEF)
    for _ in range(50):
        a = int(rng.integers(0, m - LANES))
        n = int(rng.integers(0, 12))
        k = int(rng.integers(0, m))
        xk, yk = (x[k], y[k]) if rng.random() < 0.7 else rng.uniform(0, 0.1, 2)
        s0 = float(rng.uniform(0, 1e-3))
        pos = int(rng.integers(0, 5))
        dst = np.full(pos + LANES + 3, sentinel, dtype=np.uint32)
        hits, s = BLOCKS[pack](x, y, mass, a, n, k, xk, yk, h2, dst, pos, s0)
        ids, s_ref = _expected(x, y, mass, a, n, k, xk, yk, h2, s0)
        assert hits == len(ids)
        assert list(dst[pos:pos + hits]) == ids
        assert s == s_ref  # same terms, same order
        assert np.all(dst[:pos] == sentinel) and np.all(dst[pos + LANES:] == sentinel)


@pytest.mark.parametrize("pack", BLOCKS)
def test_block_at_the_end_of_the_arrays_reads_only_its_lanes(pack):
    """A run that ends where the arrays end: the lanes past n are not loaded."""
    x = np.array([0.0, 0.01, 0.02, 0.03, 0.5])
    y = np.zeros(5)
    mass = np.ones(5)
    dst = np.zeros(LANES, dtype=np.uint32)
    hits, s = BLOCKS[pack](x, y, mass, 2, 3, 2, 0.02, 0.0, 0.0004, dst, 0, 0.0)  # j = 2, 3, 4
    assert hits == 1 and dst[0] == 3  # 2 is k itself, 4 is too far
    assert s == (0.0004 - 0.01**2) ** 3


@pytest.mark.parametrize("pack", BLOCKS)
def test_block_on_unaligned_arrays(pack):
    """numba types unaligned arrays as aligned; the block assumes no alignment."""
    rng = np.random.default_rng(5)
    raw = bytearray(8 * 3 * 12 + 4)
    x, y, mass = (np.ndarray(12, np.float64, raw, 4 + 96 * i) for i in range(3))
    assert not x.flags.aligned
    x[:], y[:], mass[:] = rng.uniform(0, 0.1, 12), rng.uniform(0, 0.1, 12), 1.0
    dst = np.ndarray(8, np.uint32, bytearray(34), 2)
    hits, s = BLOCKS[pack](x, y, mass, 2, 8, 5, x[5], y[5], 0.05**2, dst, 0, 0.0)
    ids, s_ref = _expected(x, y, mass, 2, 8, 5, x[5], y[5], 0.05**2, 0.0)
    assert (hits, s) == (len(ids), s_ref) and list(dst[:hits]) == ids


@pytest.mark.parametrize("pack", BLOCKS)
def test_block_with_no_candidates_changes_nothing(pack):
    x = np.zeros(8)
    dst = np.zeros(8, dtype=np.uint32)
    assert BLOCKS[pack](x, x, x, 0, 0, 99, 0.0, 0.0, 1.0, dst, 0, 0.25) == (0, 0.25)


@pytest.mark.parametrize("args, message", [
    ((np.zeros(8, np.int64), np.zeros(8), np.zeros(8), np.zeros(8, np.uint32)),
     "x must be a 1-D C-contiguous float64"),
    ((np.zeros(8), np.zeros(16)[::2], np.zeros(8), np.zeros(8, np.uint32)),
     "y must be a 1-D C-contiguous float64"),
    ((np.zeros(8), np.zeros(8), np.zeros(8, np.float32), np.zeros(8, np.uint32)),
     "mass must be a 1-D C-contiguous float64"),
    ((np.zeros(8), np.zeros(8), np.zeros(8), np.zeros(8, np.int32)),
     "dst must be a 1-D C-contiguous uint32"),
])
@pytest.mark.parametrize("pack", BLOCKS)
def test_block_refuses_other_arrays(args, message, pack):
    x, y, mass, dst = args
    with pytest.raises(TypingError, match=f"{NAMES[pack]}: {message}"):
        BLOCKS[pack](x, y, mass, 0, 1, 0, 0.0, 0.0, 1.0, dst, 0, 0.0)


@pytest.mark.parametrize("pack", BLOCKS)
def test_block_refuses_a_read_only_destination_and_non_float_scalars(pack):
    dst = np.zeros(8, np.uint32)
    dst.flags.writeable = False
    z = np.zeros(8)
    with pytest.raises(TypingError, match="dst must be writable"):
        BLOCKS[pack](z, z, z, 0, 1, 0, 0.0, 0.0, 1.0, dst, 0, 0.0)
    with pytest.raises(TypingError, match="s must be a float64"):
        BLOCKS[pack](z, z, z, 0, 1, 0, 0.0, 0.0, 1.0, np.zeros(8, np.uint32), 0, 1)
    with pytest.raises(TypingError, match="a must be an integer"):
        BLOCKS[pack](z, z, z, 0.5, 1, 0, 0.0, 0.0, 1.0, np.zeros(8, np.uint32), 0, 0.0)


@pytest.mark.parametrize("pack", BLOCKS)
def test_every_hit_pattern_is_packed_in_order(pack):
    """All 256 patterns of hits in a full block: the ids a + (the hit lanes, ascending)
    and the sum of their terms (each hit at distance h/2, each miss at 2h)."""
    a, h = 5, 0.1
    for m in range(1 << LANES):
        hit = [(m >> i) & 1 for i in range(LANES)]
        x = np.zeros(a + LANES + 2)
        x[a:a + LANES] = [0.5 * h if b else 2 * h for b in hit]
        y, mass = np.zeros_like(x), np.ones_like(x)
        dst = np.full(LANES, 99, dtype=np.uint32)
        hits, s = BLOCKS[pack](x, y, mass, a, LANES, 0, 0.0, 0.0, h * h, dst, 0, 0.0)
        ids = [a + i for i in range(LANES) if hit[i]]
        assert hits == len(ids) and list(dst[:hits]) == ids, m
        assert s == _expected(x, y, mass, a, LANES, 0, 0.0, 0.0, h * h, 0.0)[1]


def test_without_the_compress_the_block_packs_by_the_table(monkeypatch):
    """An LLVM older than 19 has no vector compress: search_block8 then emits the table's
    packing (no compress in its IR), with the same hits, ids and sum."""
    import sphlab.simd as simd

    monkeypatch.setattr(simd, "has_compress", lambda: False)

    @njit
    def block(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
        return search_block8(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)

    rng = np.random.default_rng(3)
    x, y, mass = rng.uniform(0, 0.1, 20), rng.uniform(0, 0.1, 20), rng.uniform(1, 2, 20)
    dst = np.zeros(LANES, np.uint32)
    # integer types no other test passes: numba keeps an intrinsic's code per argument
    # types, so this one is generated afresh, with the patched has_compress
    a, n, k, pos = (np.uint16(v) for v in (4, 8, 6, 0))
    hits, s = block(x, y, mass, a, n, k, x[6], y[6], 0.05**2, dst, pos, 0.0)
    ids, s_ref = _expected(x, y, mass, 4, 8, 6, x[6], y[6], 0.05**2, 0.0)
    assert (hits, s) == (len(ids), s_ref) and list(dst[:hits]) == ids
    (ir_text,) = block.inspect_llvm().values()
    assert "vector.compress" not in ir_text and simd.LUT_NAME in ir_text
    monkeypatch.undo()
    _compress(x, y, mass, np.int8(4), 8, 6, x[6], y[6], 0.05**2, dst, 0, 0.0)
    ir_compress = "".join(_compress.inspect_llvm().values())
    assert "vector.compress" in ir_compress  # this LLVM has it: the default packing


@njit
def _force_block(x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk, dk, inv_h, h, c_p, c_v,
                 sx, sy):
    return force_block4(x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk, dk, inv_h, h, c_p,
                        c_v, sx, sy)


def _force_terms(x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk, dk, inv_h, h, c_p, c_v,
                 sx, sy):
    """A plain loop over ids[p:p + min(n, 4)], the pair terms of sphlab.physics.pair_forces
    written out again."""
    for j in ids[p:p + min(n, FORCE_LANES)]:
        dx, dy = xk - x[j], yk - y[j]
        r = float(np.sqrt(dx * dx + dy * dy))
        omq = 1.0 - r * inv_h
        w = vol[j] * omq
        if r > 0.0:
            wp = c_p * (dk + dev[j]) * omq * h / r
            sx += w * (wp * dx - c_v * (uk - u[j]))
            sy += w * (wp * dy - c_v * (vk - v[j]))
        else:
            sx += w * (-c_v * (uk - u[j]))
            sy += w * (-c_v * (vk - v[j]))
    return sx, sy


@pytest.mark.parametrize("seed", range(6))
def test_a_force_block_is_the_plain_loop_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    m = 40
    x, y, u, v = rng.uniform(0, 1, (4, m))
    vol, dev = rng.uniform(1e-4, 1e-3, m), rng.normal(0, 10, m)
    x[7], y[7] = 0.25, 0.5  # coincident with particle k below: r = 0
    ids = rng.integers(0, m, 12).astype(np.uint32)
    ids[2] = 7
    k = dict(xk=0.25, yk=0.5, uk=0.1, vk=-0.2, dk=3.0, inv_h=1 / 0.4, h=0.4, c_p=1500.0,
             c_v=40.0)
    for p in range(0, 8):
        for n in range(1, 6):  # 5 > 4: only four taken
            s0 = tuple(rng.normal(0, 1, 2))
            args = (x, y, u, v, vol, dev, ids, p, n, *k.values(), *s0)
            got = _force_block(*args)
            exp = _force_terms(*args)
            assert np.array_equal(np.array(got).view(np.int64), np.array(exp).view(np.int64))


def test_a_force_block_refuses_wrong_types_by_name():
    a = np.zeros(4)
    ids = np.zeros(4, dtype=np.uint32)
    args = [a, a, a, a, a, a, ids, 0, 4, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0]
    bad = list(args)
    bad[6] = np.zeros(4)
    with pytest.raises(TypingError, match="force_block4: ids must be a 1-D C-contiguous "
                                          "integer array"):
        _force_block(*bad)
    bad = list(args)
    bad[4] = np.zeros(4, dtype=np.float32)
    with pytest.raises(TypingError, match="force_block4: vol must be a 1-D C-contiguous "
                                          "float64 array"):
        _force_block(*bad)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("pack", OTHER)
def test_a_block_of_another_column_is_the_plain_loop_without_the_self_test(seed, pack):
    """search_block8_inside_other / _lut_inside_other: for k outside the block, the
    block's hits, ids and sum bit for bit (every hit pattern of a full block, random runs
    of 0-11, the lanes past the run holding other particles); a candidate j == k is
    counted as a hit (such a block is for runs that cannot hold k)."""
    rng = np.random.default_rng(seed)
    m = 40
    x, y = rng.uniform(0, 0.1, m), rng.uniform(0, 0.1, m)
    mass = rng.uniform(0.5, 2.0, m)
    h2 = 0.05**2
    for _ in range(50):
        a = int(rng.integers(1, m - LANES))
        n = int(rng.integers(0, 12))
        k = 0 if rng.random() < 0.5 else m - 1  # never in a .. a + 7
        xk, yk = rng.uniform(0, 0.1, 2)
        s0 = float(rng.uniform(0, 1e-3))
        dst = np.zeros(LANES, dtype=np.uint32)
        hits, s = OTHER[pack](x, y, mass, a, n, k, xk, yk, h2, dst, 0, s0)
        ids, s_ref = _expected(x, y, mass, a, n, k, xk, yk, h2, s0)
        assert hits == len(ids) and list(dst[:hits]) == ids and s == s_ref
    a = 5
    for pattern in range(1 << LANES):
        hit = [(pattern >> i) & 1 for i in range(LANES)]
        xs = np.zeros(a + LANES + 2)
        xs[a:a + LANES] = [0.05 if b else 0.2 for b in hit]
        zeros, ones = np.zeros_like(xs), np.ones_like(xs)
        dst = np.zeros(LANES, dtype=np.uint32)
        hits, s = OTHER[pack](xs, zeros, ones, a, LANES, 0, 0.0, 0.0, 0.01, dst, 0, 0.0)
        ids = [a + i for i in range(LANES) if hit[i]]
        assert hits == len(ids) and list(dst[:hits]) == ids, pattern
        assert s == _expected(xs, zeros, ones, a, LANES, 0, 0.0, 0.0, 0.01, 0.0)[1]
    dst = np.zeros(LANES, dtype=np.uint32)  # j == k counts: no self test
    assert OTHER[pack](x, y, mass, 3, 1, 3, x[3], y[3], h2, dst, 0, 0.0)[0] == 1


def test_a_force_block_keeps_a_negative_zero_sum():
    """Lanes past the list add -0, so even a sum of -0.0 comes out as the plain loop's."""
    x = np.array([0.0, 0.5])
    zeros, ones = np.zeros(2), np.ones(2)
    ids = np.array([1], dtype=np.uint32)
    got = _force_block(x, zeros, zeros, zeros, ones, zeros, ids, 0, 1, 0.0, 0.0, 0.0, 0.0,
                       0.0, 2.5, 0.4, 1500.0, 40.0, -0.0, -0.0)
    exp = _force_terms(x, zeros, zeros, zeros, ones, zeros, ids, 0, 1, 0.0, 0.0, 0.0, 0.0,
                       0.0, 2.5, 0.4, 1500.0, 40.0, -0.0, -0.0)
    assert np.array_equal(np.array(got).view(np.int64), np.array(exp).view(np.int64))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("pack", INSIDE)
def test_an_inside_block_is_the_plain_loop(seed, pack):
    """search_block8_inside / _lut_inside (plain loads of the eight lanes): hits, ids and
    sum bit for bit, k inside or outside the run, the lanes past the run holding other
    particles (near ones too) or NaN (empty slots); nothing written past pos + 8."""
    rng = np.random.default_rng(seed)
    m = 40
    x, y = rng.uniform(0, 0.1, m), rng.uniform(0, 0.1, m)
    x[30:], y[30:] = np.nan, np.nan  # empty slots at the end
    mass = rng.uniform(0.5, 2.0, m)
    h2 = 0.05**2
    sentinel = np.uint32(0xDEADBEEF)
    for _ in range(60):
        a = int(rng.integers(0, m - LANES + 1))
        n = int(rng.integers(0, LANES + 1))
        k = int(rng.integers(0, m))
        xk, yk = (x[k], y[k]) if rng.random() < 0.7 and k < 30 else rng.uniform(0, 0.1, 2)
        s0 = float(rng.uniform(0, 1e-3))
        pos = int(rng.integers(0, 5))
        dst = np.full(pos + LANES + 3, sentinel, dtype=np.uint32)
        hits, s = INSIDE[pack](x, y, mass, a, n, k, xk, yk, h2, dst, pos, s0)
        ids, s_ref = _expected(x, y, mass, a, n, k, xk, yk, h2, s0)
        assert hits == len(ids)
        assert list(dst[pos:pos + hits]) == ids
        assert s == s_ref
        assert np.all(dst[:pos] == sentinel) and np.all(dst[pos + LANES:] == sentinel)
