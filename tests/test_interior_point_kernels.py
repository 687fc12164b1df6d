"""The interior-point method's vectorised cone kernels against plain references.

``_cone_limit`` (the step to a second-order cone's boundary, without branches) against
the bisection of the same question, and against the branching form it replaced, on
random cones and on the degenerate directions (d0 = 0, a = 0, a direction along the
boundary); ``_cone_terms`` (the Nesterov-Todd scaling, ``lam``, ``vr`` and the Newton
matrix's weights) against their definitions in numpy; the segments' sums over their cells
in the layout across segments (``_cell_rows``, ``_cell_sums``) against the loop over each
segment's cells.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granlab.solvers.reduced import interior_point as Hs


def inside(x):
    return x[0] > 0.0 and x[0] ** 2 - x[1] ** 2 - x[2] ** 2 > 0.0


def branching_step(x0, x1, x2, d0, d1, d2, bound):
    """The branching form (the largest t in [0, bound] keeping x + t d in the cone), as the kernel had it."""
    y0 = x0 + bound * d0
    if y0 > 0.0 and y0 * y0 - (x1 + bound * d1) ** 2 - (x2 + bound * d2) ** 2 > 0.0:
        return bound
    a = d0 * d0 - d1 * d1 - d2 * d2
    b = x0 * d0 - x1 * d1 - x2 * d2
    c = x0 * x0 - x1 * x1 - x2 * x2
    best = bound
    if d0 < 0.0:
        best = min(best, -x0 / d0)
    if a == 0.0:
        if b < 0.0:
            best = min(best, -c / (2.0 * b))
        return best
    disc = b * b - a * c
    if disc < 0.0:
        return best
    r = math.sqrt(disc)
    q = -(b + (r if b >= 0.0 else -r))
    t1 = q / a
    if t1 > 0.0:
        best = min(best, t1)
    if q != 0.0:
        t2 = c / q
        if t2 > 0.0:
            best = min(best, t2)
    return best


def bisected_limit(x, d):
    """The largest t in [0, 1] with x + t d in the cone, by bisection (x interior; the cone is convex)."""
    if inside(x + d):
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(x + mid * d) else (lo, mid)
    return lo


def random_cones(rng, count):
    x = rng.normal(size=(count, 3))
    x[:, 0] = np.hypot(x[:, 1], x[:, 2]) * rng.uniform(1.0001, 3.0, count)
    d = rng.normal(size=(count, 3)) * rng.choice([0.1, 1.0, 10.0], size=(count, 1))
    return x, d


def test_the_step_to_the_boundary_is_the_bisected_one():
    rng = np.random.default_rng(0)
    x, d = random_cones(rng, 2000)
    for xi, di in zip(x, d):
        t = Hs._cone_limit(*xi, *di)
        # the bisection's answer to 1e-9 of the step (the roots are found in closed form, to round-off of the cone's
        # scale, which is at most 10 here)
        assert t == pytest.approx(bisected_limit(xi, di), abs=1e-9)
        assert t == pytest.approx(branching_step(*xi, *di, 1.0), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("x, d", [
    ((2.0, 1.0, 0.0), (0.0, 1.0, 0.0)),     # d0 = 0: leaves through the side
    ((2.0, 1.0, 0.0), (1.0, 1.0, 0.0)),     # a = 0: along the boundary's direction, parallel
    ((2.0, 1.0, 0.0), (-1.0, 1.0, 0.0)),    # a = 0, b < 0: one root
    ((2.0, 0.0, 0.0), (-4.0, 0.0, 0.0)),    # straight to the apex and beyond
    ((2.0, 0.5, 0.5), (0.1, 0.0, 0.0)),     # stays inside: the whole step
    ((1.0, 0.0, 0.0), (-0.5, 0.0, 3.0)),
])
def test_the_degenerate_directions(x, d):
    x, d = np.array(x), np.array(d)
    t = Hs._cone_limit(*x, *d)
    assert t == pytest.approx(bisected_limit(x, d), abs=1e-9)
    assert t == pytest.approx(branching_step(*x, *d, 1.0), abs=1e-15)


def test_the_cone_terms_are_their_definitions():
    rng = np.random.default_rng(1)
    m, gamma = 257, 0.7  # not a multiple of the vector width: the loop's remainder too
    s, _ = random_cones(rng, m)
    z, _ = random_cones(rng, m)
    U = rng.normal(size=(2, m))
    K = np.zeros((8, m))
    K[Hs.S0:Hs.S0 + 3] = s.T
    K[Hs.Z0:Hs.Z0 + 3] = z.T
    K[Hs.MA] = rng.integers(0, 2, m)
    K[Hs.MB] = np.where(K[Hs.MA] > 0, rng.integers(0, 2, m), 1.0)
    D = np.full((Hs.D_ROWS, m), np.nan)
    mu = Hs._cone_terms(U, K, gamma, D)
    assert mu == pytest.approx(np.sum(s * z), rel=1e-12)
    # the sum in the cones' order, as a loop over them adds (not reassociated: the same in a compiled and a cached run)
    total = 0.0
    for j in range(m):
        assert D[Hs.OUT + 9, j] == s[j, 0] * z[j, 0] + s[j, 1] * z[j, 1] + s[j, 2] * z[j, 2]
        total += D[Hs.OUT + 9, j]
    assert mu == total
    J = np.diag([1.0, -1.0, -1.0])
    for j in range(m):
        w0, w1, w2, eta, k1, ie = D[Hs.SC:Hs.SC + 6, j]
        w = np.array([w0, w1, w2])
        assert w @ J @ w == pytest.approx(1.0, rel=1e-12)
        assert k1 == pytest.approx(1.0 / (1.0 + w0), rel=1e-12) and ie == pytest.approx(1.0 / eta, rel=1e-12)
        W = eta * np.block([[w0, w[1:][None, :]], [w[1:][:, None], np.eye(2) + np.outer(w[1:], w[1:]) / (1.0 + w0)]])
        # the Nesterov-Todd scaling: W z = W^-1 s = lam
        assert np.allclose(W @ z[j], np.linalg.solve(W, s[j]), rtol=1e-10, atol=1e-12)
        assert np.allclose(D[Hs.LAM:Hs.LAM + 3, j], W @ z[j], rtol=1e-10, atol=1e-12)
        rp = s[j] - np.array([gamma, U[0, j], U[1, j]])
        assert np.allclose(D[Hs.RP:Hs.RP + 3, j], rp, rtol=1e-12, atol=1e-14)
        assert np.allclose(D[Hs.VR:Hs.VR + 3, j], np.linalg.solve(W, rp), rtol=1e-10, atol=1e-12)
        # the Newton matrix's weights: [W^-2]_11 on the differences that exist
        Wi2 = np.linalg.inv(W @ W)[1:, 1:]
        ma, mb = K[Hs.MA, j], K[Hs.MB, j]
        assert np.allclose(D[Hs.OUT + 4:Hs.OUT + 7, j], [Wi2[0, 0] * ma, Wi2[1, 1] * mb, Wi2[0, 1] * ma * mb],
                           rtol=1e-9, atol=1e-12)
        assert np.allclose(D[Hs.OUT + 2:Hs.OUT + 4, j], [-z[j, 1] * ma, -z[j, 2] * mb])


def branching_clip(u, eps):
    """The rounded clip as the branching form had it."""
    if u <= -eps:
        return 0.0, 0.0
    if u >= 1.0 + eps:
        return 1.0, 0.0
    if u < eps:
        return (u + eps) * (u + eps) / (4.0 * eps), (u + eps) / (2.0 * eps)
    if u > 1.0 - eps:
        return 1.0 - (1.0 + eps - u) * (1.0 + eps - u) / (4.0 * eps), (1.0 + eps - u) / (2.0 * eps)
    return u, 1.0


@pytest.mark.parametrize("eps", [2e-3, 0.05, 0.25])
def test_the_rounded_clip_is_the_branching_one(eps):
    u = np.concatenate([np.linspace(-1.0, 2.0, 3001), [-eps, eps, 1.0 - eps, 1.0 + eps, 0.0, 1.0]])
    for x in u:
        v, dv = Hs._smooth_clip(x, eps)
        rv, rdv = branching_clip(x, eps)
        # the same value to round-off (the divisions may become products by reciprocals)
        assert v == pytest.approx(rv, rel=1e-14, abs=1e-16) and dv == pytest.approx(rdv, rel=1e-14, abs=1e-16)


def segment_sums(h, ptr, lo, width, vol, fill, eps):
    """Per segment, over its cells in their order: V_s(h) rounded, V_s'(h), V_s(h) and its material (the loop the
    layout across segments replaced)."""
    out = np.zeros((4, h.shape[0]))
    for i in range(h.shape[0]):
        held = slope = balance = mass = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            iw = 1.0 / width[k]
            x = (h[i] - lo[k]) * iw
            v, dv = Hs._smooth_clip.py_func(x, eps)
            held += vol[k] * v
            slope += vol[k] * iw * dv
            balance += vol[k] * (0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x))
            mass += fill[k]
        out[:, i] = held, slope, balance, mass
    return out


@pytest.mark.parametrize("eps", [2e-3, 0.25])
def test_the_cells_sums_across_segments_are_each_segments_own_to_the_last_bit(eps):
    rng = np.random.default_rng(2)
    S = 301
    count = rng.integers(0, 40, S)  # ragged, some segments without cells, ties in the ranking
    count[:5] = (0, 39, 39, 1, 0)
    ptr = np.concatenate([[0], np.cumsum(count)])
    n = ptr[-1]
    lo = rng.uniform(-5.0, 30.0, n)
    width = rng.uniform(0.05, 1.0, n)
    vol = rng.uniform(0.0, 1.0, n)
    fill = vol * rng.uniform(0.0, 1.0, n)
    h = rng.uniform(-6.0, 32.0, S)
    given = np.full((3, n), np.nan), np.full(S, np.nan)
    cells, rank, rows, mass = Hs._cell_rows(ptr, lo, width, vol, fill, *given)
    assert cells is given[0] or np.shares_memory(cells, given[0])  # written into the arrays given
    made = Hs._cell_rows(ptr, lo, width, vol, fill, np.empty((3, 0)), np.empty(0))  # none given: made
    for a, b in zip(made, (cells, rank, rows, mass)):
        np.testing.assert_array_equal(a, b)
    assert np.array_equal(np.sort(rank), np.arange(S))
    assert np.all(np.diff(count[rank]) <= 0)  # by decreasing number of cells
    A = np.full((4, S), np.nan)
    A[3] = h[rank]
    Hs._cell_sums(cells, rows, A[3], eps, A[0], A[1], A[2])
    expected = segment_sums(h, ptr, lo, width, vol, fill, eps)[:, rank]
    # the same operations in the same order on every segment: equal bit for bit, not to round-off (the solver's
    # answers must not depend on the layout)
    np.testing.assert_array_equal(A[:3], expected[:3])
    np.testing.assert_array_equal(mass, expected[3])


def jordan(x, y):
    """The Jordan product of the second-order cone: (x . y, x0 y_1:2 + y0 x_1:2)."""
    return np.array([x @ y, x[0] * y[1] + y[0] * x[1], x[0] * y[2] + y[0] * x[2]])


def spectral(x):
    """The two spectral values x0 +- |x_1:2| of a vector of the cone's algebra."""
    r = math.hypot(x[1], x[2])
    return x[0] + r, x[0] - r


def test_the_centrality_corrector_moves_the_trial_products_into_their_band():
    # _centrality_u: out = u - lam \ dv, where dv moves the spectral values of the trial point's scaled product
    # (lam - t v) o (lam + t (v - u)) into [low, high] (a decrease capped at high): checked through its definition,
    # lam o (u - out) = dv, and the corrected product's spectral values
    rng = np.random.default_rng(3)
    m, reach = 301, 0.7
    lam, _ = random_cones(rng, m)
    D = np.zeros((Hs.D_ROWS, m))
    D[Hs.LAM:Hs.LAM + 3] = lam.T
    E = np.zeros((10, m))
    E[Hs.WV:Hs.WV + 3] = rng.normal(size=(3, m)) * lam[:, :1].T * rng.choice([0.01, 0.5, 2.0], size=m)
    u = rng.normal(size=(3, m)) * lam[:, :1].T * 0.3
    products = [jordan(lam[j] - reach * E[Hs.WV:Hs.WV + 3, j], lam[j] + reach * (E[Hs.WV:Hs.WV + 3, j] - u[:, j]))
                for j in range(m)]
    values = np.array([spectral(p) for p in products])
    low, high = np.percentile(values, 30), np.percentile(values, 70)  # cones below, inside and above the band
    out = np.full((3, m), np.nan)
    Hs._centrality_u(D, E, u, reach, low, high, out)
    inside_band = above = below = 0
    for j in range(m):
        dv = jordan(lam[j], u[:, j] - out[:, j])
        e1, e2 = spectral(products[j] + dv)
        for before, after in zip(spectral(products[j]), (e1, e2)):
            if low <= before <= high:
                assert after == pytest.approx(before, rel=1e-8, abs=1e-9 * high)
                inside_band += 1
            elif before < low:
                assert after == pytest.approx(low, rel=1e-8, abs=1e-9 * high)
                below += 1
            else:
                assert after == pytest.approx(max(high, before - high), rel=1e-8, abs=1e-9 * high)
                above += 1
    assert min(inside_band, above, below) > 50
