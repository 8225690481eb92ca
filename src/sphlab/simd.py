"""A vector instruction that numba does not generate by itself: the compress-store.

``compress_store8(dst, pos, src, flags, at)`` appends, in order, those of the eight
values src[at:at + 8] whose flags[at:at + 8] are non-zero to dst[pos:], and returns how
many it wrote. It is LLVM's ``llvm.masked.compressstore`` on eight 32-bit lanes, called
through numba's public intrinsic API (``numba.extending.intrinsic``): on CPUs with
AVX-512 it is one ``vpcompressd`` instruction; elsewhere LLVM expands it into eight
conditional scalar stores (the same result, only slower). The neighbour search uses it
to append the hits among a particle's candidates without a branch per candidate
(:mod:`sphlab.neighbors`).

No bounds are checked (it is meant for hot loops): src and flags must hold at least
at + 8 entries and dst at least pos + (the number of non-zero flags) entries; entries
of dst past the ones written are left as they were. Arrays are 1-D, C-contiguous,
uint32.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.errors import TypingError
from numba.extending import intrinsic

LANES = 8  # values per compress-store

_U32_ARRAY = types.Array(types.uint32, 1, "C")


@intrinsic
def compress_store8(typingctx, dst, pos, src, flags, at):
    """dst[pos:pos + c] = src[at:at + 8][flags[at:at + 8] != 0]; returns c (uint64)."""
    for name, ty in (("dst", dst), ("src", src), ("flags", flags)):
        if ty != _U32_ARRAY:
            raise TypingError(f"compress_store8: {name} must be a 1-D C-contiguous uint32 "
                              f"array, got {ty}")
    for name, ty in (("pos", pos), ("at", at)):
        if not isinstance(ty, types.Integer):
            raise TypingError(f"compress_store8: {name} must be an integer, got {ty}")
    sig = types.uint64(dst, pos, src, flags, at)

    def codegen(context, builder, signature, args):
        dst_v, pos_v, src_v, flags_v, at_v = args
        i64 = ir.IntType(64)
        pos_v = context.cast(builder, pos_v, signature.args[1], types.int64)
        at_v = context.cast(builder, at_v, signature.args[4], types.int64)
        data = [context.make_array(signature.args[i])(context, builder, v).data
                for i, v in ((0, dst_v), (2, src_v), (3, flags_v))]
        i32 = ir.IntType(32)
        vec = ir.VectorType(i32, LANES)
        mask_ty = ir.VectorType(ir.IntType(1), LANES)
        p_dst = builder.gep(data[0], [pos_v])
        p_src = builder.bitcast(builder.gep(data[1], [at_v]), vec.as_pointer())
        p_flags = builder.bitcast(builder.gep(data[2], [at_v]), vec.as_pointer())
        values = builder.load(p_src, align=4)
        mask = builder.icmp_unsigned("!=", builder.load(p_flags, align=4),
                                     ir.Constant(vec, [0] * LANES))
        store = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [vec, i32.as_pointer(), mask_ty]),
            f"llvm.masked.compressstore.v{LANES}i32")
        builder.call(store, [values, p_dst, mask])
        i8 = ir.IntType(LANES)
        popcount = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(i8, [i8]), f"llvm.ctpop.i{LANES}")
        return builder.zext(builder.call(popcount, [builder.bitcast(mask, i8)]), i64)

    return sig, codegen
