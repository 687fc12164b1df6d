"""alg2's numba kernels against plain-numpy references of the same formulas.

The references are written from the definitions in ``granlab/solvers/alg2/kernels.py``'s
module docstring (D_g as face differences, the proximal maps, the multiplier steps), loop
over cells in Python and project with ``friction_set.project_array``; the kernels run
in parallel over cells.  Both do the same arithmetic in a different order, so they agree
to round-off (1e-12 relative on values of order one).  The references keep the groupings'
splits grouping-major, (grouping, cell, axis); the kernels take them cell-major
(``cell_major``).
"""

import math

import numpy as np
import pytest

from granlab.containers import Cylinder
from granlab.geometry import Grid, open_fraction, settled_fill
from granlab.schedules import FixedAxis
from granlab.solvers.alg2 import kernels as K
from granlab.solvers.alg2.friction_set import project_array
from granlab.solvers.alg2.narrow_band import narrow_band
from granlab.solvers.alg2.solver import grouping_neighbours, grouping_signs

GAMMA = 0.7


def cell_major(x):
    """(grouping, cell, axis) -> the kernels' (cell, grouping, axis), contiguous."""
    return np.ascontiguousarray(np.transpose(x, (1, 0, 2)))


def grouping_major(x):
    return np.transpose(x, (1, 0, 2))


def band_state(seed=0):
    """A band of a half-filled drum at n = 10 with random splits, multipliers and potential."""
    container = Cylinder(1.0, 1.0)
    grid = Grid.around(container, 10)
    v = open_fraction(container, grid)
    fill, _ = settled_fill(v, grid, 0.5)
    band = narrow_band(fill, v, 2, np.asarray(grid.origin) / grid.h)
    sgn = grouping_signs("octants")
    nbr = grouping_neighbours(band, sgn)
    rng = np.random.default_rng(seed)
    G, N = len(sgn), band.size
    state = dict(u=rng.normal(size=N), w=rng.normal(size=N), lam=rng.normal(size=N),
                 p=rng.normal(size=(G, N, 3)), F=rng.normal(size=(G, N, 3)))
    for key in ("p", "F"):
        state[key][nbr < 0] = 0.0
    c = fill.ravel()[band.cells].copy()
    vv = v.ravel()[band.cells].copy()
    up = FixedAxis((0, 1, 0)).up(math.radians(40))
    return band, sgn, nbr, state, c, vv, up


def reference_gradient(u, nbr, sgn):
    g = np.zeros(nbr.shape)
    for gi in range(nbr.shape[0]):
        for a in range(3):
            n = nbr[gi, :, a]
            g[gi, :, a] = np.where(n >= 0, sgn[gi, a] * (u[n] - u), 0.0)
    return g


def reference_prox_g(z, c, v, tau, extent):
    """argmin_w c w - min_{x in [0, v]} (x w + extent x^2 / (2 v)) + (w - z)^2 / (2 tau), by bisection on w."""
    lo, hi = z - tau * (abs(c) + abs(v) + 1.0), z + tau * (abs(c) + abs(v) + 1.0)
    for _ in range(200):  # the derivative c - x*(w) + (w - z) / tau is increasing in w
        mid = 0.5 * (lo + hi)
        x = v if mid <= -extent else (0.0 if mid >= 0 else -mid * v / extent)
        if c - x + (mid - z) / tau > 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def reference_sweep(state, nbr, sgn, c, v, up, half, rho_w, rho_p, relax, extent):
    u, w, lam, p, F = (state[k].copy() for k in ("u", "w", "lam", "p", "F"))
    g = reference_gradient(u, nbr, sgn)
    a = relax * g + (1 - relax) * p
    p_new = np.zeros_like(p)
    for gi in range(len(sgn)):
        p_new[gi] = project_array(a[gi] + F[gi] / rho_p, up, GAMMA, nbr[gi] >= 0, half)
    is_open = nbr >= 0
    p_new = np.where(is_open, p_new, 0.0)
    F_new = np.where(is_open, F + rho_p * (a - p_new), 0.0)
    change = np.max(np.where(is_open, np.abs(p_new - p), 0.0), axis=(0, 2))
    primal = np.max(np.where(is_open, np.abs(g - p_new), 0.0), axis=(0, 2))
    ur = relax * u + (1 - relax) * w
    w_new = np.array([reference_prox_g(ur[b] + lam[b] / rho_w, c[b], v[b], 1 / rho_w, extent) for b in range(len(u))])
    lam_new = lam + rho_w * (ur - w_new)
    change = np.maximum(change, np.abs(w_new - w))
    primal = np.maximum(primal, np.abs(u - w_new))
    return dict(w=w_new, lam=lam_new, p=p_new, F=F_new), change.max(), primal.max()


@pytest.mark.parametrize("half,relax,extent", [(True, 1.6, 1.3), (False, 1.0, 1.3), (True, 1.2, 0.0)])
def test_sweep_matches_the_reference(half, relax, extent):
    band, sgn, nbr, state, c, v, up = band_state()
    all_open = ((band.forward >= 0) & (band.backward >= 0)).all(axis=1)
    assert 0 < all_open.sum() < band.size  # both of the sweep's paths: six open faces, and a closed one
    rho_w, rho_p = 0.7, 1.9
    expected, change_ref, primal_ref = reference_sweep(state, nbr, sgn, c, v, up, half, rho_w, rho_p, relax, extent)
    s = {k: (cell_major(x) if x.ndim == 3 else x.copy()) for k, x in state.items()}
    load = np.full_like(s["p"], np.nan)
    change, primal = K.admm_sweep(s["u"], s["w"], s["lam"], s["p"], s["F"], band.forward, band.backward, sgn, c, v,
                                  up, GAMMA, half, rho_w, rho_p, relax, extent, load)
    for key, value in expected.items():
        got = grouping_major(s[key]) if s[key].ndim == 3 else s[key]
        assert np.allclose(got, value, rtol=1e-12, atol=1e-10), key
    assert change == pytest.approx(change_ref, rel=1e-12)
    assert primal == pytest.approx(primal_ref, rel=1e-12)
    # the next right-hand side's load, rho_p p - F of the new splits, on every open face
    is_open = nbr >= 0
    assert np.allclose(grouping_major(load)[is_open], (rho_p * expected["p"] - expected["F"])[is_open], rtol=1e-12,
                       atol=1e-12)
    # ... from which the right-hand side is the one admm_rhs forms from the splits
    rhs_load, rhs_splits = np.empty(band.size), np.empty(band.size)
    K.admm_rhs_of_load(load, s["w"], s["lam"], band.forward, band.backward, sgn, rho_w, rhs_load)
    K.admm_rhs(s["w"], s["lam"], s["p"], s["F"], band.forward, band.backward, sgn, rho_w, rho_p,
               np.empty_like(load), rhs_splits)
    assert np.allclose(rhs_load, rhs_splits, rtol=1e-12, atol=1e-12)


def test_rhs_and_conjugate_gradient_solve_the_u_update():
    """admm_rhs is rho_w w - lam + sum_g D_g^T (rho_p p_g - F_g); CG solves (rho_w I + G rho_p L) u = rhs."""
    band, sgn, nbr, state, c, v, up = band_state(1)
    rho_w, rho_p = 0.9, 1.7
    G, N = nbr.shape[0], band.size
    y = rho_p * state["p"] - state["F"]
    p, F = cell_major(state["p"]), cell_major(state["F"])
    # D_g^T y_g by the definition <D_g^T y, x> = <y, D_g x> on the unit vectors x
    D = np.zeros((G, N, 3, N))
    for b in range(N):
        e = np.zeros(N)
        e[b] = 1.0
        D[..., b] = reference_gradient(e, nbr, sgn)
    expected = rho_w * state["w"] - state["lam"] + np.einsum("gba,gbac->c", y, D)
    rhs = np.empty(N)
    K.admm_rhs(state["w"], state["lam"], p, F, band.forward, band.backward, sgn, rho_w, rho_p, np.empty_like(p), rhs)
    assert np.allclose(rhs, expected, rtol=1e-12, atol=1e-10)
    L = np.einsum("gbai,gbaj->ij", D, D) / G  # every grouping covers every open face once
    degree = ((band.forward >= 0).sum(axis=1) + (band.backward >= 0).sum(axis=1)).astype(float)
    u = np.zeros(N)
    K.conjugate_gradient(u, rhs, band.forward, band.backward, degree, rho_w, G * rho_p, 1e-12, 1000)
    assert np.allclose((rho_w * np.eye(N) + G * rho_p * L) @ u, rhs, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("half", [True, False])
def test_optimality_matches_the_reference(half):
    """Box violation, dual infeasibility and the objective sums of optimality, from their definitions."""
    band, sgn, nbr, state, c, v, up = band_state(2)
    u, F = state["u"], 0.01 * state["F"]
    g = reference_gradient(u, nbr, sgn)
    div_ref = np.zeros(band.size)
    for b in range(band.size):  # D^T F by <D^T F, e_b> = <F, D e_b>
        e = np.zeros(band.size)
        e[b] = 1.0
        div_ref[b] = np.sum(F * reference_gradient(e, nbr, sgn))
    c_new = c + div_ref
    box_ref = max(0.0, np.max(-c_new), np.max(c_new - v))
    is_open = nbr >= 0
    dual_ref = 0.0
    for gi in range(len(sgn)):
        proj = project_array(g[gi], up, GAMMA, is_open[gi], half)
        dual_ref = max(dual_ref, np.max(np.linalg.norm(np.where(is_open[gi], g[gi] - proj, 0.0), axis=1)))
    along = F @ up
    friction = GAMMA * np.linalg.norm(F - along[..., None] * up, axis=-1)
    prim_ref = np.sum(along + friction)
    div = np.empty(band.size)
    box, dual, prim, gap, norm, diss, moved = K.optimality(u, cell_major(F), band.forward, band.backward, sgn, c, v,
                                                           up, GAMMA, half, div)
    assert np.allclose(div, div_ref, rtol=1e-12, atol=1e-12)
    assert box == pytest.approx(box_ref, rel=1e-12)
    assert dual == pytest.approx(dual_ref, rel=1e-9)
    # the measure alone, as the "nothing moves" test takes it, is the same number
    assert K.dual_infeasibility(u, band.forward, band.backward, sgn, up, GAMMA, half) == dual
    assert prim == pytest.approx(prim_ref, rel=1e-12)
    assert gap == pytest.approx(prim_ref - np.sum(g * F), rel=1e-12)
    assert norm == pytest.approx(np.abs(F).sum(), rel=1e-12)
    assert diss == pytest.approx(friction.sum(), rel=1e-12)
    assert moved == pytest.approx(0.5 * np.abs(div_ref).sum(), rel=1e-12)


def test_a_step_on_two_threads_matches_one():
    """solver.threads changes only how the parallel loops are split: the same step to round-off.

    The sums of the optimality measures are reduced in another order on two threads, so a
    stopping test can in principle fall an iteration check later; the fills agree to the
    tolerance the step is solved to (tol_primal, 1e-4 cell volumes), here far closer.
    """
    import numba

    from granlab.solvers.alg2.solver import Alg2Solver

    container = Cylinder(1.0, 1.0)
    grid = Grid.around(container, 10)
    v = open_fraction(container, grid)
    fill, _ = settled_fill(v, grid, 0.5)
    up = FixedAxis((0, 1, 0)).up(math.radians(45))
    results = [Alg2Solver(grid, v, GAMMA, threads=t).step(fill, up) for t in (1, min(2, numba.config.NUMBA_NUM_THREADS))]
    assert all(r.converged for r in results)
    assert np.abs(results[0].fill - results[1].fill).max() < 1e-6
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS  # the solver restores the thread count
