"""Numba kernels of the ALG2 (augmented Lagrangian / ADMM) solve of one Eq. 14 step.

Discrete saddle problem on the band (the dual of the paper's Eq. 14 on the container grid:
``docs/physics.md``, section "The 3-D form (solver alg2)", and ``docs/alg2.md``, section
"The discrete step"), in cell units (lengths in cells, volumes in cell volumes):

    min_u  G(u) + sum_g H(D_g u),   G(u) = sum_i c_i u_i - v_i min(u_i, 0),   H = indicator of the shadows of the friction set,

where ``D_g`` groups the face differences of the open band faces into cell vectors in
grouping ``g``: the three faces of a cell on the sides ``s_g`` (one of the eight octants,
or only the forward one).  Requiring the slope bound in every grouping is the dual of
letting the flux split freely among the groupings, which makes the discretisation
symmetric under every mirror of the grid and removes the first-order bias of a one-sided
grouping, with no checkerboard.

ALG2 splits ``w = u`` (for G) and ``p_g = D_g u`` (for H) with multipliers ``lam`` and
``F_g``; ``sum_g F_g`` is the face flux of the step and ``c_new = c + sum_g D_g^T F_g``
conserves mass exactly for every iterate.  Every grouping covers every open face once,
so ``D_g^T D_g`` is the same graph Laplacian ``L`` for all g.

The friction set is the half-cylinder K+ (no upward flux in any cell and grouping; ``half``
true) or the flat disc K (``friction_set.py``'s module docstring and docs/alg2.md).

Each iteration: a screened-Poisson solve ``(rho_w I + G rho_p L) u = rho_w w - lam + sum_g D_g^T (rho_p p_g - F_g)``
by preconditioned conjugate gradients, then pointwise proximal maps and multiplier steps.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .friction_set import project

#: values below this are flushed to zero (denormals slow first-order iterations tenfold)
TINY = 1e-30


@numba.njit(cache=True)
def grad(u, nbr, sgn, out):
    """D_g u for every grouping g: out[g, b, a] = s_ga (u[n] - u[b]) across the face to n = nbr[g, b, a].

    Whatever the grouping, the value is the difference across that face in the +a
    direction, and zero where the face is closed.
    """
    for b in range(u.shape[0]):
        for gi in range(nbr.shape[0]):
            for a in range(3):
                n = nbr[gi, b, a]
                out[gi, b, a] = sgn[gi, a] * (u[n] - u[b]) if n >= 0 else 0.0


@numba.njit(cache=True)
def grad_t(y, fwd, bwd, sgn, out):
    """sum_g D_g^T y_g = -div of the total face flux (y[g, b, a]: +a flux through b's face of grouping g).

    Gathered, not scattered (ready for a parallel loop): first the total +a
    flux through each cell's forward face (held by the cell itself in the groupings on the
    + side, by its forward neighbour in the others), then the divergence.
    """
    count = out.shape[0]
    phi = np.zeros((count, 3))
    for b in range(count):
        for a in range(3):
            n = fwd[b, a]
            if n < 0:
                continue
            f = 0.0
            for gi in range(sgn.shape[0]):
                f += y[gi, b, a] if sgn[gi, a] > 0 else y[gi, n, a]
            phi[b, a] = f
    for b in range(count):
        s = 0.0
        for a in range(3):
            if fwd[b, a] >= 0:
                s -= phi[b, a]
            m = bwd[b, a]
            if m >= 0:
                s += phi[m, a]
        out[b] = s


@numba.njit(cache=True)
def _apply(u, fwd, bwd, rho_w, rho_p, out):
    for b in range(u.shape[0]):
        s = rho_w * u[b]
        ub = u[b]
        for a in range(3):
            n = fwd[b, a]
            if n >= 0:
                s += rho_p * (ub - u[n])
            m = bwd[b, a]
            if m >= 0:
                s += rho_p * (ub - u[m])
        out[b] = s


@numba.njit(cache=True)
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@numba.njit(cache=True)
def _axpy_residual(u, r, d, q, alpha):
    """u += alpha d, r -= alpha q; returns |r|^2."""
    rr = 0.0
    for i in range(u.shape[0]):
        u[i] += alpha * d[i]
        r[i] -= alpha * q[i]
        rr += r[i] * r[i]
    return rr


@numba.njit(cache=True)
def _precondition(r, degree, rho_w, rho_p, z):
    """z = r / diag; returns <r, z>."""
    rz = 0.0
    for i in range(r.shape[0]):
        z[i] = r[i] / (rho_w + rho_p * degree[i])
        rz += r[i] * z[i]
    return rz


@numba.njit(cache=True)
def conjugate_gradient(u, rhs, fwd, bwd, degree, rho_w, rho_p, tol, max_iter):
    """Jacobi-preconditioned CG for (rho_w I + rho_p D^T D) u = rhs, warm-started from ``u``.

    Stops when the residual's norm is below ``tol`` times the right-hand side's.
    Returns the number of iterations.
    """
    n = u.shape[0]
    z = np.empty(n)
    q = np.empty(n)
    _apply(u, fwd, bwd, rho_w, rho_p, q)
    r = rhs - q
    limit = tol * tol * max(_dot(rhs, rhs), 1e-300)
    rz = _precondition(r, degree, rho_w, rho_p, z)
    if _dot(r, r) <= limit:
        return 0
    d = z.copy()
    it = 0
    while it < max_iter:
        it += 1
        _apply(d, fwd, bwd, rho_w, rho_p, q)
        alpha = rz / _dot(d, q)
        if _axpy_residual(u, r, d, q, alpha) <= limit:
            break
        rz_new = _precondition(r, degree, rho_w, rho_p, z)
        beta = rz_new / rz
        rz = rz_new
        for i in range(n):
            d[i] = z[i] + beta * d[i]
    return it


@numba.njit(cache=True)
def settled_fill_of(u, v, extent):
    """The fill x*(u) that the potential u asks of a cell: v where u <= -extent, 0 where u >= 0, linear between.

    ``extent`` is the cell's height along gravity (cell units) when its material is stacked
    (``cell_energy = "stacked"``); zero gives the centred model's step from v to 0.
    """
    if u >= 0.0:
        return 0.0
    if u <= -extent:
        return v
    return -u * v / extent


@numba.njit(cache=True)
def prox_g(z, c, v, tau, extent):
    """argmin_w G_i(w) + (w - z)^2 / (2 tau), with G_i(w) = c w - min_{x in [0, v]} (x w + extent x^2 / (2 v)).

    The quadratic is the potential energy of material stacked at the bottom of its cell
    (the model's potential energy resolved inside a cell); with ``extent = 0`` G_i is the
    centred model's kinked c w - v min(w, 0), whose prox is a shifted soft threshold.
    G_i' (w) = c - x*(w) is monotone and piecewise linear, so one of three pieces holds.
    """
    w = z - tau * c
    if w >= 0.0:
        return w
    w = z - tau * (c - v)
    if w <= -extent:
        return w
    if extent <= 0.0:
        return 0.0
    return (z - tau * c) / (1.0 + tau * v / extent)


@numba.njit(cache=True)
def _sweep_cell(b, u, w, lam, p, F, g, nbr, c, v, k0, k1, k2, gamma, half, rho_w, rho_p, relax, extent):
    """One cell's share of admm_sweep; returns (largest change of p or w, largest primal residual)."""
    dp = 0.0
    res = 0.0
    for gi in range(nbr.shape[0]):
        m0 = nbr[gi, b, 0] >= 0
        m1 = nbr[gi, b, 1] >= 0
        m2 = nbr[gi, b, 2] >= 0
        a0 = relax * g[gi, b, 0] + (1.0 - relax) * p[gi, b, 0]
        a1 = relax * g[gi, b, 1] + (1.0 - relax) * p[gi, b, 1]
        a2 = relax * g[gi, b, 2] + (1.0 - relax) * p[gi, b, 2]
        ga = (a0, a1, a2)
        r0, r1, r2 = project(a0 + F[gi, b, 0] / rho_p, a1 + F[gi, b, 1] / rho_p, a2 + F[gi, b, 2] / rho_p,
                             k0, k1, k2, gamma, m0, m1, m2, half)
        pn = (r0, r1, r2)
        for a in range(3):
            if nbr[gi, b, a] >= 0:
                dp = max(dp, abs(pn[a] - p[gi, b, a]))
                p[gi, b, a] = pn[a]
                res = max(res, abs(g[gi, b, a] - pn[a]))
                f = F[gi, b, a] + rho_p * (ga[a] - pn[a])
                F[gi, b, a] = f if abs(f) > TINY else 0.0
            else:
                p[gi, b, a] = 0.0
                F[gi, b, a] = 0.0
    ur = relax * u[b] + (1.0 - relax) * w[b]
    wb = prox_g(ur + lam[b] / rho_w, c[b], v[b], 1.0 / rho_w, extent)
    dp = max(dp, abs(wb - w[b]))
    w[b] = wb
    res = max(res, abs(u[b] - wb))
    lb = lam[b] + rho_w * (ur - wb)
    lam[b] = lb if abs(lb) > TINY else 0.0
    return dp, res


@numba.njit(cache=True)
def admm_sweep(u, w, lam, p, F, g, nbr, sgn, c, v, up, gamma, half, rho_w, rho_p, relax, extent):
    """Pointwise half of an ALG2 iteration after the u-solve: prox of H and G, multiplier steps.

    ``relax`` in (0, 2) over-relaxes (Eckstein & Bertsekas): the splits see
    ``relax * (D u) + (1 - relax) * p_old`` instead of ``D u``.
    Returns max |p_new - p_old| (the dual residual's scale) and max |D u - p| (primal).
    """
    grad(u, nbr, sgn, g)
    count = u.shape[0]
    change = np.zeros(count)
    primal = np.zeros(count)
    for b in range(count):
        change[b], primal[b] = _sweep_cell(b, u, w, lam, p, F, g, nbr, c, v, up[0], up[1], up[2], gamma, half,
                                           rho_w, rho_p, relax, extent)
    return change.max(), primal.max()


@numba.njit(cache=True)
def admm_rhs(w, lam, p, F, fwd, bwd, sgn, rho_w, rho_p, tmp, out):
    """rho_w w - lam + sum_g D_g^T (rho_p p_g - F_g)."""
    for gi in range(p.shape[0]):
        for b in range(w.shape[0]):
            for a in range(3):
                tmp[gi, b, a] = rho_p * p[gi, b, a] - F[gi, b, a]
    grad_t(tmp, fwd, bwd, sgn, out)
    for b in range(w.shape[0]):
        out[b] += rho_w * w[b] - lam[b]


@numba.njit(cache=True)
def optimality(u, F, nbr, fwd, bwd, sgn, c, v, up, gamma, half, g, div):
    """Measured optimality of (u, F): box violation of c + D^T F, dual infeasibility of D u, objectives.

    Returns (box_violation, dual_infeasibility, primal_objective, friction_gap, flux_norm,
    dissipation, moved) where ``primal_objective = sum sigma(F)``, ``friction_gap =
    sum sigma(F) - <D u, F>`` (zero at the optimum, where the flux runs along the edge of
    the friction set), ``dissipation = gamma sum |P_perp F|`` and ``moved = sum |D^T F| / 2``.
    """
    k0, k1, k2 = up[0], up[1], up[2]
    grad(u, nbr, sgn, g)
    grad_t(F, fwd, bwd, sgn, div)
    box = 0.0
    moved = 0.0
    for b in range(u.shape[0]):
        cn = c[b] + div[b]
        box = max(box, -cn, cn - v[b])
        moved += abs(div[b])
    dual = 0.0
    prim = 0.0
    inner = 0.0
    norm = 0.0
    diss = 0.0
    for gi in range(nbr.shape[0]):
        for b in range(u.shape[0]):
            m0 = nbr[gi, b, 0] >= 0
            m1 = nbr[gi, b, 1] >= 0
            m2 = nbr[gi, b, 2] >= 0
            r0, r1, r2 = project(g[gi, b, 0], g[gi, b, 1], g[gi, b, 2], k0, k1, k2, gamma, m0, m1, m2, half)
            d = 0.0
            if m0:
                d += (g[gi, b, 0] - r0) ** 2
            if m1:
                d += (g[gi, b, 1] - r1) ** 2
            if m2:
                d += (g[gi, b, 2] - r2) ** 2
            dual = max(dual, math.sqrt(d))
            f0, f1, f2 = F[gi, b, 0], F[gi, b, 1], F[gi, b, 2]
            along = f0 * k0 + f1 * k1 + f2 * k2
            h0, h1, h2 = f0 - along * k0, f1 - along * k1, f2 - along * k2
            fr = gamma * math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
            prim += along + fr
            diss += fr
            inner += g[gi, b, 0] * f0 + g[gi, b, 1] * f1 + g[gi, b, 2] * f2
            norm += abs(f0) + abs(f1) + abs(f2)
    return max(box, 0.0), dual, prim, prim - inner, norm, diss, 0.5 * moved
