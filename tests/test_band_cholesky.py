"""The band Cholesky of the reduced form's interior-point method against LAPACK's (scipy.linalg.cholesky_banded).

Matrices of the shape the method factors: the weighted 9-point Laplacian of a lattice of
segments plus a positive diagonal, numbered row by row, so that the band is about one
lattice row wide.  The factor is unique, so the two must agree to round-off: the bound
is 1e-12 relative to the largest entry (a Cholesky's backward error is a few n eps).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from granlab.solvers.reduced.band_cholesky import TILE, band_cholesky, band_solve, pack, unpack


def lattice_matrix(nx: int, ny: int, seed: int) -> np.ndarray:
    """A random weighted 9-point Laplacian on an nx x ny lattice plus a diagonal in [1e-6, 1]: SPD."""
    rng = np.random.default_rng(seed)
    n = nx * ny
    A = np.diag(10.0 ** rng.uniform(-6, 0, n))
    for i in range(nx):
        for j in range(ny):
            for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
                a, b = i + di, j + dj
                if 0 <= a < nx and 0 <= b < ny:
                    p, q, w = i * ny + j, a * ny + b, rng.uniform(0.0, 5.0)
                    A[p, p] += w
                    A[q, q] += w
                    A[p, q] -= w
                    A[q, p] -= w
    return A


def lapack_factor(A: np.ndarray) -> np.ndarray:
    """The lower Cholesky factor by LAPACK's band routine (dpbtrf), dense."""
    n = A.shape[0]
    width = max(abs(p - q) for p, q in zip(*np.nonzero(A)))
    banded = np.zeros((width + 1, n))
    for d in range(width + 1):
        banded[d, :n - d] = np.diagonal(A, -d)
    factor = scipy.linalg.cholesky_banded(banded, lower=True)
    L = np.zeros_like(A)
    for d in range(width + 1):
        L += np.diag(factor[d, :n - d], -d)
    return L


@pytest.mark.parametrize("nx, ny, seed", [(3, 3, 0), (5, 7, 1), (12, 9, 2), (20, 31, 3), (1, 17, 4)])
def test_the_factor_is_lapacks(nx, ny, seed):
    A = lattice_matrix(nx, ny, seed)
    L, P, first = pack(A)
    inv = np.empty(L.shape[0])
    assert band_cholesky(L, P, first, inv)
    ours = unpack(L, P, A.shape[0])
    theirs = lapack_factor(A)
    assert np.max(np.abs(ours - theirs)) <= 1e-12 * np.max(np.abs(theirs))
    assert np.allclose(inv[:A.shape[0]], 1.0 / np.diag(theirs), rtol=1e-12)


@pytest.mark.parametrize("nx, ny, seed", [(5, 7, 5), (20, 31, 6)])
def test_the_solve_matches_scipy(nx, ny, seed):
    A = lattice_matrix(nx, ny, seed)
    L, P, first = pack(A)
    inv = np.empty(L.shape[0])
    assert band_cholesky(L, P, first, inv)
    b = np.random.default_rng(seed).normal(size=A.shape[0])
    x = np.zeros(L.shape[0])
    x[:A.shape[0]] = b
    band_solve(L, P, first, inv, x)
    assert np.allclose(x[:A.shape[0]], scipy.linalg.solve(A, b, assume_a="pos"), rtol=1e-10, atol=1e-12)


def test_an_indefinite_matrix_is_refused():
    A = lattice_matrix(4, 4, 7)
    A[5, 5] = -1.0
    L, P, first = pack(A)
    assert not band_cholesky(L, P, first, np.empty(L.shape[0]))


def test_the_storage_keeps_the_envelope():
    """pack stores each row tile from its first non-zero column tile on; unpack reads the lower part back."""
    A = lattice_matrix(6, 10, 8)
    L, P, first = pack(A)
    assert L.shape == ((A.shape[0] + TILE - 1) // TILE * TILE, (P + 1) * TILE)
    assert np.array_equal(unpack(L, P, A.shape[0]), np.tril(A))
    assert all(first[i] <= i for i in range(len(first)))
