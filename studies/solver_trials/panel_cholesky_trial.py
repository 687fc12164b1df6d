"""Trial (not adopted): a right-looking band Cholesky by panels of 8 columns, the factor stored by columns.

Usage:  python studies/solver_trials/panel_cholesky_trial.py [NX NY]

The factor stored by columns, aligned by panels (``L[j, i]`` is entry ``(b + i, j)``, ``b``
the first row of column j's panel), so that every inner loop runs down contiguous memory:
each panel column's update from the panel's columns before it and its scaling, then the
rank-8 update of every column right of the panel from a copy of the panel.  Timed against
granlab's tiled left-looking factor (``granlab.solvers.reduced.band_cholesky``) and
LAPACK's ``dpbtrf`` on the weighted 9-point Laplacian of an NX x NY lattice (the test's
matrix, ``tests/test_band_cholesky.py``), the factors compared.  What it measured is in
``reports/solver_trials/README.md`` ("Issue 23, part C").
"""
import math
import sys
import time
from pathlib import Path

import numba
import numpy as np
from scipy.linalg import lapack

TILE = 8
CONTRACT = {"contract"}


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
    W = (P + 1) * TILE
    L = np.zeros((NB * TILE, W))
    for j in range(NB * TILE):
        b = (j // TILE) * TILE
        d = min(W, NB * TILE - b)
        L[j, j - b:d] = full[j:b + d, j]
    return L, P, first


def unpack(L: np.ndarray, P: int, n: int) -> np.ndarray:
    """The dense lower-triangular ``n`` x ``n`` matrix held in band storage ``L`` (the factor after :func:`band_cholesky`)."""
    N = L.shape[0]
    out = np.zeros((N, N))
    for j in range(N):
        b = (j // TILE) * TILE
        d = min(L.shape[1], N - b)
        out[j:b + d, j] = L[j, j - b:d]
    return out[:n, :n]


#: the floating-point licences of the factorisation: contraction to FMA only (no reassociation, so the factor does
#: not depend on how LLVM splits its loops; no assumption of no NaN, so that the definiteness test stays)
CONTRACT = {"contract"}


@numba.njit(cache=False)
def _panel_end(P, first, J):
    """One past the last row the panel of column tile ``J`` reaches: the end of the last row tile below it (within
    the band) whose envelope starts at or left of ``J``."""
    last = J
    for I in range(J + 1, min(J + P, first.shape[0] - 1) + 1):
        if first[I] <= J:
            last = I
    return (last + 1) * TILE


@numba.njit(cache=False, fastmath=CONTRACT)
def band_cholesky(L, P, first, inv):
    """Cholesky factor, in place, of the symmetric positive definite matrix stored by columns of its band.

    ``L[j, i]`` holds the matrix's entry ``(b + i, j)``, ``b`` the first row of column j's
    panel (see the module); row tile I starts at column tile ``first[I]`` (the envelope,
    which the factor keeps).  Right-looking by panels of TILE columns: each of the panel's
    columns takes the update from the panel's columns before it and is scaled by its
    diagonal, one loop down the column each; then every column right of the panel, as far
    down as the panel reaches (``_panel_end``), takes the panel's rank-TILE update
    ``L[i, g] -= sum_c L[i, c] L[g, c]`` in one loop down the column.  The finished
    panel is read from a copy (``F``): LLVM vectorises a loop that writes one array and
    reads another, not one that reads and writes rows of the same.  Rows of tiles whose
    envelope starts right of the panel are zero in it and stay zero (their products are
    zeros).  Single-threaded, inside the compiled iteration.  ``inv`` receives the
    diagonal's inverses.  Returns False if the matrix is not positive definite.
    """
    NB = L.shape[0] // TILE
    W = L.shape[1]
    F = np.zeros((TILE, W))
    for J in range(NB):
        b = J * TILE
        n = _panel_end(P, first, J) - b
        for c in range(TILE):
            col = L[b + c]
            for k in range(c):
                d = F[k, c]
                for i in range(c, n):
                    col[i] -= F[k, i] * d
            s = col[c]
            if not s > 0.0:
                return False
            d = math.sqrt(s)
            col[c] = d
            e = 1.0 / d
            inv[b + c] = e
            for i in range(c + 1, n):
                col[i] *= e
            for i in range(n):
                F[c, i] = col[i]
        for t in range(TILE, n):
            # column b + t from the first row of its panel, o rows below this one's: the entries above its diagonal
            # there are unused (never read), so the update runs over whole tiles of rows, a trip count that is a
            # multiple of TILE, which LLVM's vectorised loop takes without a scalar remainder
            o = (t // TILE) * TILE
            col = L[b + t]
            l0 = F[0, t]
            l1 = F[1, t]
            l2 = F[2, t]
            l3 = F[3, t]
            l4 = F[4, t]
            l5 = F[5, t]
            l6 = F[6, t]
            l7 = F[7, t]
            for q in range(n - o):
                i = q + o
                col[q] -= (l0 * F[0, i] + l1 * F[1, i] + l2 * F[2, i] + l3 * F[3, i] + l4 * F[4, i]
                           + l5 * F[5, i] + l6 * F[6, i] + l7 * F[7, i])
    return True


@numba.njit(cache=False, fastmath=True)
def band_solve(L, P, first, inv, x):
    """Solve ``L L^T x = b`` in place (``x`` holds b) with the factor of ``band_cholesky``, a panel at a time.

    Forward: the panel's diagonal tile, then its eight columns' contributions to the rows
    below in one pass down them; backward: the eight columns' sums over the rows below in
    one pass (independent sums, so they pipeline; reassociated, which changes the result
    by round-off), then the diagonal tile transposed.
    """
    NB = L.shape[0] // TILE
    for J in range(NB):
        b = J * TILE
        n = _panel_end(P, first, J) - b
        for c in range(TILE):
            v = x[b + c] * inv[b + c]
            x[b + c] = v
            for r in range(c + 1, TILE):
                x[b + r] -= L[b + c, r] * v
        v0 = x[b]
        v1 = x[b + 1]
        v2 = x[b + 2]
        v3 = x[b + 3]
        v4 = x[b + 4]
        v5 = x[b + 5]
        v6 = x[b + 6]
        v7 = x[b + 7]
        xb = x[b:]
        for i in range(TILE, n):
            xb[i] -= (L[b, i] * v0 + L[b + 1, i] * v1 + L[b + 2, i] * v2 + L[b + 3, i] * v3 + L[b + 4, i] * v4
                         + L[b + 5, i] * v5 + L[b + 6, i] * v6 + L[b + 7, i] * v7)
    for J in range(NB - 1, -1, -1):
        b = J * TILE
        n = _panel_end(P, first, J) - b
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
        xb = x[b:]
        for i in range(TILE, n):
            v = xb[i]
            a0 += L[b, i] * v
            a1 += L[b + 1, i] * v
            a2 += L[b + 2, i] * v
            a3 += L[b + 3, i] * v
            a4 += L[b + 4, i] * v
            a5 += L[b + 5, i] * v
            a6 += L[b + 6, i] * v
            a7 += L[b + 7, i] * v
        x[b] -= a0
        x[b + 1] -= a1
        x[b + 2] -= a2
        x[b + 3] -= a3
        x[b + 4] -= a4
        x[b + 5] -= a5
        x[b + 6] -= a6
        x[b + 7] -= a7
        for c in range(TILE - 1, -1, -1):
            s = x[b + c]
            for r in range(c + 1, TILE):
                s -= L[b + c, r] * x[b + r]
            x[b + c] = s * inv[b + c]


def best_of(f, reps=40):
    f()
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return 1e3 * best


def main(nx=60, ny=53):
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
    from test_band_cholesky import lattice_matrix

    from granlab.solvers.reduced import band_cholesky as B

    A = lattice_matrix(nx, ny, 0)
    n = A.shape[0]
    Lp0, P, first = pack(A)
    Lt0, _, _ = B.pack(A)
    Lp, Lt, inv = Lp0.copy(), Lt0.copy(), np.empty(Lp0.shape[0])
    copy = best_of(lambda: Lp.__setitem__(slice(None), Lp0))
    t_panel = best_of(lambda: (Lp.__setitem__(slice(None), Lp0), band_cholesky(Lp, P, first, inv))) - copy
    t_tiles = best_of(lambda: (Lt.__setitem__(slice(None), Lt0), B.band_cholesky(Lt, P, first, inv))) - copy
    kd = max(abs(p - q) for p, q in zip(*np.nonzero(A)))
    ab = np.zeros((kd + 1, n))
    for d in range(kd + 1):
        ab[d, :n - d] = np.diagonal(A, -d)
    ab = np.asfortranarray(ab)
    t_lapack = best_of(lambda: lapack.dpbtrf(ab, lower=1))
    factor = lapack.dpbtrf(ab, lower=1)[0]
    ref = sum(np.diag(factor[d, :n - d], -d) for d in range(kd + 1))
    x = np.random.default_rng(1).normal(size=Lp.shape[0])
    t_solve_panel = best_of(lambda: band_solve(Lp, P, first, inv, x.copy()))
    t_solve_tiles = best_of(lambda: B.band_solve(Lt, P, first, inv, x.copy()))
    print(f"{n} unknowns, a band of {P + 1} tiles (LAPACK's {kd})")
    print(f"factor: panels {t_panel:.3f} ms, tiles {t_tiles:.3f} ms, dpbtrf {t_lapack:.3f} ms; solve: panels "
          f"{t_solve_panel:.3f} ms, tiles {t_solve_tiles:.3f} ms")
    print(f"largest difference to dpbtrf's factor: panels {np.abs(unpack(Lp, P, n) - ref).max():.1e}, tiles "
          f"{np.abs(B.unpack(Lt, P, n) - ref).max():.1e}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
