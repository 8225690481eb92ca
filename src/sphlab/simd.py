"""Vector code that numba does not generate by itself: the neighbour search's block.

``search_block8(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)`` takes the candidates
j = a, ..., a + min(n, 8) - 1 of one column run of the search (consecutive particles in
bin order), all at once: their squared distances r2 to (xk, yk), the hits (r2 < h2 and
j != k), and the density terms m_j (h2 - r2)^3 of the hits (seed Eq. 2, before its
constant). The hits' ids are packed, in order, into the first lanes of an 8-lane vector
that is stored to dst[pos:pos + 8] (the lanes after the hits are overwritten with
unspecified values); the terms are added to s one after the other in candidate order, so
the sum is the one of a plain loop over the candidates (a non-hit adds nothing). Returns
(number of hits, new s).

Two ways to pack the ids, the same lanes either way:

- :func:`search_block8`: LLVM's generic ``llvm.experimental.vector.compress`` (LLVM >=
  19; :func:`has_compress`). With AVX-512 (F, VL) it is one register ``vpcompressd``;
  compiled for AVX2 only, LLVM expands it through memory, lane by lane. With an older
  LLVM it packs by the table below, so that kernels calling it still compile (the search
  does not offer its path ``block`` there).
- :func:`search_block8_lut`: a lookup table. The candidates are consecutive, so the hits'
  ids are a + (the lane numbers of the hits): the 8-bit hit mask picks a row of a
  constant table of 256 rows of 8 lane numbers (8 kB), added to a. Any LLVM and any CPU
  with vector registers.

The loads are LLVM's masked loads of eight consecutive values (lanes at or past n are not
read, so a block may end where the arrays end; with AVX2 they become ``vmaskmovpd``),
then one plain vector store; emitted through numba's intrinsic API
(``numba.extending.intrinsic`` with llvmlite's IR builder). Which way (or the plain
appends) a CPU runs is measured, not deduced from its features (:mod:`sphlab.calibrate`;
the measurements are in docs/performance.md).

No bounds are checked (it is meant for hot loops): x, y, mass must hold a + min(n, 8)
entries, dst at least pos + 8. x, y, mass are 1-D C-contiguous float64; dst is a
writable 1-D C-contiguous uint32 array (none need be aligned: the loads and the store
assume 1-byte alignment, which costs nothing on x86); a, n, k, pos are integers;
j < 2**32.

numba's on-disk cache does not see edits to this module from ``cache=True`` callers in
other modules: clear the ``__pycache__`` directories after changing it.
"""

from __future__ import annotations

import llvmlite.binding as llvm
from llvmlite import ir
from numba import types
from numba.core.errors import TypingError
from numba.extending import intrinsic

LANES = 8  # candidates per block (eight 32-bit ids per vector)
LUT_NAME = "sphlab_hit_lanes8"  # the lookup table's LLVM global


def has_compress() -> bool:
    """Whether numba's LLVM has the generic vector compress (LLVM >= 19)."""
    return tuple(llvm.llvm_version_info) >= (19,)


def _declare(module: ir.Module, fnty: ir.FunctionType, name: str) -> ir.Function:
    """The LLVM function ``name`` of ``module``, declared on first use."""
    fn = module.globals.get(name)
    return fn if fn is not None else ir.Function(module, fnty, name)


def _check_array(fn: str, name: str, ty, dtype, writable: bool = False) -> None:
    ok = isinstance(ty, types.Array) and ty.dtype == dtype and ty.ndim == 1 and ty.layout == "C"
    if not ok:
        raise TypingError(f"{fn}: {name} must be a 1-D C-contiguous {dtype} "
                          f"array, got {ty}")
    if writable and not ty.mutable:
        raise TypingError(f"{fn}: {name} must be writable, got {ty}")


def _block_signature(fn, x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    """The signature of the block intrinsic ``fn``, or a TypingError naming it and the
    argument that does not fit."""
    for name, ty in (("x", x), ("y", y), ("mass", mass)):
        _check_array(fn, name, ty, types.float64)
    _check_array(fn, "dst", dst, types.uint32, writable=True)
    for name, ty in (("a", a), ("n", n), ("k", k), ("pos", pos)):
        if not isinstance(ty, types.Integer):
            raise TypingError(f"{fn}: {name} must be an integer, got {ty}")
    for name, ty in (("xk", xk), ("yk", yk), ("h2", h2), ("s", s)):
        if ty != types.float64:
            raise TypingError(f"{fn}: {name} must be a float64, got {ty}")
    return types.Tuple((types.uint64, types.float64))(x, y, mass, a, n, k, xk, yk, h2, dst,
                                                      pos, s)


def _hit_lanes(module: ir.Module) -> ir.GlobalVariable:
    """The lookup table of :func:`search_block8_lut`, declared once per LLVM module: row m
    holds the numbers of the set bits of m in ascending order, then zeros."""
    table = module.globals.get(LUT_NAME)
    if table is not None:
        return table
    vi32 = ir.VectorType(ir.IntType(32), LANES)
    rows = []
    for m in range(1 << LANES):
        lanes = [i for i in range(LANES) if m >> i & 1]
        rows.append(ir.Constant(vi32, lanes + [0] * (LANES - len(lanes))))
    ty = ir.ArrayType(vi32, 1 << LANES)
    table = ir.GlobalVariable(module, ty, LUT_NAME)
    table.initializer = ir.Constant(ty, rows)
    table.global_constant = True
    table.linkage = "internal"
    table.unnamed_addr = True
    table.align = 32
    return table


def _block_codegen(pack: str):
    """The code of one block; ``pack`` ('compress' or 'lut') says how the hits' ids are
    packed (the module docstring)."""

    def codegen(context, builder, signature, args):
        x_v, y_v, m_v, a_v, n_v, k_v, xk_v, yk_v, h2_v, dst_v, pos_v, s_v = args
        x_p, y_p, m_p, dst_p = (
            context.make_array(signature.args[i])(context, builder, v).data
            for i, v in ((0, x_v), (1, y_v), (2, m_v), (9, dst_v)))
        a_v, n_v, k_v, pos_v = (context.cast(builder, v, signature.args[i], types.uint64)
                                for i, v in ((3, a_v), (4, n_v), (5, k_v), (10, pos_v)))
        i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
        vi64, vi32 = ir.VectorType(i64, LANES), ir.VectorType(i32, LANES)
        vf64, mask_ty = ir.VectorType(f64, LANES), ir.VectorType(ir.IntType(1), LANES)

        def splat(value, ty):
            one = builder.insert_element(ir.Constant(ty, ir.Undefined), value,
                                         ir.Constant(i32, 0))
            return builder.shuffle_vector(one, one, ir.Constant(vi32, [0] * LANES))

        lane = ir.Constant(vi64, list(range(LANES)))
        valid = builder.icmp_unsigned("<", lane, splat(n_v, vi64))  # lanes of the run
        j = builder.add(splat(a_v, vi64), lane)
        masked_load = _declare(builder.module,
                               ir.FunctionType(vf64, [vf64.as_pointer(), i32, mask_ty, vf64]),
                               f"llvm.masked.load.v{LANES}f64.p0")
        zero = ir.Constant(vf64, [0.0] * LANES)

        def load(ptr):
            at = builder.bitcast(builder.gep(ptr, [a_v]), vf64.as_pointer())
            return builder.call(masked_load, [at, ir.Constant(i32, 1), valid, zero])

        xj, yj, mj = load(x_p), load(y_p), load(m_p)
        dx = builder.fsub(splat(xk_v, vf64), xj)
        dy = builder.fsub(splat(yk_v, vf64), yj)
        r2 = builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))
        h2s = splat(h2_v, vf64)
        hit = builder.and_(builder.and_(valid, builder.icmp_unsigned("!=", j, splat(k_v, vi64))),
                           builder.fcmp_ordered("<", r2, h2s))
        z = builder.fsub(h2s, r2)  # m_j z^3, evaluated as ((m_j z) z) z like density_pair
        term = builder.select(hit, builder.fmul(builder.fmul(builder.fmul(mj, z), z), z), zero)
        total = s_v
        for i in range(LANES):  # in candidate order
            total = builder.fadd(total, builder.extract_element(term, ir.Constant(i32, i)))
        mask_bits = ir.IntType(LANES)
        bits = builder.bitcast(hit, mask_bits)
        if pack == "compress":
            compress = _declare(builder.module, ir.FunctionType(vi32, [vi32, mask_ty, vi32]),
                                f"llvm.experimental.vector.compress.v{LANES}i32")
            packed = builder.call(compress, [builder.trunc(j, vi32), hit,
                                             ir.Constant(vi32, ir.Undefined)])
        else:  # the hits' lane numbers from the table, + a
            row = builder.gep(_hit_lanes(builder.module),
                              [ir.Constant(i64, 0), builder.zext(bits, i64)], inbounds=True)
            packed = builder.add(splat(builder.trunc(a_v, i32), vi32),
                                 builder.load(row, align=32))
        builder.store(packed, builder.bitcast(builder.gep(dst_p, [pos_v]), vi32.as_pointer()),
                      align=1)
        popcount = _declare(builder.module, ir.FunctionType(mask_bits, [mask_bits]),
                            f"llvm.ctpop.i{LANES}")
        count = builder.zext(builder.call(popcount, [bits]), i64)
        return context.make_tuple(builder, signature.return_type, [count, total])

    return codegen


@intrinsic
def search_block8(typingctx, x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    """One block of up to 8 candidates a .. a + min(n, 8) - 1: appends the hits' ids to
    dst[pos:] (8 lanes written, packed by the vector compress), adds their density terms
    to s in candidate order; returns (hits as uint64, s)."""
    sig = _block_signature("search_block8", x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)
    return sig, _block_codegen("compress" if has_compress() else "lut")


@intrinsic
def search_block8_lut(typingctx, x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
    """As :func:`search_block8`, the ids packed by the lookup table of hit lanes."""
    sig = _block_signature("search_block8_lut", x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)
    return sig, _block_codegen("lut")
