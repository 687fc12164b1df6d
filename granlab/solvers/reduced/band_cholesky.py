"""A Cholesky factorisation of a symmetric positive definite band matrix, in tiles of ``TILE`` x ``TILE``.

The interior-point method of the reduced form (``interior_point.py``) factors one S x S
matrix an iteration: a weighted 9-point Laplacian on the lattice of column segments,
numbered so that its band is narrow.  LAPACK's band Cholesky (``scipy.linalg.cholesky_banded``,
``dpbtrf``) works on the same band but is called from Python once a factor, with its own
threads; this factorisation runs inside the numba-compiled iteration, single-threaded, on
the matrix's *envelope*: row tile ``I`` is stored from column tile ``first[I]`` on (what
is left of it is zero in the matrix and stays zero in the factor), and the updates are
dot products over tiles that LLVM vectorises.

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
from numba.core import event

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


@numba.njit(cache=True, fastmath=True)
def _dots(L, i, oi, j, oj, g0, n):
    """Sums over g in [g0, g0 + 8 n) of ``L[i + r, g - oi] L[j + c, g - oj]`` for r < 2, c < 4 (8 at once).

    Eight products a load of the rows' entries; the trip count a multiple of 8 and the
    reordering of the sums allowed (fastmath) let LLVM vectorise the loop (numba does not
    vectorise straight-line code: NUMBA_SLP_VECTORIZE is off by default).  Blocks of 2 x 4
    rather than 4 x 4: the 4 x 4 loop's 16 accumulators and 8 rows do not fit AVX2's 16
    vector registers and spill, which costs more than the extra loads of 2 x 4 once the
    tiles are divided column by column (``band_cholesky``).
    """
    a00 = a01 = a02 = a03 = a10 = a11 = a12 = a13 = 0.0
    x0 = L[i, g0 - oi:]
    x1 = L[i + 1, g0 - oi:]
    y0 = L[j, g0 - oj:]
    y1 = L[j + 1, g0 - oj:]
    y2 = L[j + 2, g0 - oj:]
    y3 = L[j + 3, g0 - oj:]
    for g in range(TILE * n):
        a00 += x0[g] * y0[g]
        a01 += x0[g] * y1[g]
        a02 += x0[g] * y2[g]
        a03 += x0[g] * y3[g]
        a10 += x1[g] * y0[g]
        a11 += x1[g] * y1[g]
        a12 += x1[g] * y2[g]
        a13 += x1[g] * y3[g]
    return (a00, a01, a02, a03), (a10, a11, a12, a13)


@numba.njit(cache=True)
def band_cholesky(L, P, first, inv):
    """Cholesky factor, in place, of the symmetric positive definite matrix stored by rows of its band.

    Row i of ``L`` holds the matrix's row i from column ``(i // TILE - P) * TILE`` on (its
    lower part); row tile I starts at column tile ``first[I]`` (the envelope, which the
    factor keeps).  Left-looking by tiles of TILE x TILE: each tile's update from the tiles
    to its left is 2 x 4 blocks of dot products (``_dots``), then the diagonal tile is
    factored and the tiles below it divided by it.  ``inv`` receives the diagonal's inverses.  Tiles
    with vectorised dot products rather than scalar updates, and inside the compiled
    iteration rather than LAPACK's ``dpbtrf`` called from Python: faster than both at the
    reduced form's sizes (thousands of unknowns, a band of tens), and single-threaded
    (threads do not pay on a factor this small: LAPACK's own made it slower).  The
    diagonal tiles are factored in a local copy, column by column, so that each column's
    sums run along the tile's eight rows at once (row by row each sum waits on the last);
    the tiles below a diagonal tile are divided by it all together, in a copy holding their
    rows side by side, so that each step of the division is one loop along all of them
    that the compiler vectorises; the factor is bitwise the same either way.  The timings
    behind these choices are in ``docs/numerics-details.md`` (section "Design history").
    Returns False if the matrix is not positive definite.
    """
    NB = L.shape[0] // TILE
    D = np.empty((TILE, TILE))
    X = np.empty((TILE, P * TILE))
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
                for r in range(0, TILE, 2):
                    i = I * TILE + r
                    for c in range(0, TILE, 4):
                        t = b + c - oi
                        blocks = _dots(L, i, oi, b + c, oj, k0 * TILE, J - k0)
                        for rr in range(2):
                            row = blocks[rr]
                            L[i + rr, t] -= row[0]
                            L[i + rr, t + 1] -= row[1]
                            L[i + rr, t + 2] -= row[2]
                            L[i + rr, t + 3] -= row[3]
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
        # the tiles below the diagonal one, all of them divided by it at once: their rows side by side in a copy
        # (its transpose, column c in X[c]), so that each step of the division runs along all their rows (a loop
        # the compiler vectorises; per entry the same operations in the same order as a tile at a time)
        n = 0
        for I in range(J + 1, last + 1):
            if first[I] <= J:
                oi = (I - P) * TILE
                for r in range(TILE):
                    for c in range(TILE):
                        X[c, n + r] = L[I * TILE + r, b + c - oi]
                n += TILE
        for c in range(TILE):
            xc = X[c]
            for k in range(c):
                xk = X[k]
                d = D[k, c]
                for q in range(n):
                    xc[q] -= xk[q] * d
            ic = inv[b + c]
            for q in range(n):
                xc[q] *= ic
        n = 0
        for I in range(J + 1, last + 1):
            if first[I] <= J:
                oi = (I - P) * TILE
                for r in range(TILE):
                    for c in range(TILE):
                        L[I * TILE + r, b + c - oi] = X[c, n + r]
                n += TILE
    return True


@numba.njit(cache=True, fastmath=True)
def band_solve(L, P, first, inv, x):
    """Solve ``L L^T x = b`` in place (``x`` holds b) with the factor of ``band_cholesky``, a row tile at a time.

    Forward: the eight rows' sums over the tiles to their left in one pass (independent
    sums, so they pipeline, where one row's sum after the other waits on each; the sums are
    reassociated, which changes the result by round-off), then the diagonal tile;
    backward: the diagonal tile transposed, then its eight rows' contributions to the
    entries on their left in one pass.
    """
    NB = L.shape[0] // TILE
    for I in range(NB):
        o = (I - P) * TILE
        g0 = first[I] * TILE
        g1 = I * TILE
        # the eight rows' sums over the tiles to the left in one pass (independent of each other), then the tile
        r0 = L[g1, g0 - o:]
        r1 = L[g1 + 1, g0 - o:]
        r2 = L[g1 + 2, g0 - o:]
        r3 = L[g1 + 3, g0 - o:]
        r4 = L[g1 + 4, g0 - o:]
        r5 = L[g1 + 5, g0 - o:]
        r6 = L[g1 + 6, g0 - o:]
        r7 = L[g1 + 7, g0 - o:]
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
        for g in range(g1 - g0):
            v = x[g0 + g]
            a0 += r0[g] * v
            a1 += r1[g] * v
            a2 += r2[g] * v
            a3 += r3[g] * v
            a4 += r4[g] * v
            a5 += r5[g] * v
            a6 += r6[g] * v
            a7 += r7[g] * v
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
        v0 = x[g1]
        v1 = x[g1 + 1]
        v2 = x[g1 + 2]
        v3 = x[g1 + 3]
        v4 = x[g1 + 4]
        v5 = x[g1 + 5]
        v6 = x[g1 + 6]
        v7 = x[g1 + 7]
        r0 = L[g1, g0 - o:]
        r1 = L[g1 + 1, g0 - o:]
        r2 = L[g1 + 2, g0 - o:]
        r3 = L[g1 + 3, g0 - o:]
        r4 = L[g1 + 4, g0 - o:]
        r5 = L[g1 + 5, g0 - o:]
        r6 = L[g1 + 6, g0 - o:]
        r7 = L[g1 + 7, g0 - o:]
        for g in range(g1 - g0):
            x[g0 + g] -= (r0[g] * v0 + r1[g] * v1 + r2[g] * v2 + r3[g] * v3 + r4[g] * v4 + r5[g] * v5
                          + r6[g] * v6 + r7[g] * v7)
