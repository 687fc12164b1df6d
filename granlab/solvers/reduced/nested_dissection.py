"""A supernodal Cholesky factorisation of the interior-point matrix in a nested-dissection order.

The interior-point method of the reduced form factors one S x S matrix an iteration, a
weighted 9-point Laplacian on the lattice of column segments.  ``band_cholesky`` factors
it in the lattice's row order, over its envelope: about S w^2 operations for a band of w
(w about the lattice's width).  Numbered by nested dissection instead (George 1973) the
factor has fewer entries and needs fewer operations: each part of the lattice is cut in
two by one lattice line (a 9-point stencil couples only neighbouring lines, so a line
separates its two sides), the two halves are numbered first, recursively, and the line
last (``dissection_order``).

**Supernodes.**  Each part of the dissection (a line, or a small part left whole: a leaf)
is one supernode: a run of consecutive columns stored as one dense block of all the rows
any of its columns reaches in the factor (``symbolic``).  ``supernodal_cholesky`` factors
the blocks in order, right-looking: a block's columns are factored among themselves
(left-looking, column by column), then its rows below the block update the blocks of the
later columns they reach, an update column at a time, each summed in a short dense vector
and then scattered to its place.  The sums are axpy loops over contiguous rows in a fixed
order (no reassociation), so every compile rounds alike.

**Storage.**  Block ``J`` holds columns ``c0[J]`` to ``c0[J + 1] - 1`` (in the dissection's
numbering); its rows are ``rows[rptr[J]:rptr[J + 1]]``, increasing, its own columns first;
it is stored column-major from ``base[J]`` in the flat array ``Lx``: entry (row ``rows[rptr[J]
+ a]``, column ``c0[J] + c``) at ``base[J] + c * nr + a``, ``nr`` the block's row count.
The upper triangle of a block's diagonal part is stored and ignored.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .band_cholesky import lane_totals


#: the blocks' columns are padded to a multiple of this (the sums of products run in four lanes), their rows too
LANES = 4


def pack(indptr, indices, data, c0, rptr, rows, width, base, size):
    """``Lx`` holding the matrix whose lower part is the CSC ``indptr, indices, data`` (new numbering), the padding
    columns' diagonal 1."""
    Lx = np.zeros(size)
    where = np.full(c0[-1], -1, np.int64)
    for J in range(c0.shape[0] - 1):
        R = rows[rptr[J]:rptr[J + 1]]
        w = width[J]
        real = R >= 0
        where[R[real]] = np.nonzero(real)[0]
        for c in range(c0[J], c0[J + 1]):
            r = indices[indptr[c]:indptr[c + 1]]
            keep = r >= c
            Lx[base[J] + where[r[keep]] * w + (c - c0[J])] = data[indptr[c]:indptr[c + 1]][keep]
        for c in range(c0[J + 1] - c0[J], w):
            Lx[base[J] + c * w + c] = 1.0
    return Lx


def unpack(Lx, c0, rptr, rows, width, base, n):
    """The dense lower-triangular factor held in ``Lx`` (new numbering)."""
    out = np.zeros((n, n))
    for J in range(c0.shape[0] - 1):
        R = rows[rptr[J]:rptr[J + 1]]
        w = width[J]
        for i, r in enumerate(R):
            for c in range(c0[J + 1] - c0[J]):
                if r >= c0[J] + c:
                    out[r, c0[J] + c] = Lx[base[J] + i * w + c]
    return out


def _sums_at_codegen(nx, ny):
    """The code of the ``nx * ny`` sums over g < count of ``X[p_r + g] Y[q_c + g]`` (r < nx, c < ny; arguments ``X,
    p_0 .. p_{nx-1}, Y, q_0 .. q_{ny-1}, count``, X and Y contiguous float64, count a multiple of 4), ordered by
    r then c: four lanes a sum, each an exactly rounded ``fma`` onto the last, the lanes then added as ``(l0 + l2) +
    (l1 + l3)`` (vectorised by hand: no reassociation licence, so every compile of them rounds alike; the rows are
    offsets into one array rather than slices, which cost more than a short sum)."""

    def codegen(context, builder, signature, args):
        vt = ir.VectorType(ir.DoubleType(), 4)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vt, [vt, vt, vt]), "llvm.fma.v4f64")
        X = context.make_array(signature.args[0])(context, builder, args[0]).data
        Y = context.make_array(signature.args[1 + nx])(context, builder, args[1 + nx]).data
        px = args[1:1 + nx]
        qy = args[2 + nx:2 + nx + ny]
        count = args[-1]
        accs = [cgutils.alloca_once_value(builder, ir.Constant(vt, [0.0] * 4)) for _ in range(nx * ny)]
        with cgutils.for_range(builder, builder.sdiv(count, ir.Constant(count.type, 4))) as loop:
            g = builder.mul(loop.index, ir.Constant(count.type, 4))
            xs = [builder.load(builder.bitcast(builder.gep(X, [builder.add(p, g)]), vt.as_pointer()), align=8)
                  for p in px]
            ys = [builder.load(builder.bitcast(builder.gep(Y, [builder.add(q, g)]), vt.as_pointer()), align=8)
                  for q in qy]
            for r in range(nx):
                for c in range(ny):
                    acc = accs[r * ny + c]
                    builder.store(builder.call(fma, [xs[r], ys[c], builder.load(acc)]), acc)
        return lane_totals(context, builder, signature, accs)

    return codegen


@intrinsic
def _sums_2x4(typingctx, X, p0, p1, Y, q0, q1, q2, q3, count):
    """The eight sums over g < count of ``X[p_r + g] Y[q_c + g]`` (r < 2, c < 4), ``(p0 q0, .., p0 q3, p1 q0, ..)``."""
    sig = types.UniTuple(types.float64, 8)(X, p0, p1, Y, q0, q1, q2, q3, count)
    return sig, _sums_at_codegen(2, 4)


@intrinsic
def _sums_4x1(typingctx, X, p0, p1, p2, p3, Y, q0, count):
    """The four sums over g < count of ``X[p_r + g] Y[q0 + g]`` (r < 4)."""
    sig = types.UniTuple(types.float64, 4)(X, p0, p1, p2, p3, Y, q0, count)
    return sig, _sums_at_codegen(4, 1)


@numba.njit(cache=True)
def _tile_rows(Lx, p, d0, d1, d2, d3, l10, l20, l21, l30, l31, l32, s0, s1, s2, s3):
    """Row ``p``'s four entries of a column tile, less the sums ``s0 .. s3`` of the columns to the left, divided by
    the tile's factored diagonal (``d`` its diagonal's inverses, ``l`` its entries below the diagonal): forward
    substitution along the row."""
    x0 = (Lx[p] - s0) * d0
    x1 = (Lx[p + 1] - s1 - x0 * l10) * d1
    x2 = (Lx[p + 2] - s2 - x0 * l20 - x1 * l21) * d2
    x3 = (Lx[p + 3] - s3 - x0 * l30 - x1 * l31 - x2 * l32) * d3
    Lx[p] = x0
    Lx[p + 1] = x1
    Lx[p + 2] = x2
    Lx[p + 3] = x3


@numba.njit(cache=True)
def _factor_block(Lx, B, w, nr, ns):
    """Cholesky factor of block ``B`` (``nr`` rows of ``w``, ``ns`` of them its own), in place, the later blocks'
    updates already subtracted: left-looking over column tiles of four.  Each tile's diagonal 4 x 4 is updated from
    the columns to its left and factored, then every row below it in one pass: its 2 x 4 sums of products with the
    tile's rows over the columns to the left (``_sums_2x4``), less, divided by the diagonal (``_tile_rows``).  False
    if not positive definite."""
    for T in range(0, w, LANES):
        y0 = B + T * w
        # the diagonal tile: its rows' update, then its Cholesky factor (column by column)
        for a in range(T, T + LANES, 2):
            p = B + a * w
            s = _sums_2x4(Lx, p, p + w, Lx, y0, y0 + w, y0 + 2 * w, y0 + 3 * w, T)
            Lx[p + T] -= s[0]
            Lx[p + T + 1] -= s[1]
            Lx[p + T + 2] -= s[2]
            Lx[p + T + 3] -= s[3]
            Lx[p + w + T] -= s[4]
            Lx[p + w + T + 1] -= s[5]
            Lx[p + w + T + 2] -= s[6]
            Lx[p + w + T + 3] -= s[7]
        for c in range(T, T + LANES):
            pc = B + c * w
            d = Lx[pc + c]
            for q in range(T, c):
                d -= Lx[pc + q] * Lx[pc + q]
            if not d > 0.0:
                return False
            d = math.sqrt(d)
            Lx[pc + c] = d
            inv = 1.0 / d
            for a in range(c + 1, T + LANES):
                pa = B + a * w
                v = Lx[pa + c]
                for q in range(T, c):
                    v -= Lx[pa + q] * Lx[pc + q]
                Lx[pa + c] = v * inv
        t = y0 + T
        d0 = 1.0 / Lx[t]
        d1 = 1.0 / Lx[t + w + 1]
        d2 = 1.0 / Lx[t + 2 * w + 2]
        d3 = 1.0 / Lx[t + 3 * w + 3]
        l10 = Lx[t + w]
        l20 = Lx[t + 2 * w]
        l21 = Lx[t + 2 * w + 1]
        l30 = Lx[t + 3 * w]
        l31 = Lx[t + 3 * w + 1]
        l32 = Lx[t + 3 * w + 2]
        for a in range(T + LANES, nr, 2):
            p = B + a * w
            s = _sums_2x4(Lx, p, p + w, Lx, y0, y0 + w, y0 + 2 * w, y0 + 3 * w, T)
            _tile_rows(Lx, p + T, d0, d1, d2, d3, l10, l20, l21, l30, l31, l32, s[0], s[1], s[2], s[3])
            _tile_rows(Lx, p + w + T, d0, d1, d2, d3, l10, l20, l21, l30, l31, l32, s[4], s[5], s[6], s[7])
    return True


@numba.njit(cache=True)
def _scatter_row(Lx, ta, k0, k1, k2, k3, s0, s1, s2, s3):
    """Subtract ``s0 .. s3`` from the entries of the row starting at ``ta`` (-1: a padding row) in columns ``k0 ..
    k3`` (-1: none)."""
    if ta < 0:
        return
    if k0 >= 0:
        Lx[ta + k0] -= s0
    if k1 >= 0:
        Lx[ta + k1] -= s1
    if k2 >= 0:
        Lx[ta + k2] -= s2
    if k3 >= 0:
        Lx[ta + k3] -= s3


@numba.njit(cache=True)
def _scatter_lower(Lx, rel, r, b, i, q0, k0, k1, k2, k3, s0, s1, s2, s3):
    """``_scatter_row`` for row ``b + i`` of a quad of rows with itself: only its columns ``<= i``, and none where the
    row is before the run (``i < q0``)."""
    if i < q0:
        return
    _scatter_row(Lx, rel[r + b + i], k0, k1 if i >= 1 else -1, k2 if i >= 2 else -1, k3 if i >= 3 else -1,
                 s0, s1, s2, s3)


@numba.njit(cache=True)
def supernodal_cholesky(Lx, c0, rptr, rows, width, base, sptr, seg, relptr, rel):
    """Cholesky factor, in place in ``Lx``, of the symmetric positive definite matrix stored by supernodes (see the
    module's docstring; ``symbolic`` gives the index arrays).  Each block is factored (``_factor_block``), then its
    rows below it update the later blocks: for each run of them that is one later block's columns, 2 x 4 sums of
    products of its rows (``_sums_2x4``) subtracted from their places there.  Returns False if the matrix is not
    positive definite."""
    N = c0.shape[0] - 1
    for J in range(N):
        w = width[J]
        nr = rptr[J + 1] - rptr[J]
        B = base[J]
        if not _factor_block(Lx, B, w, nr, c0[J + 1] - c0[J]):
            return False
        for t in range(sptr[J], sptr[J + 1]):
            a0 = seg[t, 0]
            a1 = seg[t, 1]
            K = seg[t, 2]
            r = relptr[t] - a0  # rel[r + a]: the place of row a's start in block K
            R = rptr[J]
            ck = c0[K]  # row b of this block is column rows[R + b] - ck of block K
            # the run's rows in quads aligned with the block's (whose row count is a multiple of four)
            for b in range(a0 - a0 % LANES, a1, LANES):
                pb = B + b * w
                q0 = max(0, a0 - b)
                q1 = min(LANES, a1 - b)
                # the columns in block K of the quad's rows (-1: not in the run)
                k0 = rows[R + b] - ck if q0 <= 0 < q1 else -1
                k1 = rows[R + b + 1] - ck if q0 <= 1 < q1 else -1
                k2 = rows[R + b + 2] - ck if q0 <= 2 < q1 else -1
                k3 = rows[R + b + 3] - ck if q0 <= 3 < q1 else -1
                # the rows of the quad itself: only their entries on and below the diagonal
                s = _sums_2x4(Lx, pb, pb + w, Lx, pb, pb + w, pb + 2 * w, pb + 3 * w, w)
                _scatter_lower(Lx, rel, r, b, 0, q0, k0, k1, k2, k3, s[0], s[1], s[2], s[3])
                _scatter_lower(Lx, rel, r, b, 1, q0, k0, k1, k2, k3, s[4], s[5], s[6], s[7])
                s = _sums_2x4(Lx, pb + 2 * w, pb + 3 * w, Lx, pb, pb + w, pb + 2 * w, pb + 3 * w, w)
                _scatter_lower(Lx, rel, r, b, 2, q0, k0, k1, k2, k3, s[0], s[1], s[2], s[3])
                _scatter_lower(Lx, rel, r, b, 3, q0, k0, k1, k2, k3, s[4], s[5], s[6], s[7])
                for a in range(b + LANES, nr, 2):
                    pa = B + a * w
                    s = _sums_2x4(Lx, pa, pa + w, Lx, pb, pb + w, pb + 2 * w, pb + 3 * w, w)
                    _scatter_row(Lx, rel[r + a], k0, k1, k2, k3, s[0], s[1], s[2], s[3])
                    _scatter_row(Lx, rel[r + a + 1], k0, k1, k2, k3, s[4], s[5], s[6], s[7])
    return True


@numba.njit(cache=True)
def supernodal_solve(Lx, c0, rptr, rows, width, base, x, work):
    """Solve ``L L^T x = b`` in place (``x`` holds b, in the dissection's numbering) with the factor of
    ``supernodal_cholesky``; ``work`` at least the largest block's row count long.  Block by block: its rows'
    entries of x gathered, its own columns solved, the rows below updated (forward: four rows' sums of products at a
    time, ``_sums_4x1``; backward: an axpy a row), scattered back."""
    N = c0.shape[0] - 1
    for J in range(N):
        w = width[J]
        nr = rptr[J + 1] - rptr[J]
        R = rptr[J]
        B = base[J]
        for a in range(nr):
            work[a] = x[rows[R + a]] if rows[R + a] >= 0 else 0.0
        for T in range(0, w, LANES):
            # the tile's four rows: their sums over the columns to the left, then the tile's own triangle
            pt = B + T * w
            s = _sums_4x1(Lx, pt, pt + w, pt + 2 * w, pt + 3 * w, work, 0, T)
            for i in range(LANES):
                pc = pt + i * w
                v = work[T + i] - s[i]
                for q in range(T, T + i):
                    v -= Lx[pc + q] * work[q]
                work[T + i] = v / Lx[pc + T + i]
        for a in range(w, nr, 4):
            pa = B + a * w
            s = _sums_4x1(Lx, pa, pa + w, pa + 2 * w, pa + 3 * w, work, 0, w)
            work[a] -= s[0]
            work[a + 1] -= s[1]
            work[a + 2] -= s[2]
            work[a + 3] -= s[3]
        for a in range(nr):
            if rows[R + a] >= 0:
                x[rows[R + a]] = work[a]
    for J in range(N - 1, -1, -1):
        w = width[J]
        nr = rptr[J + 1] - rptr[J]
        R = rptr[J]
        B = base[J]
        for a in range(nr):
            work[a] = x[rows[R + a]] if rows[R + a] >= 0 else 0.0
        for a in range(w, nr, 4):
            pa = B + a * w
            v0 = work[a]
            v1 = work[a + 1]
            v2 = work[a + 2]
            v3 = work[a + 3]
            for q in range(w):
                work[q] -= ((Lx[pa + q] * v0 + Lx[pa + w + q] * v1) + Lx[pa + 2 * w + q] * v2) + Lx[pa + 3 * w + q] * v3
        for T in range(w - LANES, -1, -LANES):
            # the tile's own triangle, transposed, then its four rows' terms to the columns to the left
            pt = B + T * w
            for i in range(LANES - 1, -1, -1):
                pc = pt + i * w
                v = work[T + i] / Lx[pc + T + i]
                work[T + i] = v
                for q in range(T, T + i):
                    work[q] -= Lx[pc + q] * v
            v0 = work[T]
            v1 = work[T + 1]
            v2 = work[T + 2]
            v3 = work[T + 3]
            for q in range(T):
                work[q] -= ((Lx[pt + q] * v0 + Lx[pt + w + q] * v1) + Lx[pt + 2 * w + q] * v2) + Lx[pt + 3 * w + q] * v3
        for a in range(w):
            if rows[R + a] >= 0:
                x[rows[R + a]] = work[a]


@numba.njit(cache=True)
def _sort_by(keys, items, n):
    """``items[:n]`` and ``keys[:n]`` sorted by ``keys`` in place (heapsort: no ``np.argsort`` to compile)."""
    for start in range(n // 2 - 1, -1, -1):
        _sift(keys, items, start, n)
    for end in range(n - 1, 0, -1):
        keys[0], keys[end] = keys[end], keys[0]
        items[0], items[end] = items[end], items[0]
        _sift(keys, items, 0, end)


@numba.njit(cache=True)
def _sift(keys, items, root, n):
    """Move ``keys[root]`` (and its item) down the heap ``keys[:n]``."""
    while True:
        child = 2 * root + 1
        if child >= n:
            return
        if child + 1 < n and keys[child + 1] > keys[child]:
            child += 1
        if keys[root] >= keys[child]:
            return
        keys[root], keys[child] = keys[child], keys[root]
        items[root], items[child] = items[child], items[root]
        root = child


@numba.njit(cache=True)
def dissection(x, y, comp, ncomp, leaf):
    """The nested-dissection numbering of the lattice points at (x, y) in pockets ``comp`` (< ``ncomp``): (order,
    parts).

    ``order`` lists the points in their new order, ``parts`` the start of each part in it
    (with the point count at the end): a part of at most ``leaf`` points is left whole, its
    points in rows along its longer axis; a larger one is cut at the median of its longer
    axis by the line of points there, numbered [below the line, above it, the line], each
    side cut in turn.  Each pocket on its own.
    """
    S = x.shape[0]
    order = np.empty(S, np.int64)
    count = np.zeros(ncomp + 1, np.int64)
    for i in range(S):
        count[comp[i] + 1] += 1
    for k in range(ncomp):
        count[k + 1] += count[k]
    fill = count[:ncomp].copy()
    for i in range(S):
        order[fill[comp[i]]] = i
        fill[comp[i]] += 1
    is_part = np.zeros(S + 1, np.bool_)
    stack = np.empty((S + ncomp + 1, 2), np.int64)
    top = 0
    for k in range(ncomp):
        if count[k + 1] > count[k]:
            stack[top, 0] = count[k]
            stack[top, 1] = count[k + 1]
            top += 1
    keys = np.empty(S, np.int64)
    tmp = np.empty(S, np.int64)
    hist = np.zeros(2 * S + 2, np.int64)
    while top > 0:
        top -= 1
        s = stack[top, 0]
        e = stack[top, 1]
        x0 = x[order[s]]
        x1 = x0
        y0 = y[order[s]]
        y1 = y0
        for i in range(s, e):
            p = order[i]
            x0 = min(x0, x[p])
            x1 = max(x1, x[p])
            y0 = min(y0, y[p])
            y1 = max(y1, y[p])
        along_x = x1 - x0 >= y1 - y0
        span = max(x1 - x0, y1 - y0) + 1
        if e - s > leaf:
            # the lower median of the longer axis' coordinate (a histogram of it), and the part cut there
            c0 = x0 if along_x else y0
            c1 = x1 if along_x else y1
            for v in range(c1 - c0 + 1):
                hist[v] = 0
            for i in range(s, e):
                hist[(x[order[i]] if along_x else y[order[i]]) - c0] += 1
            seen = 0
            m = c0
            for v in range(c1 - c0 + 1):
                seen += hist[v]
                if seen > (e - s - 1) // 2:
                    m = c0 + v
                    break
            nlo = 0
            nhi = 0
            for i in range(s, e):
                c = x[order[i]] if along_x else y[order[i]]
                nlo += c < m
                nhi += c > m
            if nlo + nhi > 0:
                a, b, l = s, s + nlo, s + nlo + nhi
                for i in range(s, e):
                    p = order[i]
                    c = x[p] if along_x else y[p]
                    if c < m:
                        tmp[a] = p
                        a += 1
                    elif c > m:
                        tmp[b] = p
                        b += 1
                    else:
                        tmp[l] = p
                        l += 1
                for i in range(s, e):
                    order[i] = tmp[i]
                line = s + nlo + nhi
                for i in range(line, e):
                    keys[i - line] = y[order[i]] if along_x else x[order[i]]
                _sort_by(keys, order[line:e], e - line)
                is_part[line] = True
                if nlo > 0:
                    stack[top, 0] = s
                    stack[top, 1] = s + nlo
                    top += 1
                if nhi > 0:
                    stack[top, 0] = s + nlo
                    stack[top, 1] = line
                    top += 1
                continue
        # a leaf: rows along its longer axis
        for i in range(s, e):
            p = order[i]
            keys[i - s] = (y[p] - y0) * span + x[p] - x0 if along_x else (x[p] - x0) * span + y[p] - y0
        _sort_by(keys, order[s:e], e - s)
        is_part[s] = True
    is_part[S] = True
    parts = np.nonzero(is_part)[0].astype(np.int64)
    return order, parts


@numba.njit(cache=True)
def _gather_below(rows, start, stop, hi, J, mark, tmp, k):
    """Append to ``tmp[k:]`` the rows ``rows[start:stop]`` at or beyond ``hi`` not yet marked for part ``J`` (and
    mark them): the new length of ``tmp``."""
    for t in range(start, stop):
        r = rows[t]
        if r >= hi and mark[r] != J:
            mark[r] = J
            tmp[k] = r
            k += 1
    return k


@numba.njit(cache=True)
def _below(adjptr, adj, c0):
    """The rows of each block below its own columns, in the factor (new numbering): ``(bptr, buf)``, block J's
    increasing in ``buf[bptr[J]:bptr[J + 1]]``.  ``adjptr, adj``: each point's neighbours in the matrix.  A block's
    rows are its columns' neighbours and its children's rows beyond its own columns, a block's parent the block
    of its first row below (the supernodal elimination tree)."""
    n = c0[-1]
    N = c0.shape[0] - 1
    snode = np.empty(n, np.int64)
    for J in range(N):
        for c in range(c0[J], c0[J + 1]):
            snode[c] = J
    head = np.full(N, -1, np.int64)
    nxt = np.full(N, -1, np.int64)
    mark = np.full(n, -1, np.int64)
    tmp = np.empty(n, np.int64)
    keys = np.empty(n, np.int64)
    bptr = np.zeros(N + 1, np.int64)
    buf = np.empty(max(16, 4 * n), np.int64)
    for J in range(N):
        lo = c0[J]
        hi = c0[J + 1]
        k = 0
        for c in range(lo, hi):
            k = _gather_below(adj, adjptr[c], adjptr[c + 1], hi, J, mark, tmp, k)
        ch = head[J]
        while ch >= 0:
            k = _gather_below(buf, bptr[ch], bptr[ch + 1], hi, J, mark, tmp, k)
            ch = nxt[ch]
        for i in range(k):
            keys[i] = tmp[i]
        _sort_by(keys, tmp, k)
        if bptr[J] + k > buf.shape[0]:
            grown = np.empty(2 * (bptr[J] + k), np.int64)
            grown[:bptr[J]] = buf[:bptr[J]]
            buf = grown
        for i in range(k):
            buf[bptr[J] + i] = tmp[i]
        bptr[J + 1] = bptr[J] + k
        if k > 0:
            P = snode[tmp[0]]
            nxt[J] = head[P]
            head[P] = J
    return bptr, buf[:bptr[N]], snode


@numba.njit(cache=True)
def analyse(adjptr, adj, c0):
    """The supernodes' rows, storage and updates (see the module's docstring) for the matrix whose pattern is the
    neighbours ``adjptr, adj`` (new numbering) and the blocks of columns starting at ``c0`` (the point count at its
    end): ``(rptr, rows, width, base, size, sptr, seg, relptr, rel)``.

    Block J's rows ``rows[rptr[J]:rptr[J + 1]]`` are its own columns, -1 for each padding
    column (to ``width[J]``, a multiple of ``LANES``), the rows below it increasing, -1 for
    each padding row (to a multiple of ``LANES``); it is stored row-major from ``base[J]`` in
    ``Lx`` (``size`` entries in all).  Its rows below it fall in runs into later blocks'
    columns: ``seg[sptr[J]:sptr[J + 1]]`` (first row in the block, past-the-last, target
    block), and ``rel[relptr[t]:]`` is, for each row of the block from run t's start on,
    where that row of the target block starts in ``Lx`` (-1: a padding row).
    """
    N = c0.shape[0] - 1
    bptr, below, snode = _below(adjptr, adj, c0)
    width = np.empty(N, np.int64)
    rptr = np.zeros(N + 1, np.int64)
    base = np.zeros(N + 1, np.int64)
    for J in range(N):
        width[J] = (c0[J + 1] - c0[J] + LANES - 1) // LANES * LANES
        nr = (width[J] + bptr[J + 1] - bptr[J] + LANES - 1) // LANES * LANES
        rptr[J + 1] = rptr[J] + nr
        base[J + 1] = base[J] + nr * width[J]
    rows = np.full(rptr[N], -1, np.int64)
    nseg = 0
    nrel = 0
    for J in range(N):
        R = rptr[J]
        for c in range(c0[J], c0[J + 1]):
            rows[R + c - c0[J]] = c
        for t in range(bptr[J], bptr[J + 1]):
            rows[R + width[J] + t - bptr[J]] = below[t]
        last = -1
        for t in range(bptr[J], bptr[J + 1]):
            if snode[below[t]] != last:
                last = snode[below[t]]
                nseg += 1
                nrel += rptr[J + 1] - R - width[J] - (t - bptr[J])
    sptr = np.zeros(N + 1, np.int64)
    seg = np.empty((nseg, 3), np.int64)
    relptr = np.zeros(nseg + 1, np.int64)
    rel = np.empty(nrel, np.int64)
    where = np.empty(c0[N], np.int64)
    t = 0
    for J in range(N):
        R = rptr[J]
        nr = rptr[J + 1] - R
        a = width[J]
        while a < nr and rows[R + a] >= 0:
            K = snode[rows[R + a]]
            b = a
            while b < nr and rows[R + b] >= 0 and rows[R + b] < c0[K + 1]:
                b += 1
            seg[t, 0] = a
            seg[t, 1] = b
            seg[t, 2] = K
            for i in range(rptr[K + 1] - rptr[K]):
                if rows[rptr[K] + i] >= 0:
                    where[rows[rptr[K] + i]] = base[K] + i * width[K]
            o = relptr[t]
            for i in range(a, nr):
                rel[o + i - a] = where[rows[R + i]] if rows[R + i] >= 0 else -1
            relptr[t + 1] = o + nr - a
            t += 1
            a = b
        sptr[J + 1] = t
    return rptr, rows, width, base[:N], base[N], sptr, seg, relptr, rel


@numba.njit(cache=True)
def place(c0, rptr, rows, width, base, r, c):
    """Where entry (r, c) of the matrix, r >= c (new numbering), lies in ``Lx``; -1 where the factor has none."""
    lo = 0
    hi = c0.shape[0] - 1
    while hi - lo > 1:  # the block of column c: c0[lo] <= c < c0[lo + 1]
        mid = (lo + hi) // 2
        if c0[mid] <= c:
            lo = mid
        else:
            hi = mid
    J = lo
    col = c - c0[J]
    if r < c0[J + 1]:
        return base[J] + (r - c0[J]) * width[J] + col
    a = rptr[J] + width[J]
    b = rptr[J + 1]
    while b > a and rows[b - 1] < 0:
        b -= 1
    while b - a > 1:
        mid = (a + b) // 2
        if rows[mid] <= r:
            a = mid
        else:
            b = mid
    if a < rptr[J + 1] and rows[a] == r:
        return base[J] + (a - rptr[J]) * width[J] + col
    return -1


@numba.njit(cache=True)
def neighbours(pos, js, ja, jb, n):
    """The matrix's pattern as each point's neighbours (CSR ``adjptr, adj``, new numbering ``pos``): a constraint's
    segment and its two neighbours (-1: none) are coupled in pairs (s, a), (s, b), (a, b).  Also ``slot`` (m, 3):
    for each pair, where in ``adj`` the later point is listed among the earlier one's neighbours (-1: no pair)."""
    m = js.shape[0]
    count = np.zeros(n + 1, np.int64)
    for j in range(m):
        a = ja[j]
        b = jb[j]
        count[pos[js[j]] + 1] += (a >= 0) + (b >= 0)
        if a >= 0:
            count[pos[a] + 1] += 1 + (b >= 0)
        if b >= 0:
            count[pos[b] + 1] += 1 + (a >= 0)
    for i in range(n):
        count[i + 1] += count[i]
    adj = np.empty(count[n], np.int64)
    slot = np.full((m, 3), -1, np.int64)
    fill = count[:n].copy()
    for j in range(m):
        p = pos[js[j]]
        pa = pos[ja[j]] if ja[j] >= 0 else -1
        pb = pos[jb[j]] if jb[j] >= 0 else -1
        for k in range(3):
            u = p if k < 2 else pa
            v = pa if k == 0 else pb
            if u >= 0 and v >= 0:
                if u < v:
                    slot[j, k] = fill[u]
                adj[fill[u]] = v
                fill[u] += 1
                if v < u:
                    slot[j, k] = fill[v]
                adj[fill[v]] = u
                fill[v] += 1
    return count, adj, slot


@numba.njit(cache=True)
def places_of(adjptr, adj, c0, rptr, rows, width, base):
    """Where in ``Lx`` each entry of the matrix's pattern lies: ``at[t]`` for the neighbour ``adj[t]`` of point c
    (``adjptr[c] <= t < adjptr[c + 1]``) later than c (else -1), and each point's diagonal (``diag``)."""
    n = c0[-1]
    at = np.full(adj.shape[0], -1, np.int64)
    diag = np.empty(n, np.int64)
    where = np.empty(n, np.int64)
    for J in range(c0.shape[0] - 1):
        R = rptr[J]
        for i in range(rptr[J + 1] - R):
            if rows[R + i] >= 0:
                where[rows[R + i]] = i
        w = width[J]
        for c in range(c0[J], c0[J + 1]):
            col = base[J] + c - c0[J]
            diag[c] = col + (c - c0[J]) * w
            for t in range(adjptr[c], adjptr[c + 1]):
                if adj[t] > c:
                    at[t] = col + where[adj[t]] * w
    return at, diag
