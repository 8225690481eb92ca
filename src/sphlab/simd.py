"""A vector operation that numba does not generate by itself: the compress.

``compress_store8(dst, pos, src, flags, at)`` packs those of the eight values
src[at:at + 8] whose flags[at:at + 8] are non-zero, in order, into the first lanes of an
8-lane vector, stores all eight lanes to dst[pos:pos + 8] and returns how many were
packed (c): dst[pos:pos + c] are the packed values, dst[pos + c:pos + 8] are overwritten
with unspecified values. It is LLVM's generic ``llvm.experimental.vector.compress``
(LLVM >= 19) followed by one plain vector store, emitted through numba's intrinsic API
(``numba.extending.intrinsic`` with llvmlite's IR builder). With AVX-512 (VL) it is one
register ``vpcompressd`` and a store. (LLVM's ``masked.compressstore``, which writes
only the packed lanes, was as fast here, but its memory-form ``vpcompressd`` is reported
to be microcoded and very slow on AMD Zen 4; not measured here.)

Without AVX-512, LLVM expands the compress into scalar code that is slower than a plain
branch-free append (measured: the neighbour search 1.24x slower, compiled for AVX2), so
:func:`target_has_compress` tells the caller whether to use it.

No bounds are checked (it is meant for hot loops): src and flags must hold at least
at + 8 entries and dst at least pos + 8. Arrays are 1-D, C-contiguous, uint32; dst must be
writable.

numba's on-disk cache does not see edits to this module from ``cache=True`` callers in
other modules: clear the ``__pycache__`` directories after changing it.
"""

from __future__ import annotations

import llvmlite.binding as llvm
from llvmlite import ir
from numba import types
from numba.core import config
from numba.core.errors import TypingError
from numba.extending import intrinsic

LANES = 8  # values per compress (fixed by compress_store8: eight 32-bit lanes)


def target_has_compress() -> bool:
    """Whether the CPU that numba compiles for has AVX-512 F and VL (a fast 8 x 32-bit
    compress), following numba's own choice (NUMBA_CPU_FEATURES if set, else the host's),
    and numba's LLVM has the generic compress (LLVM >= 19)."""
    if tuple(llvm.llvm_version_info) < (19,):
        return False
    features = config.CPU_FEATURES
    if features is None:
        features = llvm.get_host_cpu_features().flatten()
    enabled = {f[1:] for f in features.split(",") if f.startswith("+")}
    return {"avx512f", "avx512vl"} <= enabled


def _declare(module: ir.Module, fnty: ir.FunctionType, name: str) -> ir.Function:
    """The LLVM function ``name`` of ``module``, declared on first use."""
    fn = module.globals.get(name)
    return fn if fn is not None else ir.Function(module, fnty, name)


def _check_array(name: str, ty, writable: bool) -> None:
    ok = (isinstance(ty, types.Array) and ty.dtype == types.uint32 and ty.ndim == 1
          and ty.layout == "C")
    if not ok:
        raise TypingError(f"compress_store8: {name} must be a 1-D C-contiguous uint32 "
                          f"array, got {ty}")
    if writable and not ty.mutable:
        raise TypingError(f"compress_store8: {name} must be writable, got {ty}")


@intrinsic
def compress_store8(typingctx, dst, pos, src, flags, at):
    """dst[pos:pos + c] = src[at:at + 8][flags[at:at + 8] != 0] (dst[pos + c:pos + 8]
    overwritten); returns c (uint64)."""
    _check_array("dst", dst, writable=True)
    _check_array("src", src, writable=False)
    _check_array("flags", flags, writable=False)
    for name, ty in (("pos", pos), ("at", at)):
        if not isinstance(ty, types.Integer):
            raise TypingError(f"compress_store8: {name} must be an integer, got {ty}")
    sig = types.uint64(dst, pos, src, flags, at)

    def codegen(context, builder, signature, args):
        dst_v, pos_v, src_v, flags_v, at_v = args
        pos_v = context.cast(builder, pos_v, signature.args[1], types.int64)
        at_v = context.cast(builder, at_v, signature.args[4], types.int64)
        dst_p, src_p, flags_p = (context.make_array(signature.args[i])(context, builder, v).data
                                 for i, v in ((0, dst_v), (2, src_v), (3, flags_v)))
        vec = ir.VectorType(ir.IntType(32), LANES)
        mask_ty = ir.VectorType(ir.IntType(1), LANES)
        values = builder.load(builder.bitcast(builder.gep(src_p, [at_v]), vec.as_pointer()),
                              align=4)
        flag_values = builder.load(
            builder.bitcast(builder.gep(flags_p, [at_v]), vec.as_pointer()), align=4)
        mask = builder.icmp_unsigned("!=", flag_values, ir.Constant(vec, [0] * LANES))
        compress = _declare(builder.module, ir.FunctionType(vec, [vec, mask_ty, vec]),
                            f"llvm.experimental.vector.compress.v{LANES}i32")
        packed = builder.call(compress, [values, mask, ir.Constant(vec, ir.Undefined)])
        builder.store(packed, builder.bitcast(builder.gep(dst_p, [pos_v]), vec.as_pointer()),
                      align=4)
        mask_bits = ir.IntType(LANES)
        popcount = _declare(builder.module, ir.FunctionType(mask_bits, [mask_bits]),
                            f"llvm.ctpop.i{LANES}")
        count = builder.call(popcount, [builder.bitcast(mask, mask_bits)])
        return builder.zext(count, ir.IntType(64))

    return sig, codegen
