import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from sphlab.simd import LANES, compress_store8


@njit(cache=True)
def _append_all(dst, src, flags):
    """Compress-store src in groups of LANES (len(src) a multiple of LANES)."""
    c = np.uint64(0)
    for g in range(0, src.shape[0], LANES):
        c += compress_store8(dst, c, src, flags, np.uint64(g))
    return c


@pytest.mark.parametrize("seed", range(5))
def test_compress_store_appends_the_flagged_values_in_order(seed):
    """Against numpy's boolean indexing; entries past the written ones stay as they were."""
    rng = np.random.default_rng(seed)
    m = LANES * int(rng.integers(1, 20))
    src = rng.integers(0, 2**32, m, dtype=np.uint64).astype(np.uint32)
    flags = (rng.uniform(size=m) < rng.uniform()).astype(np.uint32)
    flags[flags != 0] = rng.integers(1, 2**32, int(flags.sum()), dtype=np.uint64)  # any non-zero
    sentinel = np.uint32(0xDEADBEEF)
    dst = np.full(m + 5, sentinel, dtype=np.uint32)
    count = _append_all(dst, src, flags)
    expected = src[flags != 0]
    assert count == expected.size
    assert np.array_equal(dst[:count], expected)
    assert np.all(dst[count:] == sentinel)


def test_compress_store_at_an_offset_writes_from_pos():
    src = np.arange(100, 116, dtype=np.uint32)
    flags = np.array([1, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1], dtype=np.uint32)
    dst = np.zeros(10, dtype=np.uint32)

    @njit
    def two(dst, src, flags):
        c = compress_store8(dst, 3, src, flags, 8)  # only 115: flags[8:16]
        return c, compress_store8(dst, 3 + c, src, flags, 0)  # then 100, 103, 104

    assert two(dst, src, flags) == (1, 3)
    assert list(dst) == [0, 0, 0, 115, 100, 103, 104, 0, 0, 0]


def test_compress_store_refuses_other_dtypes():
    @njit
    def wrong(dst, src, flags):
        return compress_store8(dst, 0, src, flags, 0)

    with pytest.raises(TypingError, match="src must be a 1-D C-contiguous uint32"):
        wrong(np.zeros(8, np.uint32), np.zeros(8, np.int64), np.zeros(8, np.uint32))
