import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from sphlab.simd import LANES, compress_store8, target_has_compress

# No cache=True here: numba's cache would not see an edit of sphlab/simd.py, and these
# tests must run the intrinsic as it is now.


@njit
def _append_all(dst, src, flags):
    """Compress src in groups of LANES (len(src) a multiple of LANES) to dst, one
    group after the other: the packed values end to end."""
    c = np.uint64(0)
    for g in range(0, src.shape[0], LANES):
        c += compress_store8(dst, c, src, flags, np.uint64(g))
    return c


@pytest.mark.parametrize("seed", range(5))
def test_compress_packs_the_flagged_values_in_order(seed):
    """Against numpy's boolean indexing; nothing at or after the last group's 8 lanes
    is touched."""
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
    last_group_start = count - np.count_nonzero(flags[-LANES:])
    assert np.all(dst[last_group_start + LANES:] == sentinel)


def test_compress_at_an_offset_writes_from_pos():
    src = np.arange(100, 116, dtype=np.uint32)
    flags = np.array([1, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1], dtype=np.uint32)
    dst = np.zeros(14, dtype=np.uint32)

    @njit
    def two(dst, src, flags):
        c = compress_store8(dst, 3, src, flags, 8)  # only 115: flags[8:16]
        return c, compress_store8(dst, 3 + c, src, flags, 0)  # then 100, 103, 104

    assert two(dst, src, flags) == (1, 3)
    assert list(dst[:7]) == [0, 0, 0, 115, 100, 103, 104]
    assert list(dst[12:]) == [0, 0]  # the second store wrote dst[4:12]


def test_compress_with_no_flags_and_all_flags():
    src = np.arange(8, dtype=np.uint32) + 7
    dst = np.zeros(8, dtype=np.uint32)

    @njit
    def one(dst, src, flags):
        return compress_store8(dst, 0, src, flags, 0)

    assert one(dst, src, np.zeros(8, np.uint32)) == 0
    assert one(dst, src, np.ones(8, np.uint32)) == 8
    assert np.array_equal(dst, src)


def _call(dst, src, flags):
    return compress_store8(dst, 0, src, flags, 0)


@pytest.mark.parametrize("which, args, message", [
    ("src", (np.zeros(8, np.uint32), np.zeros(8, np.int64), np.zeros(8, np.uint32)),
     "src must be a 1-D C-contiguous uint32"),
    ("flags", (np.zeros(8, np.uint32), np.zeros(8, np.uint32), np.zeros(8, np.bool_)),
     "flags must be a 1-D C-contiguous uint32"),
    ("dst", (np.zeros(16, np.uint32)[::2], np.zeros(8, np.uint32), np.zeros(8, np.uint32)),
     "dst must be a 1-D C-contiguous uint32"),
])
def test_compress_refuses_other_arrays(which, args, message):
    with pytest.raises(TypingError, match=message):
        njit(_call)(*args)


def test_compress_refuses_a_read_only_destination():
    dst = np.zeros(8, np.uint32)
    dst.flags.writeable = False
    with pytest.raises(TypingError, match="dst must be writable"):
        njit(_call)(dst, np.zeros(8, np.uint32), np.zeros(8, np.uint32))


def test_target_has_compress_follows_numba_cpu_features(monkeypatch):
    from numba.core import config

    monkeypatch.setattr(config, "CPU_FEATURES", "+avx2,+avx512f,+avx512vl,+fma")
    assert target_has_compress()
    monkeypatch.setattr(config, "CPU_FEATURES", "+avx2,+avx512f,-avx512vl,+fma")
    assert not target_has_compress()
    monkeypatch.setattr(config, "CPU_FEATURES", "+avx2,+fma")
    assert not target_has_compress()


def test_target_has_compress_needs_an_llvm_with_the_generic_compress(monkeypatch):
    import llvmlite.binding as llvm
    from numba.core import config

    monkeypatch.setattr(config, "CPU_FEATURES", "+avx2,+avx512f,+avx512vl,+fma")
    monkeypatch.setattr(llvm, "llvm_version_info", (14, 0, 6))
    assert not target_has_compress()
