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

The splits and multipliers of the groupings are stored cell-major, ``p[b, g, a]`` and
``F[b, g, a]`` (cell, grouping, axis): the sweep reads and writes a cell's 24 values as
one contiguous block.

Each iteration: a screened-Poisson solve ``(rho_w I + G rho_p L) u = rho_w w - lam + sum_g D_g^T (rho_p p_g - F_g)``
by preconditioned conjugate gradients, then pointwise proximal maps and multiplier steps.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .friction_set import project, project_full

#: values below this are flushed to zero (denormals slow first-order iterations tenfold)
TINY = 1e-30


@numba.njit(cache=True, parallel=True)
def _face_totals(y, fwd, sgn):
    """phi[b, a]: the total +a flux through cell b's forward face, summed over the groupings (0 where closed).

    Held by the cell itself in the groupings on the + side, by its forward neighbour in
    the others; gathered, not scattered, so the loop runs in parallel.
    """
    count = fwd.shape[0]
    phi = np.zeros((count, 3))
    for b in numba.prange(count):
        for a in range(3):
            n = fwd[b, a]
            if n < 0:
                continue
            f = 0.0
            for gi in range(sgn.shape[0]):
                f += y[b, gi, a] if sgn[gi, a] > 0 else y[n, gi, a]
            phi[b, a] = f
    return phi


@numba.njit(cache=True, inline="always")
def _divergence_at(phi, fwd, bwd, b):
    """sum_g D_g^T y_g at cell b from the face totals: what enters through its backward faces less what leaves."""
    s = 0.0
    for a in range(3):
        if fwd[b, a] >= 0:
            s -= phi[b, a]
        m = bwd[b, a]
        if m >= 0:
            s += phi[m, a]
    return s


@numba.njit(cache=True, parallel=True)
def grad_t(y, fwd, bwd, sgn, out):
    """sum_g D_g^T y_g = -div of the total face flux (y[b, g, a]: +a flux through b's face of grouping g).

    Gathered, not scattered, so both loops run in parallel: first the total +a flux
    through each cell's forward face (``_face_totals``), then the divergence.
    """
    phi = _face_totals(y, fwd, sgn)
    for b in numba.prange(out.shape[0]):
        out[b] = _divergence_at(phi, fwd, bwd, b)


@numba.njit(cache=True)
def _apply(u, fwd, bwd, rho_w, rho_p, out):
    """out = (rho_w I + rho_p D^T D) u: ``_apply_dot`` without its inner product."""
    _apply_dot(u, fwd, bwd, rho_w, rho_p, out)


@numba.njit(cache=True)
def _apply_dot(d, fwd, bwd, rho_w, rho_p, q):
    """q = (rho_w I + rho_p D^T D) d; returns <d, q> (summed in the order of ``_dot``)."""
    dq = 0.0
    for b in range(d.shape[0]):
        s = rho_w * d[b]
        db = d[b]
        for a in range(3):
            n = fwd[b, a]
            if n >= 0:
                s += rho_p * (db - d[n])
            m = bwd[b, a]
            if m >= 0:
                s += rho_p * (db - d[m])
        q[b] = s
        dq += db * s
    return dq


@numba.njit(cache=True)
def _step_precondition(u, r, d, q, alpha, degree, rho_w, rho_p, z):
    """u += alpha d, r -= alpha q, z = r / diag; returns (|r|^2, <r, z>), one pass for CG's two updates."""
    rr = 0.0
    rz = 0.0
    for i in range(u.shape[0]):
        u[i] += alpha * d[i]
        ri = r[i] - alpha * q[i]
        r[i] = ri
        rr += ri * ri
        zi = ri / (rho_w + rho_p * degree[i])
        z[i] = zi
        rz += ri * zi
    return rr, rz


@numba.njit(cache=True)
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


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
    Returns the number of iterations.  An iteration makes three passes over the band:
    the product with its inner product, the updates of u, r and z with theirs, the
    new direction.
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
        alpha = rz / _apply_dot(d, fwd, bwd, rho_w, rho_p, q)
        rr, rz_new = _step_precondition(u, r, d, q, alpha, degree, rho_w, rho_p, z)
        if rr <= limit:
            break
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


@numba.njit(cache=True, inline="always")
def _one_sided_slopes(u, fwd, bwd, b):
    """The six one-sided differences of ``u`` at cell ``b``: (forward x, y, z, backward x, y, z).

    Forward ``u[n] - u[b]`` towards the +a neighbour, backward ``-(u[m] - u[b])`` from the
    -a one (0 where that face is closed).  Grouping ``g``'s ``D_g u`` picks, per axis, the
    forward slope where ``sgn[g, a] > 0`` and the backward one otherwise, so the sweep reads
    each neighbour's potential once for all groupings.
    """
    ub = u[b]
    f0, f1, f2 = fwd[b, 0], fwd[b, 1], fwd[b, 2]
    m0, m1, m2 = bwd[b, 0], bwd[b, 1], bwd[b, 2]
    return ((u[f0] - ub) if f0 >= 0 else 0.0, (u[f1] - ub) if f1 >= 0 else 0.0, (u[f2] - ub) if f2 >= 0 else 0.0,
            -(u[m0] - ub) if m0 >= 0 else 0.0, -(u[m1] - ub) if m1 >= 0 else 0.0, -(u[m2] - ub) if m2 >= 0 else 0.0)


@numba.njit(cache=True, inline="always")
def _grouping_slopes(sgn, gi, fwd, bwd, b, sf0, sf1, sf2, sb0, sb1, sb2):
    """Grouping ``gi``'s ``D_g u`` at cell ``b`` and which of its faces are open: ``(g0, g1, g2, m0, m1, m2)``.

    Per axis the forward slope (``sf``) where ``sgn[gi, a] > 0``, else the backward one
    (``sb``), from :func:`_one_sided_slopes`; ``m_a`` whether that face is open.
    """
    if sgn[gi, 0] > 0:
        g0, m0 = sf0, fwd[b, 0] >= 0
    else:
        g0, m0 = sb0, bwd[b, 0] >= 0
    if sgn[gi, 1] > 0:
        g1, m1 = sf1, fwd[b, 1] >= 0
    else:
        g1, m1 = sb1, bwd[b, 1] >= 0
    if sgn[gi, 2] > 0:
        g2, m2 = sf2, fwd[b, 2] >= 0
    else:
        g2, m2 = sb2, bwd[b, 2] >= 0
    return g0, g1, g2, m0, m1, m2


@numba.njit(cache=True, inline="always")
def _shadow_distance2(g0, g1, g2, m0, m1, m2, k0, k1, k2, gamma, half):
    """The squared distance of a grouping's ``D_g u`` from the shadow of the friction set on its open faces."""
    r0, r1, r2 = project(g0, g1, g2, k0, k1, k2, gamma, m0, m1, m2, half)
    d = 0.0
    if m0:
        d += (g0 - r0) ** 2
    if m1:
        d += (g1 - r1) ** 2
    if m2:
        d += (g2 - r2) ** 2
    return d


@numba.njit(cache=True, inline="always")
def _split_update(is_open, slope, p_old, f_old, p_new, rho_p, relax):
    """One coordinate of a p_g split after its projection: (p, F, |p - p_old|, |D u - p|).

    ``slope`` is the coordinate of D_g u; the multiplier steps along the over-relaxed
    ``relax slope + (1 - relax) p_old``.  A closed face carries neither split nor flux.
    """
    if not is_open:
        return 0.0, 0.0, 0.0, 0.0
    f = f_old + rho_p * (relax * slope + (1.0 - relax) * p_old - p_new)
    if abs(f) <= TINY:
        f = 0.0
    return p_new, f, abs(p_new - p_old), abs(slope - p_new)


@numba.njit(cache=True, inline="always")
def _open_split(p, F, load, b, gi, a, slope, p_old, f_old, relaxed, p_new, rho_p):
    """Store one coordinate of an open face's split, multiplier and load; returns (|p - p_old|, |D u - p|).

    ``relaxed`` is ``relax slope + (1 - relax) p_old``, the point the multiplier steps along.
    """
    f = f_old + rho_p * (relaxed - p_new)
    if abs(f) <= TINY:
        f = 0.0
    p[b, gi, a] = p_new
    F[b, gi, a] = f
    load[b, gi, a] = rho_p * p_new - f
    return abs(p_new - p_old), abs(slope - p_new)


@numba.njit(cache=True, inline="always")
def _sweep_open_cell(b, p, F, load, sgn, slopes, k0, k1, k2, gamma, half, rho_p, relax):
    """The splits of a cell whose six faces are all open: every grouping projects onto the full set.

    The same arithmetic as the general case with every coordinate open, without the
    per-grouping tests of which faces are closed.
    """
    sf0, sf1, sf2, sb0, sb1, sb2 = slopes
    om = 1.0 - relax
    dp = 0.0
    res = 0.0
    for gi in range(sgn.shape[0]):
        g0 = sf0 if sgn[gi, 0] > 0 else sb0
        g1 = sf1 if sgn[gi, 1] > 0 else sb1
        g2 = sf2 if sgn[gi, 2] > 0 else sb2
        p0, p1, p2 = p[b, gi, 0], p[b, gi, 1], p[b, gi, 2]
        f0, f1, f2 = F[b, gi, 0], F[b, gi, 1], F[b, gi, 2]
        a0 = relax * g0 + om * p0
        a1 = relax * g1 + om * p1
        a2 = relax * g2 + om * p2
        r0, r1, r2 = project_full(a0 + f0 / rho_p, a1 + f1 / rho_p, a2 + f2 / rho_p, k0, k1, k2, gamma, half)
        d0, e0 = _open_split(p, F, load, b, gi, 0, g0, p0, f0, a0, r0, rho_p)
        d1, e1 = _open_split(p, F, load, b, gi, 1, g1, p1, f1, a1, r1, rho_p)
        d2, e2 = _open_split(p, F, load, b, gi, 2, g2, p2, f2, a2, r2, rho_p)
        dp = max(dp, d0, d1, d2)
        res = max(res, e0, e1, e2)
    return dp, res


@numba.njit(cache=True, inline="always")
def _sweep_bounded_cell(b, p, F, load, fwd, bwd, sgn, slopes, k0, k1, k2, gamma, half, rho_p, relax):
    """The splits of a cell with a closed face (a wall or the band's edge): each grouping projects onto its shadow."""
    sf0, sf1, sf2, sb0, sb1, sb2 = slopes
    dp = 0.0
    res = 0.0
    for gi in range(sgn.shape[0]):
        g0, g1, g2, m0, m1, m2 = _grouping_slopes(sgn, gi, fwd, bwd, b, sf0, sf1, sf2, sb0, sb1, sb2)
        p0, p1, p2 = p[b, gi, 0], p[b, gi, 1], p[b, gi, 2]
        f0, f1, f2 = F[b, gi, 0], F[b, gi, 1], F[b, gi, 2]
        r0, r1, r2 = project(relax * g0 + (1.0 - relax) * p0 + f0 / rho_p,
                             relax * g1 + (1.0 - relax) * p1 + f1 / rho_p,
                             relax * g2 + (1.0 - relax) * p2 + f2 / rho_p,
                             k0, k1, k2, gamma, m0, m1, m2, half)
        p[b, gi, 0], F[b, gi, 0], d, e = _split_update(m0, g0, p0, f0, r0, rho_p, relax)
        dp, res = max(dp, d), max(res, e)
        p[b, gi, 1], F[b, gi, 1], d, e = _split_update(m1, g1, p1, f1, r1, rho_p, relax)
        dp, res = max(dp, d), max(res, e)
        p[b, gi, 2], F[b, gi, 2], d, e = _split_update(m2, g2, p2, f2, r2, rho_p, relax)
        dp, res = max(dp, d), max(res, e)
        load[b, gi, 0] = rho_p * p[b, gi, 0] - F[b, gi, 0]
        load[b, gi, 1] = rho_p * p[b, gi, 1] - F[b, gi, 1]
        load[b, gi, 2] = rho_p * p[b, gi, 2] - F[b, gi, 2]
    return dp, res


@numba.njit(cache=True, inline="always")
def _all_open(fwd, bwd, b):
    return fwd[b, 0] >= 0 and fwd[b, 1] >= 0 and fwd[b, 2] >= 0 and bwd[b, 0] >= 0 and bwd[b, 1] >= 0 and bwd[b, 2] >= 0


@numba.njit(cache=True, inline="always")
def _sweep_cell(b, u, w, lam, p, F, load, fwd, bwd, sgn, c, v, k0, k1, k2, gamma, half, rho_w, rho_p, relax, extent):
    """One cell's share of admm_sweep; returns (largest change of p or w, largest primal residual).

    D_g u is formed here from ``u`` (no stored gradient: the sweep reads each of the six
    neighbours' potential once and writes the splits and the next right-hand side's
    ``load = rho_p p - F``).  A cell with all six faces open (most of the band) takes a
    path without the tests for closed faces.
    """
    slopes = _one_sided_slopes(u, fwd, bwd, b)
    if _all_open(fwd, bwd, b):
        dp, res = _sweep_open_cell(b, p, F, load, sgn, slopes, k0, k1, k2, gamma, half, rho_p, relax)
    else:
        dp, res = _sweep_bounded_cell(b, p, F, load, fwd, bwd, sgn, slopes, k0, k1, k2, gamma, half, rho_p, relax)
    ub = u[b]
    ur = relax * ub + (1.0 - relax) * w[b]
    wb = prox_g(ur + lam[b] / rho_w, c[b], v[b], 1.0 / rho_w, extent)
    dp = max(dp, abs(wb - w[b]))
    w[b] = wb
    res = max(res, abs(ub - wb))
    lb = lam[b] + rho_w * (ur - wb)
    lam[b] = lb if abs(lb) > TINY else 0.0
    return dp, res


@numba.njit(cache=True, parallel=True)
def admm_sweep(u, w, lam, p, F, fwd, bwd, sgn, c, v, up, gamma, half, rho_w, rho_p, relax, extent, load):
    """Pointwise half of an ALG2 iteration after the u-solve: prox of H and G, multiplier steps.

    ``relax`` in (0, 2) over-relaxes (Eckstein & Bertsekas): the splits see
    ``relax * (D u) + (1 - relax) * p_old`` instead of ``D u``.  Cells are independent
    given ``u``, so the loop runs in parallel.  ``p``, ``F`` and ``load`` are cell-major
    (cell, grouping, axis); ``load`` receives ``rho_p p - F`` of the new splits on the open
    faces, which the next u-update's right-hand side needs (``admm_rhs_of_load``; its
    entries on closed faces are zero).  Returns max |p_new - p_old| (the dual residual's
    scale) and max |D u - p| (primal).
    """
    count = u.shape[0]
    change = np.zeros(count)
    primal = np.zeros(count)
    for b in numba.prange(count):
        change[b], primal[b] = _sweep_cell(b, u, w, lam, p, F, load, fwd, bwd, sgn, c, v, up[0], up[1], up[2], gamma,
                                           half, rho_w, rho_p, relax, extent)
    return change.max(), primal.max()


@numba.njit(cache=True, parallel=True)
def admm_rhs(w, lam, p, F, fwd, bwd, sgn, rho_w, rho_p, tmp, out):
    """rho_w w - lam + sum_g D_g^T (rho_p p_g - F_g); ``tmp`` receives ``rho_p p - F``."""
    for b in numba.prange(w.shape[0]):
        for gi in range(p.shape[1]):
            for a in range(3):
                tmp[b, gi, a] = rho_p * p[b, gi, a] - F[b, gi, a]
    admm_rhs_of_load(tmp, w, lam, fwd, bwd, sgn, rho_w, out)


@numba.njit(cache=True, parallel=True)
def admm_rhs_of_load(load, w, lam, fwd, bwd, sgn, rho_w, out):
    """rho_w w - lam + sum_g D_g^T load_g: the u-update's right-hand side from the load the sweep left."""
    phi = _face_totals(load, fwd, sgn)
    for b in numba.prange(w.shape[0]):
        out[b] = _divergence_at(phi, fwd, bwd, b) + (rho_w * w[b] - lam[b])


@numba.njit(cache=True, parallel=True)
def optimality(u, F, fwd, bwd, sgn, c, v, up, gamma, half, div):
    """Measured optimality of (u, F): box violation of c + D^T F, dual infeasibility of D u, objectives.

    ``F`` is cell-major (cell, grouping, axis), as in ``admm_sweep``.
    Returns (box_violation, dual_infeasibility, primal_objective, friction_gap, flux_norm,
    dissipation, moved) where ``primal_objective = sum sigma(F)``, ``friction_gap =
    sum sigma(F) - <D u, F>`` (zero at the optimum, where the flux runs along the edge of
    the friction set), ``dissipation = gamma sum |P_perp F|`` and ``moved = sum |D^T F| / 2``;
    ``div`` receives D^T F.  Cells are independent, so the loop runs in parallel.
    """
    k0, k1, k2 = up[0], up[1], up[2]
    grad_t(F, fwd, bwd, sgn, div)
    count = u.shape[0]
    box = np.zeros(count)
    dual = np.zeros(count)
    moved = 0.0
    prim = 0.0
    inner = 0.0
    norm = 0.0
    diss = 0.0
    for b in numba.prange(count):
        cn = c[b] + div[b]
        box[b] = max(-cn, cn - v[b])
        moved += abs(div[b])
        sf0, sf1, sf2, sb0, sb1, sb2 = _one_sided_slopes(u, fwd, bwd, b)
        worst = 0.0
        for gi in range(sgn.shape[0]):
            g0, g1, g2, m0, m1, m2 = _grouping_slopes(sgn, gi, fwd, bwd, b, sf0, sf1, sf2, sb0, sb1, sb2)
            worst = max(worst, _shadow_distance2(g0, g1, g2, m0, m1, m2, k0, k1, k2, gamma, half))
            f0, f1, f2 = F[b, gi, 0], F[b, gi, 1], F[b, gi, 2]
            along = f0 * k0 + f1 * k1 + f2 * k2
            h0, h1, h2 = f0 - along * k0, f1 - along * k1, f2 - along * k2
            fr = gamma * math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
            prim += along + fr
            diss += fr
            inner += g0 * f0 + g1 * f1 + g2 * f2
            norm += abs(f0) + abs(f1) + abs(f2)
        dual[b] = math.sqrt(worst)
    worst_box = max(box.max(), 0.0) if count else 0.0
    worst_dual = dual.max() if count else 0.0
    return worst_box, worst_dual, prim, prim - inner, norm, diss, 0.5 * moved


@numba.njit(cache=True, parallel=True)
def dual_infeasibility(u, fwd, bwd, sgn, up, gamma, half):
    """max over cells and groupings of the distance of D_g u from the shadow of the friction set.

    ``optimality``'s dual infeasibility alone: the measure that decides a candidate with no
    flux ("nothing moves"), whose other measures need no sweep over the groupings.
    """
    k0, k1, k2 = up[0], up[1], up[2]
    count = u.shape[0]
    dual = np.zeros(count)
    for b in numba.prange(count):
        sf0, sf1, sf2, sb0, sb1, sb2 = _one_sided_slopes(u, fwd, bwd, b)
        worst = 0.0
        for gi in range(sgn.shape[0]):
            g0, g1, g2, m0, m1, m2 = _grouping_slopes(sgn, gi, fwd, bwd, b, sf0, sf1, sf2, sb0, sb1, sb2)
            worst = max(worst, _shadow_distance2(g0, g1, g2, m0, m1, m2, k0, k1, k2, gamma, half))
        dual[b] = math.sqrt(worst)
    return dual.max() if count else 0.0
