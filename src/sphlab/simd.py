"""Vector code that numba does not generate by itself: the neighbour search's block and
the forces' block.

``search_block8(x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)`` takes the candidates
j = a, ..., a + min(n, 8) - 1 of one column run of the search (consecutive particles in
bin order), all at once: their squared distances r2 to (xk, yk), the hits (r2 < h2 and
j != k), and the density terms m_j (h2 - r2)^3 of the hits (seed Eq. 2, before its
constant). The hits' ids are packed, in order, into the first lanes of an 8-lane vector
that is stored to dst[pos:pos + 8] (the lanes after the hits are overwritten with
unspecified values); the terms are added to s one after the other in candidate order, so
the sum is the one of a plain loop over the candidates (a non-hit adds nothing). Returns
(number of hits, new s). The ``..._inside`` blocks are the same for eight lanes that lie
inside the arrays (plain vector loads instead of masked ones); the ``..._inside_other``
ones also omit the test j != k, for a run of another column than k's (which cannot hold
k).

Two ways to pack the ids, the same lanes either way:

- :func:`search_block8`: LLVM's generic ``llvm.experimental.vector.compress`` (LLVM >=
  19; :func:`has_compress`). With AVX-512 (F, VL) it is one register ``vpcompressd``;
  compiled for AVX2 only, LLVM expands it through memory, lane by lane. With an older
  LLVM it packs by the table below, so that kernels calling it still compile (the search
  does not offer its path ``block`` there).
- :func:`search_block8_lut`: a lookup table. The candidates are consecutive, so the hits'
  ids are a + (the lane numbers of the hits): the 8-bit hit mask picks a row of a
  constant table of 256 rows of 8 lane numbers (8 kB), added to a. Any LLVM and any CPU
  with vector registers. Its arithmetic is written as two halves of four lanes, so that
  LLVM turns each half's compare into a bit mask directly instead of repacking the
  eight-lane mask (fewer instructions with AVX2; docs/performance.md).

The loads are LLVM's masked loads of consecutive values (eight at once, or four a half
in the lut block; lanes at or past n are not read, so a block may end where the arrays
end; with AVX2 they become ``vmaskmovpd``), then one plain vector store; emitted through
numba's intrinsic API
(``numba.extending.intrinsic`` with llvmlite's IR builder). Which way (or the plain
appends) a CPU runs is measured, not deduced from its features (:mod:`sphlab.calibrate`;
the measurements are in docs/performance.md).

No bounds are checked (it is meant for hot loops): x, y, mass must hold a + min(n, 8)
entries, dst at least pos + 8. x, y, mass are 1-D C-contiguous float64; dst is a
writable 1-D C-contiguous uint32 array (none need be aligned: the loads and the store
assume 1-byte alignment, which costs nothing on x86); a, n, k, pos are integers;
j < 2**32; h2 finite and s not -0.0 (a non-hit adds +0: the lut block's lanes past the
run load m_j = 0, whose term is +0 only while h2 is finite; a sum that starts at +0 and
adds non-negative terms never is -0).

``force_block4(x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk, dk, inv_h, h, c_p, c_v,
sx, sy)`` takes the neighbours ids[p], ..., ids[p + min(n, 4) - 1] of one particle's list
at once: the pair terms of seed Eq. 3-4 as :func:`sphlab.physics.pair_forces` writes them
(the same operations in the same order per lane: one vector square root and one vector
division for the four pairs), added to (sx, sy) one after the other in list order, so the
sums are the scalar loop's bit for bit. The neighbours' values are scalar loads put into
vectors (a lane at or past n repeats the last valid neighbour and adds -0, which changes
no sum); LLVM's
gathers were slower on the CPUs measured (docs/performance.md). Returns the new (sx, sy).
No bounds are checked either: n >= 1, ids must hold p + min(n, 4) entries and x, ..., dev
every id; x, y, u, v, vol, dev are 1-D C-contiguous float64, ids a 1-D C-contiguous
integer array, p and n integers.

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


def _block_codegen(pack: str, self_test: bool = True, inside: bool = False):
    """The code of one block; ``pack`` ('compress' or 'lut') says how the hits' ids are
    packed (the module docstring). self_test False: the block omits the test j != k (for
    a run of another column than k's, which cannot hold k). inside: the eight lanes
    a .. a + 7 lie inside the arrays, so they are loaded with plain vector loads (the
    lanes past the run are then left out of the terms by the run's mask)."""

    def codegen(context, builder, signature, args):
        x_v, y_v, m_v, a_v, n_v, k_v, xk_v, yk_v, h2_v, dst_v, pos_v, s_v = args
        x_p, y_p, m_p, dst_p = (
            context.make_array(signature.args[i])(context, builder, v).data
            for i, v in ((0, x_v), (1, y_v), (2, m_v), (9, dst_v)))
        a_v, n_v, k_v, pos_v = (context.cast(builder, v, signature.args[i], types.uint64)
                                for i, v in ((3, a_v), (4, n_v), (5, k_v), (10, pos_v)))
        i8, i32, i64 = ir.IntType(8), ir.IntType(32), ir.IntType(64)
        vi32 = ir.VectorType(i32, LANES)
        # the lut block works in two halves of four lanes (one 256-bit vector of float64
        # each), so that LLVM keeps each half's compare mask as it is; the compress block
        # in one vector of eight lanes, as its compress takes them
        width = LANES // 2 if pack == "lut" else LANES
        f64 = ir.DoubleType()
        vi64, vf64 = ir.VectorType(i64, width), ir.VectorType(f64, width)
        mask_ty = ir.VectorType(ir.IntType(1), width)

        def splat(value, ty, lanes=width):
            one = builder.insert_element(ir.Constant(ty, ir.Undefined), value,
                                         ir.Constant(i32, 0))
            return builder.shuffle_vector(one, one, ir.Constant(ir.VectorType(i32, lanes),
                                                                [0] * lanes))

        masked_load = _declare(builder.module,
                               ir.FunctionType(vf64, [vf64.as_pointer(), i32, mask_ty, vf64]),
                               f"llvm.masked.load.v{width}f64.p0")
        zero = ir.Constant(vf64, [0.0] * width)
        xk, yk, h2s = splat(xk_v, vf64), splat(yk_v, vf64), splat(h2_v, vf64)
        total = s_v
        bits = ir.Constant(i8, 0)
        hits = []
        for first in range(0, LANES, width):
            lane = ir.Constant(vi64, list(range(first, first + width)))
            valid = builder.icmp_unsigned("<", lane, splat(n_v, vi64))  # lanes of the run
            at = builder.add(a_v, ir.Constant(i64, first))

            def load(ptr, at=at, valid=valid):
                where = builder.bitcast(builder.gep(ptr, [at]), vf64.as_pointer())
                if inside:
                    return builder.load(where, align=1)
                return builder.call(masked_load, [where, ir.Constant(i32, 1), valid, zero])

            xj, yj, mj = load(x_p), load(y_p), load(m_p)
            dx = builder.fsub(xk, xj)
            dy = builder.fsub(yk, yj)
            r2 = builder.fadd(builder.fmul(dx, dx), builder.fmul(dy, dy))
            near = builder.fcmp_ordered("<", r2, h2s)
            if self_test:
                j = builder.add(splat(a_v, vi64), lane)
                near = builder.and_(near, builder.icmp_unsigned("!=", j, splat(k_v, vi64)))
            if pack == "compress" or inside:
                near = builder.and_(near, valid)
            # (masked loads without the run's mask: a lane past the run loaded m_j = 0, so
            # its term is +-0, as a non-neighbour's, which adds nothing: s is never -0)
            z = builder.fsub(h2s, r2)  # m_j z^3, evaluated as ((m_j z) z) z like density_pair
            term = builder.select(near, builder.fmul(builder.fmul(builder.fmul(mj, z), z), z),
                                  zero)
            for i in range(width):  # in candidate order
                total = builder.fadd(total, builder.extract_element(term, ir.Constant(i32, i)))
            hits.append(near)
        if pack == "compress":
            compress = _declare(builder.module, ir.FunctionType(vi32, [vi32, mask_ty, vi32]),
                                f"llvm.experimental.vector.compress.v{LANES}i32")
            j = builder.add(splat(a_v, vi64), ir.Constant(vi64, list(range(LANES))))
            packed = builder.call(compress, [builder.trunc(j, vi32), hits[0],
                                             ir.Constant(vi32, ir.Undefined)])
            bits = builder.bitcast(hits[0], i8)
        else:  # the hits' lane numbers from the table, + a
            for half, near in enumerate(hits):
                hb = builder.zext(builder.bitcast(near, ir.IntType(width)), i8)
                bits = builder.or_(bits, builder.shl(hb, ir.Constant(i8, half * width)))
            # the lanes of the run, (1 << min(n, 8)) - 1
            some = builder.sub(builder.shl(ir.Constant(i64, 1),
                                           builder.and_(n_v, ir.Constant(i64, LANES - 1))),
                               ir.Constant(i64, 1))
            run = builder.select(builder.icmp_unsigned(">=", n_v, ir.Constant(i64, LANES)),
                                 ir.Constant(i64, (1 << LANES) - 1), some)
            bits = builder.and_(bits, builder.trunc(run, i8))
            row = builder.gep(_hit_lanes(builder.module),
                              [ir.Constant(i64, 0), builder.zext(bits, i64)], inbounds=True)
            packed = builder.add(splat(builder.trunc(a_v, i32), vi32, LANES),
                                 builder.load(row, align=32))
        builder.store(packed, builder.bitcast(builder.gep(dst_p, [pos_v]), vi32.as_pointer()),
                      align=1)
        popcount = _declare(builder.module, ir.FunctionType(i8, [i8]), "llvm.ctpop.i8")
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


def _inside_block(name: str, pack: str, self_test: bool):
    """A block intrinsic for eight lanes a .. a + 7 inside the arrays (plain loads)."""

    def typer(typingctx, x, y, mass, a, n, k, xk, yk, h2, dst, pos, s):
        sig = _block_signature(name, x, y, mass, a, n, k, xk, yk, h2, dst, pos, s)
        return sig, _block_codegen(pack, self_test=self_test, inside=True)

    typer.__name__ = name
    typer.__doc__ = (f"As :func:`search_block8{'_lut' if pack == 'lut' else ''}`, with "
                     "x, y, mass holding the eight lanes a .. a + 7 (plain loads)"
                     + ("" if self_test else "; for a run of another column than k's: "
                        "without the test j != k (a candidate j == k would count as a "
                        "hit)") + ".")
    return intrinsic(typer)


_COMPRESS = "compress" if has_compress() else "lut"
search_block8_inside = _inside_block("search_block8_inside", _COMPRESS, True)
search_block8_inside_other = _inside_block("search_block8_inside_other", _COMPRESS, False)
search_block8_lut_inside = _inside_block("search_block8_lut_inside", "lut", True)
search_block8_lut_inside_other = _inside_block("search_block8_lut_inside_other", "lut",
                                               False)


FORCE_LANES = 4  # neighbours per block of force_block4 (one 256-bit vector of float64)


def _force_signature(x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk, dk, inv_h, h, c_p,
                     c_v, sx, sy):
    """The signature of force_block4, or a TypingError naming the argument that does not
    fit."""
    fn = "force_block4"
    for name, ty in (("x", x), ("y", y), ("u", u), ("v", v), ("vol", vol), ("dev", dev)):
        _check_array(fn, name, ty, types.float64)
    if not (isinstance(ids, types.Array) and isinstance(ids.dtype, types.Integer)
            and ids.ndim == 1 and ids.layout == "C"):
        raise TypingError(f"{fn}: ids must be a 1-D C-contiguous integer array, got {ids}")
    for name, ty in (("p", p), ("n", n)):
        if not isinstance(ty, types.Integer):
            raise TypingError(f"{fn}: {name} must be an integer, got {ty}")
    for name, ty in (("xk", xk), ("yk", yk), ("uk", uk), ("vk", vk), ("dk", dk),
                     ("inv_h", inv_h), ("h", h), ("c_p", c_p), ("c_v", c_v), ("sx", sx),
                     ("sy", sy)):
        if ty != types.float64:
            raise TypingError(f"{fn}: {name} must be a float64, got {ty}")
    return types.UniTuple(types.float64, 2)(x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk,
                                            dk, inv_h, h, c_p, c_v, sx, sy)


def _force_codegen(context, builder, signature, args):
    """The code of one block of force_block4 (the module docstring)."""
    lanes = FORCE_LANES
    arrays, (p_v, n_v), scalars = args[:7], args[7:9], args[9:18]
    sx, sy = args[18:]
    xp, yp, up, vp, volp, devp, idsp = (
        context.make_array(signature.args[i])(context, builder, a).data
        for i, a in enumerate(arrays))
    p_v, n_v = (context.cast(builder, a, signature.args[7 + i], types.uint64)
                for i, a in enumerate((p_v, n_v)))
    xk, yk, uk, vk, dk, inv_h, h, c_p, c_v = scalars
    id_type = signature.args[6].dtype
    i32, i64, f64 = ir.IntType(32), ir.IntType(64), ir.DoubleType()
    vf = ir.VectorType(f64, lanes)

    def splat(value):
        vec = ir.Constant(vf, ir.Undefined)
        for t in range(lanes):
            vec = builder.insert_element(vec, value, ir.Constant(i32, t))
        return vec

    last = builder.sub(n_v, ir.Constant(i64, 1))
    valid = [builder.icmp_unsigned("<", ir.Constant(i64, t), n_v) for t in range(lanes)]
    js = []  # the lanes' neighbours; a lane past the list repeats the last one
    for t in range(lanes):
        at = builder.add(p_v, builder.select(valid[t], ir.Constant(i64, t), last))
        j = builder.load(builder.gep(idsp, [at]))
        if id_type.bitwidth < 64:
            j = builder.sext(j, i64) if id_type.signed else builder.zext(j, i64)
        js.append(j)

    def gather(ptr):
        vec = ir.Constant(vf, ir.Undefined)
        for t in range(lanes):
            vec = builder.insert_element(vec, builder.load(builder.gep(ptr, [js[t]])),
                                         ir.Constant(i32, t))
        return vec

    xj, yj, uj, vj, volj, devj = (gather(a) for a in (xp, yp, up, vp, volp, devp))
    fadd, fsub, fmul = builder.fadd, builder.fsub, builder.fmul
    # the operations of pair_forces, lane by lane, in its order
    dx = fsub(splat(xk), xj)
    dy = fsub(splat(yk), yj)
    sqrt = _declare(builder.module, ir.FunctionType(vf, [vf]), f"llvm.sqrt.v{lanes}f64")
    r = builder.call(sqrt, [fadd(fmul(dx, dx), fmul(dy, dy))])
    omq = fsub(splat(ir.Constant(f64, 1.0)), fmul(r, splat(inv_h)))  # 1 - r / h
    w = fmul(volj, omq)
    wp = builder.fdiv(fmul(fmul(fmul(splat(c_p), fadd(splat(dk), devj)), omq), splat(h)), r)
    du = fsub(splat(uk), uj)
    dv = fsub(splat(vk), vj)
    cv = splat(c_v)
    ncv = builder.fneg(cv)
    apart = builder.fcmp_ordered(">", r, splat(ir.Constant(f64, 0.0)))
    tx = fmul(w, builder.select(apart, fsub(fmul(wp, dx), fmul(cv, du)), fmul(ncv, du)))
    ty = fmul(w, builder.select(apart, fsub(fmul(wp, dy), fmul(cv, dv)), fmul(ncv, dv)))
    zero = ir.Constant(f64, -0.0)  # x + (-0) is x for every x, signed zeros included
    for t in range(lanes):  # in list order; a lane past the list adds nothing
        sx = fadd(sx, builder.select(valid[t], builder.extract_element(tx, ir.Constant(i32, t)),
                                     zero))
        sy = fadd(sy, builder.select(valid[t], builder.extract_element(ty, ir.Constant(i32, t)),
                                     zero))
    return context.make_tuple(builder, signature.return_type, [sx, sy])


@intrinsic
def force_block4(typingctx, x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk, dk, inv_h, h,
                 c_p, c_v, sx, sy):
    """One block of up to 4 neighbours ids[p:p + min(n, 4)] of particle k: their pair
    terms of seed Eq. 3-4 added to (sx, sy) in list order; returns the new (sx, sy)."""
    sig = _force_signature(x, y, u, v, vol, dev, ids, p, n, xk, yk, uk, vk, dk, inv_h, h,
                           c_p, c_v, sx, sy)
    return sig, _force_codegen
