"""A Cholesky factorisation of a symmetric positive definite band matrix, in tiles of ``TILE`` x ``TILE``.

The interior-point method of the reduced form (``interior_point.py``) factors one S x S
matrix an iteration: a weighted 9-point Laplacian on the lattice of column segments,
numbered so that its band is narrow.  LAPACK's band Cholesky (``scipy.linalg.cholesky_banded``,
``dpbtrf``) works on the same band but is called from Python once a factor, with its own
threads; this factorisation runs inside the numba-compiled iteration, single-threaded, on
the matrix's *envelope*: row tile ``I`` is stored from column tile ``first[I]`` on (what
is left of it is zero in the matrix and stays zero in the factor), and the updates are
dot products over tiles, vectorised by hand in four lanes (``_tile_update``; the band solve's
``_lane_sums_codegen``).

**Storage.**  ``L`` has ``NB * TILE`` rows (``NB`` tiles; the matrix padded with an
identity to a whole tile) and ``(P + 1) * TILE`` columns: row ``i`` holds the matrix's
row ``i`` (its lower part) from column ``(i // TILE - P) * TILE`` on, ``P`` the band's
width in tiles.  :func:`pack` builds that storage from a dense matrix, :func:`unpack`
reads the factor back (both for tests and for anyone checking the factor against a
library).
"""

from __future__ import annotations

import math

import llvmlite.binding as llvm
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils, event
from numba.extending import intrinsic

#: how many run-time checks that the rows a loop reads and writes do not overlap LLVM may make before it vectorises
#: the loop, while the reduced form's kernels compile (its own limits, 8 and 128, leave the interior-point method's
#: cone kernels scalar: their loops read and write tens of rows of the cones' arrays, which numba does not tell LLVM
#: are apart)
MEMORY_CHECKS = 1024
#: LLVM's own limits (``-runtime-memory-check-threshold``, ``-vectorize-memory-check-threshold``), set back after
LLVM_MEMORY_CHECKS = (8, 128)


def _memory_checks(runtime: int, vectorize: int) -> None:
    """Set LLVM's limits on the run-time overlap checks of a loop it vectorises (process-wide, for what compiles next)."""
    llvm.set_option("", f"-runtime-memory-check-threshold={runtime}")
    llvm.set_option("", f"-vectorize-memory-check-threshold={vectorize}")


#: the modules whose kernels compile with ``MEMORY_CHECKS``: this one and the interior-point method's (so that the
#: factorisation's machine code is the same whichever of them compiles it first, and so caches it)
VECTORISED_MODULES = frozenset({__name__, __name__.rsplit(".", 1)[0] + ".interior_point"})


class _Vectorising(event.Listener):
    """Raises LLVM's limits on a loop's overlap checks (``MEMORY_CHECKS``) while a kernel of ``VECTORISED_MODULES``
    compiles, with what it compiles inside, and sets them back after: numba's compile events (``numba:compile``, only
    where its cache holds no machine code), so that the rest of the process compiles as it would without them."""

    def __init__(self):
        self.depth = 0

    def on_start(self, ev):
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        ours = getattr(getattr(dispatcher, "py_func", None), "__module__", None) in VECTORISED_MODULES
        if self.depth or ours:
            if self.depth == 0:
                _memory_checks(MEMORY_CHECKS, MEMORY_CHECKS)
            self.depth += 1

    def on_end(self, ev):
        if self.depth:
            self.depth -= 1
            if self.depth == 0:
                _memory_checks(*LLVM_MEMORY_CHECKS)


event.register("numba:compile", _Vectorising())


#: the size of the dense tiles of the band Cholesky factorisation
TILE = 8


def pack(A: np.ndarray) -> tuple[np.ndarray, int, np.ndarray]:
    """The band storage of the lower part of the symmetric matrix ``A``: ``(L, P, first)``.

    Padded to a whole number of tiles with an identity block; ``P`` is the band's width in
    tiles and ``first[I]`` the first column tile of row tile ``I`` holding a non-zero.
    """
    n = A.shape[0]
    NB = (n + TILE - 1) // TILE
    full = np.eye(NB * TILE)
    full[:n, :n] = A
    rows, cols = np.nonzero(np.tril(full))
    first = np.arange(NB)
    np.minimum.at(first, rows // TILE, cols // TILE)
    P = int(np.max(np.arange(NB) - first)) if NB else 0
    L = np.zeros((NB * TILE, (P + 1) * TILE))
    for i in range(NB * TILE):
        o = (i // TILE - P) * TILE
        lo = max(0, o)
        L[i, lo - o:i + 1 - o] = full[i, lo:i + 1]
    return L, P, first


def unpack(L: np.ndarray, P: int, n: int) -> np.ndarray:
    """The dense lower-triangular ``n`` x ``n`` matrix held in band storage ``L`` (the factor after :func:`band_cholesky`)."""
    out = np.zeros((L.shape[0], L.shape[0]))
    for i in range(L.shape[0]):
        o = (i // TILE - P) * TILE
        lo = max(0, o)
        out[i, lo:i + 1] = L[i, lo - o:i + 1 - o]
    return out[:n, :n]


def lane_totals(context, builder, signature, accs):
    """The tuple (``signature``'s return type) of the ``<4 x double>`` accumulators ``accs``' totals, each added as
    ``(l0 + l2) + (l1 + l3)``: the order of the lane sums of this module's and ``nested_dissection``'s kernels."""
    out = cgutils.get_null_value(context.get_value_type(signature.return_type))
    for k, acc in enumerate(accs):
        v = builder.load(acc)
        e = [builder.extract_element(v, ir.Constant(ir.IntType(32), lane)) for lane in range(4)]
        out = builder.insert_value(out, builder.fadd(builder.fadd(e[0], e[2]), builder.fadd(e[1], e[3])), k)
    return out


def _lane_sums_codegen(pairs):
    """The code of a sum of products in four lanes: for each (a, b) of ``pairs`` (indices of the array arguments), the
    sum over g < count (the last argument, a multiple of 4) of ``a[g] b[g]``, lane l holding the terms g = l mod 4,
    each an exactly rounded ``fma`` onto the last, the lanes then added as ``(l0 + l2) + (l1 + l3)``.

    The sums are vectorised by hand (``<4 x double>`` loads and ``llvm.fma`` in the IR) rather than by LLVM under
    ``fastmath``: LLVM's reassociation of a sum depends on where the loop is compiled (on its own, or inlined into a
    caller compiled in the same process), so a run whose compile cache was filled otherwise rounded otherwise; these
    operations carry no licence, so every compile of them rounds alike.  The lanes and their order are the ones LLVM
    chose for the same loop on its own, so the sums are those of the kernel as it was compiled alone."""

    def codegen(context, builder, signature, args):
        vt = ir.VectorType(ir.DoubleType(), 4)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt, vt, vt]), "llvm.fma.v4f64")
        data = [context.make_array(ty)(context, builder, a).data for ty, a in zip(signature.args[:-1], args[:-1])]
        count = args[-1]
        accs = [cgutils.alloca_once_value(builder, ir.Constant(vt, [0.0] * 4)) for _ in pairs]
        with cgutils.for_range(builder, builder.sdiv(count, ir.Constant(count.type, 4))) as loop:
            g = builder.mul(loop.index, ir.Constant(count.type, 4))
            rows = [builder.load(builder.bitcast(builder.gep(d, [g]), vt.as_pointer()), align=8) for d in data]
            for acc, (a, b) in zip(accs, pairs):
                builder.store(builder.call(fma, [rows[a], rows[b], builder.load(acc)]), acc)
        return lane_totals(context, builder, signature, accs)

    return codegen


@intrinsic
def _row_sums(typingctx, r0, r1, r2, r3, r4, r5, r6, r7, x, count):
    """The eight sums over g < count of ``r_k[g] x[g]`` (1-D contiguous float64 arrays), in four lanes
    (``_lane_sums_codegen``)."""
    sig = types.UniTuple(types.float64, 8)(r0, r1, r2, r3, r4, r5, r6, r7, x, count)
    return sig, _lane_sums_codegen([(k, 8) for k in range(8)])


def _vector_type():
    """LLVM's ``<4 x double>``."""
    return ir.VectorType(ir.DoubleType(), 4)


def _element(builder, data, ncols, row, col):
    """The address of entry (row, col) of a C-ordered 2-D float64 array (``data``, ``ncols`` columns)."""
    return builder.gep(data, [builder.add(builder.mul(row, ncols), col)])


def _vector_at(builder, address):
    """``address`` (a double*) as a <4 x double>*."""
    return builder.bitcast(address, _vector_type().as_pointer())


def _shuffle(builder, a, b, mask):
    """The lanes ``mask`` of the concatenation of ``a`` and ``b`` (``<4 x double>`` each)."""
    return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(ir.IntType(32), 4), mask))


def _lane_totals4(builder, a, b, c, d):
    """The four accumulators' totals as one vector ``(total(a), total(b), total(c), total(d))``, each added as
    ``(l0 + l2) + (l1 + l3)`` (``lane_totals``' order), by shuffles: the same sums, four at a time."""
    ab = builder.fadd(_shuffle(builder, a, b, [0, 1, 4, 5]), _shuffle(builder, a, b, [2, 3, 6, 7]))
    cd = builder.fadd(_shuffle(builder, c, d, [0, 1, 4, 5]), _shuffle(builder, c, d, [2, 3, 6, 7]))
    return builder.fadd(_shuffle(builder, ab, cd, [0, 2, 4, 6]), _shuffle(builder, ab, cd, [1, 3, 5, 7]))


def _transpose4(builder, a, b, c, d):
    """The 4 x 4 block whose rows are the vectors ``a, b, c, d``, transposed (its columns)."""
    t0 = _shuffle(builder, a, b, [0, 4, 2, 6])
    t1 = _shuffle(builder, a, b, [1, 5, 3, 7])
    t2 = _shuffle(builder, c, d, [0, 4, 2, 6])
    t3 = _shuffle(builder, c, d, [1, 5, 3, 7])
    return (_shuffle(builder, t0, t2, [0, 1, 4, 5]), _shuffle(builder, t1, t3, [0, 1, 4, 5]),
            _shuffle(builder, t0, t2, [2, 3, 6, 7]), _shuffle(builder, t1, t3, [2, 3, 6, 7]))


def _splat(builder, x):
    """The double ``x`` in all four lanes."""
    vt = _vector_type()
    v = builder.insert_element(ir.Constant(vt, ir.Undefined), x, ir.Constant(ir.IntType(32), 0))
    return _shuffle(builder, v, v, [0, 0, 0, 0])


@intrinsic
def _tile_update(typingctx, L, i, oi, j, oj, g0, n):
    """Tile (i, j) of ``band_cholesky`` updated from the tiles to its left, in place: for r, c < TILE,
    ``L[i + r, j + c - oi] -= sum over g in [g0, g0 + TILE n) of L[i + r, g - oi] L[j + c, g - oj]``
    (``L`` 2-D, C-ordered, float64; ``n`` >= 1 tiles).

    By blocks of 2 rows x 4 columns, each entry's sum in four lanes (``_lane_sums_codegen``'s sums, term by term the
    same ``fma``\\ s), the lanes of four entries then added at once by shuffles in ``lane_totals``' order and taken from
    the row's four entries by one vector subtraction: each entry rounds as its own lane sum subtracted from it alone
    would.  One call a tile: no slices made, and four horizontal sums a vector instead of a scalar each (2 x 4
    rather than 4 x 4 blocks: the 4 x 4 loop's 16 accumulators and 8 rows do not fit AVX2's 16 vector registers and
    spill)."""
    sig = types.none(L, types.intp, types.intp, types.intp, types.intp, types.intp, types.intp)

    def codegen(context, builder, signature, args):
        vt = _vector_type()
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt, vt, vt]), "llvm.fma.v4f64")
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        data = arr.data
        ncols = cgutils.unpack_tuple(builder, arr.shape, 2)[1]
        _, i, oi, j, oj, g0, n = args
        k = lambda v: ir.Constant(i.type, v)  # noqa: E731
        left_i = builder.sub(g0, oi)
        left_j = builder.sub(g0, oj)
        for r in range(0, TILE, 2):
            xs = [_element(builder, data, ncols, builder.add(i, k(r + rr)), left_i) for rr in range(2)]
            for c in range(0, TILE, 4):
                ys = [_element(builder, data, ncols, builder.add(j, k(c + cc)), left_j) for cc in range(4)]
                accs = [[cgutils.alloca_once_value(builder, ir.Constant(vt, [0.0] * 4)) for _ in range(4)]
                        for _ in range(2)]
                with cgutils.for_range(builder, n) as loop:
                    # a tile's width (two vectors) an iteration: half the loop's control, the same sums in order
                    for half in range(0, TILE, 4):
                        g = builder.add(builder.mul(loop.index, k(TILE)), k(half))
                        xv = [builder.load(_vector_at(builder, builder.gep(x, [g])), align=8) for x in xs]
                        yv = [builder.load(_vector_at(builder, builder.gep(y, [g])), align=8) for y in ys]
                        for rr in range(2):
                            for cc in range(4):
                                acc = accs[rr][cc]
                                builder.store(builder.call(fma, [xv[rr], yv[cc], builder.load(acc)]), acc)
                for rr in range(2):
                    total = _lane_totals4(builder, *[builder.load(a) for a in accs[rr]])
                    out = _vector_at(builder, _element(builder, data, ncols, builder.add(i, k(r + rr)),
                                                       builder.sub(builder.add(j, k(c)), oi)))
                    builder.store(builder.fsub(builder.load(out, align=8), total), out, align=8)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _divide_tile(typingctx, L, row, col, D, inv, b):
    """The tile ``L[row:row + TILE, col:col + TILE]`` divided, in place, by the transposed diagonal factor ``D``
    (``D[k, c]`` its entry (c, k)) whose inverse diagonal is ``inv[b:b + TILE]``: a column at a time,
    ``X[:, c] = (X[:, c] - X[:, 0] D[0, c] - ... - X[:, c - 1] D[c - 1, c]) inv[b + c]``, each product rounded, then
    subtracted, in that order (what the scalar loop does); four rows at once, their columns by a transpose in
    registers."""
    sig = types.none(L, types.intp, types.intp, D, inv, types.intp)

    def codegen(context, builder, signature, args):
        arr = context.make_array(signature.args[0])(context, builder, args[0])
        data = arr.data
        ncols = cgutils.unpack_tuple(builder, arr.shape, 2)[1]
        dd = context.make_array(signature.args[3])(context, builder, args[3]).data
        iv = context.make_array(signature.args[4])(context, builder, args[4]).data
        _, row, col, _, _, b = args
        k = lambda v: ir.Constant(row.type, v)  # noqa: E731
        dsplat = {}
        for c in range(TILE):
            for kk in range(c):
                dsplat[kk, c] = _splat(builder, builder.load(builder.gep(dd, [k(kk * TILE + c)])))
        isplat = [_splat(builder, builder.load(builder.gep(iv, [builder.add(b, k(c))]))) for c in range(TILE)]
        halves = range(0, TILE, 4)
        outs = {h: [[_vector_at(builder, _element(builder, data, ncols, builder.add(row, k(h + r)),
                                                  builder.add(col, k(q)))) for q in range(0, TILE, 4)]
                    for r in range(4)] for h in halves}
        C = {h: [] for h in halves}
        for h in halves:
            for q in range(TILE // 4):
                C[h].extend(_transpose4(builder, *[builder.load(outs[h][r][q], align=8) for r in range(4)]))
        # the two halves' columns interleaved: each column waits on the one before it, the halves do not
        for c in range(TILE):
            for h in halves:
                v = C[h][c]
                for kk in range(c):
                    v = builder.fsub(v, builder.fmul(C[h][kk], dsplat[kk, c]))
                C[h][c] = builder.fmul(v, isplat[c])
        for h in halves:
            for q in range(TILE // 4):
                rows = _transpose4(builder, *C[h][4 * q:4 * q + 4])
                for r in range(4):
                    builder.store(rows[r], outs[h][r][q], align=8)
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True)
def band_cholesky(L, P, first, inv):
    """Cholesky factor, in place, of the symmetric positive definite matrix stored by rows of its band.

    Row i of ``L`` holds the matrix's row i from column ``(i // TILE - P) * TILE`` on (its
    lower part); row tile I starts at column tile ``first[I]`` (the envelope, which the
    factor keeps).  Left-looking by tiles of TILE x TILE: each tile's update from the tiles
    to its left is 2 x 4 blocks of dot products (``_tile_update``), then the diagonal tile is
    factored and the tiles below it divided by it (``_divide_tile``).  ``inv`` receives the diagonal's inverses.  Tiles
    with vectorised dot products rather than scalar updates, and inside the compiled
    iteration rather than LAPACK's ``dpbtrf`` called from Python: faster than both at the
    reduced form's sizes (thousands of unknowns, a band of tens), and single-threaded
    (threads do not pay on a factor this small: LAPACK's own made it slower).  The
    diagonal tiles are factored in a local copy, column by column, so that each column's
    sums run along the tile's eight rows at once (row by row each sum waits on the last);
    the tiles below a diagonal tile are divided by it one at a time, column by column, four
    rows at once in registers (transposed by shuffles, each entry's operations those of the
    scalar loop in its order).  The timings
    behind these choices are in ``docs/numerics-details.md`` (section "Design history").
    Returns False if the matrix is not positive definite.
    """
    NB = L.shape[0] // TILE
    D = np.empty((TILE, TILE))
    for J in range(NB):
        oj = (J - P) * TILE
        b = J * TILE
        last = min(J + P, NB - 1)
        for I in range(J, last + 1):
            if first[I] > J:
                continue
            oi = (I - P) * TILE
            k0 = max(first[I], first[J])
            if k0 < J:
                _tile_update(L, I * TILE, oi, b, oj, k0 * TILE, J - k0)
            if I == J:
                # factored in a copy, its transpose (column c in D[c]): each column's update runs along the
                # rows below it (the same operations in the same order per entry as row by row)
                for r in range(TILE):
                    for c in range(r + 1):
                        D[c, r] = L[b + r, b + c - oi]
                for c in range(TILE):
                    for k in range(c):
                        d = D[k, c]
                        for r in range(c, TILE):
                            D[c, r] -= D[k, r] * d
                    s = D[c, c]
                    if not s > 0.0:
                        return False
                    d = math.sqrt(s)
                    D[c, c] = d
                    inv[b + c] = 1.0 / d
                    for r in range(c + 1, TILE):
                        D[c, r] *= inv[b + c]
                for r in range(TILE):
                    for c in range(r + 1):
                        L[b + r, b + c - oi] = D[c, r]
            else:
                _divide_tile(L, I * TILE, b - oi, D, inv, b)
    return True


@intrinsic
def _rows_axpy(typingctx, x, r0, r1, r2, r3, r4, r5, r6, r7, v, count):
    """``x[g] -= r0[g] v[0] + r1[g] v[1] + ... + r7[g] v[7]`` for g < count (a multiple of 4; 1-D contiguous float64
    arrays, ``v`` a UniTuple of 8 floats), the sum added left to right, each product rounded, four g at a time in
    ``<4 x double>``: what the scalar loop computes, element by element."""
    sig = types.none(x, r0, r1, r2, r3, r4, r5, r6, r7, v, count)

    def codegen(context, builder, signature, args):
        data = [context.make_array(ty)(context, builder, a).data for ty, a in zip(signature.args[:9], args[:9])]
        vs = [_splat(builder, builder.extract_value(args[9], k)) for k in range(8)]
        count = args[10]
        with cgutils.for_range(builder, builder.sdiv(count, ir.Constant(count.type, 4))) as loop:
            g = builder.mul(loop.index, ir.Constant(count.type, 4))
            rows = [builder.load(_vector_at(builder, builder.gep(d, [g])), align=8) for d in data[1:]]
            total = builder.fmul(rows[0], vs[0])
            for k in range(1, 8):
                total = builder.fadd(total, builder.fmul(rows[k], vs[k]))
            at = _vector_at(builder, builder.gep(data[0], [g]))
            builder.store(builder.fsub(builder.load(at, align=8), total), at, align=8)
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True)
def band_solve(L, P, first, inv, x):
    """Solve ``L L^T x = b`` in place (``x`` holds b) with the factor of ``band_cholesky``, a row tile at a time.

    Forward: the eight rows' sums over the tiles to their left in one pass, in four lanes
    each (``_row_sums``: vectorised, the same in every compile), then the diagonal tile;
    backward: the diagonal tile transposed, then its eight rows' contributions to the
    entries on their left in one pass, four entries at a time (``_rows_axpy``).
    """
    NB = L.shape[0] // TILE
    for I in range(NB):
        o = (I - P) * TILE
        g0 = first[I] * TILE
        g1 = I * TILE
        # the eight rows' sums over the tiles to the left in one pass (independent of each other), then the tile
        a0, a1, a2, a3, a4, a5, a6, a7 = _row_sums(L[g1, g0 - o:], L[g1 + 1, g0 - o:], L[g1 + 2, g0 - o:],
                                                   L[g1 + 3, g0 - o:], L[g1 + 4, g0 - o:], L[g1 + 5, g0 - o:],
                                                   L[g1 + 6, g0 - o:], L[g1 + 7, g0 - o:], x[g0:], g1 - g0)
        x[g1] -= a0
        x[g1 + 1] -= a1
        x[g1 + 2] -= a2
        x[g1 + 3] -= a3
        x[g1 + 4] -= a4
        x[g1 + 5] -= a5
        x[g1 + 6] -= a6
        x[g1 + 7] -= a7
        for r in range(TILE):
            row = L[g1 + r]
            s = x[g1 + r]
            for g in range(g1, g1 + r):
                s -= row[g - o] * x[g]
            x[g1 + r] = s * inv[g1 + r]
    for I in range(NB - 1, -1, -1):
        o = (I - P) * TILE
        g0 = first[I] * TILE
        g1 = I * TILE
        for r in range(TILE - 1, -1, -1):
            s = x[g1 + r]
            for k in range(r + 1, TILE):
                s -= L[g1 + k, g1 + r - o] * x[g1 + k]
            x[g1 + r] = s * inv[g1 + r]
        _rows_axpy(x[g0:], L[g1, g0 - o:], L[g1 + 1, g0 - o:], L[g1 + 2, g0 - o:], L[g1 + 3, g0 - o:],
                   L[g1 + 4, g0 - o:], L[g1 + 5, g0 - o:], L[g1 + 6, g0 - o:], L[g1 + 7, g0 - o:],
                   (x[g1], x[g1 + 1], x[g1 + 2], x[g1 + 3], x[g1 + 4], x[g1 + 5], x[g1 + 6], x[g1 + 7]), g1 - g0)
