"""The supernodal Cholesky factorisation in a nested-dissection order (``nested_dissection``) against numpy and scipy.

Matrices of the shape the interior-point method factors: a random weighted 9-point
Laplacian on a lattice of points (a rectangle, a diamond, one with a hole, two pockets) plus
a positive diagonal, numbered by ``dissection``.  The factor is unique, so it must agree
with ``numpy.linalg.cholesky`` to round-off (1e-12 relative to its largest entry), and a
solve with ``scipy.linalg.cho_solve``.  Then the interior-point method's own use: a solve
with the dissection's plan against one with the band's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

from granlab.solvers.reduced import nested_dissection as ND

STENCIL = ((1, 0), (0, 1), (1, 1), (1, -1))


def lattice(shape: str):
    """Points (x, y) of a lattice and their pockets: ``(x, y, comp, ncomp)``."""
    if shape == "rectangle":
        x, y = np.meshgrid(np.arange(23), np.arange(17), indexing="ij")
        keep = np.ones(x.shape, bool)
    elif shape == "diamond":
        x, y = np.meshgrid(np.arange(41), np.arange(41), indexing="ij")
        keep = np.abs(x - 20) + np.abs(y - 20) <= 20
    elif shape == "hole":
        x, y = np.meshgrid(np.arange(30), np.arange(26), indexing="ij")
        keep = (x - 14) ** 2 + (y - 12) ** 2 > 36
    elif shape == "strip":
        x, y = np.meshgrid(np.arange(1), np.arange(70), indexing="ij")
        keep = np.ones(x.shape, bool)
    else:  # two pockets apart
        x, y = np.meshgrid(np.arange(31), np.arange(12), indexing="ij")
        keep = (x < 13) | (x > 16)
    x, y = x[keep].astype(np.int64), y[keep].astype(np.int64)
    comp = (x > 14).astype(np.int64) if shape == "pockets" else np.zeros(x.size, np.int64)
    return x, y, comp, int(comp.max()) + 1


def lattice_matrix(x, y, seed):
    """A random weighted 9-point Laplacian on the points plus a diagonal in [1e-6, 1]: SPD, dense."""
    rng = np.random.default_rng(seed)
    n = x.size
    at = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(x, y))}
    A = np.diag(10.0 ** rng.uniform(-6, 0, n))
    for p in range(n):
        for dx, dy in STENCIL:
            q = at.get((int(x[p]) + dx, int(y[p]) + dy))
            if q is not None:
                w = rng.uniform(0.0, 5.0)
                A[p, p] += w
                A[q, q] += w
                A[p, q] -= w
                A[q, p] -= w
    return A


def factored(A, x, y, comp, ncomp, leaf):
    """A (dense) in the dissection's order, packed and analysed: ``(An, Lx, c0, analysis)``."""
    order, c0 = ND.dissection(x, y, comp, ncomp, leaf)
    An = A[np.ix_(order, order)]
    pattern = sp.csr_matrix(An - np.diag(np.diag(An)))
    analysis = ND.analyse(pattern.indptr.astype(np.int64), pattern.indices.astype(np.int64), c0)
    rptr, rows, width, base, size = analysis[:5]
    lower = sp.csc_matrix(np.tril(An))
    Lx = ND.pack(lower.indptr, lower.indices, lower.data, c0, rptr, rows, width, base, size)
    return An, Lx, c0, analysis


@pytest.mark.parametrize("shape", ["rectangle", "diamond", "hole", "strip", "pockets"])
@pytest.mark.parametrize("leaf", [4, 16])
def test_the_dissection_numbers_every_point_once_in_parts_no_larger_than_asked(shape, leaf):
    x, y, comp, ncomp = lattice(shape)
    order, c0 = ND.dissection(x, y, comp, ncomp, leaf)
    assert np.array_equal(np.sort(order), np.arange(x.size))
    assert c0[0] == 0 and c0[-1] == x.size and np.all(np.diff(c0) > 0)
    for J in range(c0.size - 1):
        part = order[c0[J]:c0[J + 1]]
        on_a_line = np.ptp(x[part]) == 0 or np.ptp(y[part]) == 0
        assert part.size <= leaf or on_a_line  # a leaf, or a separating line
        assert np.ptp(comp[part]) == 0  # each pocket on its own


@pytest.mark.parametrize("shape", ["rectangle", "diamond", "hole", "pockets"])
def test_every_entry_of_the_factor_has_a_place(shape):
    # the analysis' rows are each block's rows in the factor: every non-zero of the exact factor must have a place
    # (else the factorisation would drop fill)
    x, y, comp, ncomp = lattice(shape)
    A = lattice_matrix(x, y, 0)
    An, Lx, c0, analysis = factored(A, x, y, comp, ncomp, 16)
    rptr, rows, width, base = analysis[:4]
    ref = np.linalg.cholesky(An)
    for r, c in zip(*np.nonzero(ref)):
        assert ND.place(c0, rptr, rows, width, base, r, c) >= 0


@pytest.mark.parametrize("shape, seed", [("rectangle", 1), ("diamond", 2), ("hole", 3), ("strip", 4),
                                         ("pockets", 5)])
@pytest.mark.parametrize("leaf", [4, 16, 64])
def test_the_factor_is_numpys(shape, seed, leaf):
    x, y, comp, ncomp = lattice(shape)
    A = lattice_matrix(x, y, seed)
    An, Lx, c0, analysis = factored(A, x, y, comp, ncomp, leaf)
    rptr, rows, width, base, size, sptr, seg, relptr, rel = analysis
    assert ND.supernodal_cholesky(Lx, c0, rptr, rows, width, base, sptr, seg, relptr, rel)
    ours = ND.unpack(Lx, c0, rptr, rows, width, base, x.size)
    theirs = np.linalg.cholesky(An)
    assert np.max(np.abs(ours - theirs)) <= 1e-12 * np.max(np.abs(theirs))


@pytest.mark.parametrize("shape, seed", [("diamond", 6), ("hole", 7), ("pockets", 8)])
def test_the_solve_matches_scipy(shape, seed):
    x, y, comp, ncomp = lattice(shape)
    A = lattice_matrix(x, y, seed)
    An, Lx, c0, analysis = factored(A, x, y, comp, ncomp, 16)
    rptr, rows, width, base, size, sptr, seg, relptr, rel = analysis
    assert ND.supernodal_cholesky(Lx, c0, rptr, rows, width, base, sptr, seg, relptr, rel)
    b = np.random.default_rng(seed).normal(size=x.size)
    v = b.copy()
    ND.supernodal_solve(Lx, c0, rptr, rows, width, base, v, np.empty(int(np.max(np.diff(rptr)))))
    expected = scipy.linalg.cho_solve((np.linalg.cholesky(An), True), b)
    assert np.max(np.abs(v - expected)) <= 1e-12 * np.max(np.abs(expected))


def test_an_indefinite_matrix_is_refused():
    x, y, comp, ncomp = lattice("rectangle")
    A = lattice_matrix(x, y, 9)
    A[100, 100] = -1.0
    An, Lx, c0, analysis = factored(A, x, y, comp, ncomp, 16)
    rptr, rows, width, base, size, sptr, seg, relptr, rel = analysis
    assert not ND.supernodal_cholesky(Lx, c0, rptr, rows, width, base, sptr, seg, relptr, rel)


def test_place_finds_every_entry_of_the_factor():
    x, y, comp, ncomp = lattice("hole")
    A = lattice_matrix(x, y, 10)
    An, Lx, c0, analysis = factored(A, x, y, comp, ncomp, 16)
    rptr, rows, width, base = analysis[:4]
    for r, c in zip(*np.nonzero(np.tril(An))):
        assert Lx[ND.place(c0, rptr, rows, width, base, r, c)] == An[r, c]
    assert ND.place(c0, rptr, rows, width, base, x.size - 1, 0) == -1  # the last line and the first leaf are apart


def test_a_solve_with_the_dissections_plan_is_the_bands():
    # a captured final solve (the stall the stress study caught): the interior-point iterations with the dissection's
    # factorisation give the band's answer, to round-off (the two orders round otherwise)
    from granlab.solvers.reduced.interior_point import dissection_plan, interior_point, plan_size

    d = dict(np.load(Path(__file__).parent / "data" / "stalled_warm_solve.npz"))
    answers = []
    for order, dissection in ((np.full(plan_size(d["nbr"]), -1, np.int64), None), (dissection_plan(d["nbr"]), True)):
        h, flux, out = d["h"].copy(), d["flux"].copy(), np.zeros(5)
        interior_point(h, flux, d["ptr"], d["lo"], d["width"], d["vol"], d["fill"], d["nbr"], float(d["gamma"]),
                       float(d["tol_mass"]), float(d["tol_slope"]), 4 * int(d["max_iterations"]), out,
                       np.empty((0, 6)), order, np.empty(0), dissection)
        assert out[3]
        answers.append((h, out[0]))
    (band, band_its), (nested, nested_its) = answers
    assert abs(band_its - nested_its) <= 2
    assert np.max(np.abs(band - nested)) <= 1e-3 * max(1.0, np.max(np.abs(band)))


def test_auto_factors_by_dissection_from_its_size_on_and_moves_what_the_band_moves(monkeypatch):
    # factorisation = "auto" takes the dissection where the lattice has DISSECTION_SEGMENTS segments or more (here
    # lowered so that a small pyramid is above it): the plans it makes are the dissection's, and the fills of a few
    # flowing steps are the band's to well within the solves' tolerance (1e-3 cell volumes a segment): the two
    # factors of each Newton matrix differ by round-off only
    from granlab import verification as V
    from granlab.containers import Pyramid
    from granlab.geometry import Grid, open_fraction, settled_fill
    from granlab.solvers.reduced import interior_point as Hs
    from granlab.solvers.reduced import solver as N

    container = Pyramid(1.0, 1.0)
    grid = Grid.around(container, 16)
    v = open_fraction(container, grid)
    start = settled_fill(v, grid, 0.5)[0]
    kinds = []
    plan = Hs.dissection_plan

    def noted(nbr):
        kinds.append(nbr.shape[0])
        return plan(nbr)

    monkeypatch.setattr(Hs, "dissection_plan", noted)
    fills = {}
    for choice, threshold in (("band", N.DISSECTION_SEGMENTS), ("auto", 50), ("auto", 10 ** 9)):
        monkeypatch.setattr(N, "DISSECTION_SEGMENTS", threshold)
        kinds.clear()
        solver = N.NewtonSolver(grid, v, 0.7, container=container, factorisation=choice)
        fill = start
        for _, R in V.rotating((1, 1, 0), 60, 0.2):
            fill = solver.step(fill, R.T @ np.array([0.0, 0.0, 1.0])).fill
        fills[choice, threshold] = fill
        assert (len(kinds) > 0) == (choice == "auto" and threshold == 50)
        assert all(size >= threshold for size in kinds)
    band = next(f for (c, _), f in fills.items() if c == "band")
    assert np.array_equal(fills["auto", 10 ** 9], band)
    assert np.max(np.abs(fills["auto", 50] - band)) <= 1e-6
