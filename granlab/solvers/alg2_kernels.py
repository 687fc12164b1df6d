"""Numba kernels of the ALG2 (augmented Lagrangian / ADMM) solve of one Eq. 14 step.

Discrete saddle problem on the band (PHYSICS.md section 3), in cell units (lengths in
cells, volumes in cell volumes):

    min_u  G(u) + H(D u),   G(u) = sum_i c_i u_i - v_i min(u_i, 0),   H = indicator of the shadows of K,

with ``D`` the forward difference on open band faces.  ALG2 splits ``w = u`` (for G) and
``p = D u`` (for H) with multipliers ``lam`` and ``F``; ``F`` is the face flux of the step
and ``c_new = c - div F = c + D^T F`` conserves mass exactly for every iterate.

Each iteration: a screened-Poisson solve ``(rho_w I + rho_p D^T D) u = rho_w w - lam + D^T (rho_p p - F)``
by preconditioned conjugate gradients, then pointwise proximal maps and multiplier steps.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .friction_disc import project

#: values below this are flushed to zero (denormals slow first-order iterations tenfold)
TINY = 1e-30


@numba.njit(cache=True)
def grad(u, fwd, out):
    """Forward differences on open faces (zero on closed ones)."""
    for b in range(u.shape[0]):
        for a in range(3):
            n = fwd[b, a]
            out[b, a] = u[n] - u[b] if n >= 0 else 0.0


@numba.njit(cache=True)
def grad_t(y, fwd, bwd, out):
    """D^T y = -div y for a face field y (one value per cell and forward face)."""
    for b in range(out.shape[0]):
        s = 0.0
        for a in range(3):
            m = bwd[b, a]
            if m >= 0:
                s += y[m, a]
            if fwd[b, a] >= 0:
                s -= y[b, a]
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
def conjugate_gradient(u, rhs, fwd, bwd, degree, rho_w, rho_p, tol, max_iter):
    """Jacobi-preconditioned CG for (rho_w I + rho_p D^T D) u = rhs, warm-started from ``u``.

    Stops when the residual's norm is below ``tol`` times the right-hand side's.
    Returns the number of iterations.
    """
    n = u.shape[0]
    r = np.empty(n)
    z = np.empty(n)
    q = np.empty(n)
    _apply(u, fwd, bwd, rho_w, rho_p, q)
    rhs_norm = 0.0
    for i in range(n):
        r[i] = rhs[i] - q[i]
        rhs_norm += rhs[i] * rhs[i]
    limit = tol * tol * max(rhs_norm, 1e-300)
    rz = 0.0
    rr = 0.0
    for i in range(n):
        z[i] = r[i] / (rho_w + rho_p * degree[i])
        rz += r[i] * z[i]
        rr += r[i] * r[i]
    if rr <= limit:
        return 0
    d = z.copy()
    it = 0
    while it < max_iter:
        it += 1
        _apply(d, fwd, bwd, rho_w, rho_p, q)
        dq = 0.0
        for i in range(n):
            dq += d[i] * q[i]
        alpha = rz / dq
        rr = 0.0
        for i in range(n):
            u[i] += alpha * d[i]
            r[i] -= alpha * q[i]
            rr += r[i] * r[i]
        if rr <= limit:
            break
        rz_new = 0.0
        for i in range(n):
            z[i] = r[i] / (rho_w + rho_p * degree[i])
            rz_new += r[i] * z[i]
        beta = rz_new / rz
        rz = rz_new
        for i in range(n):
            d[i] = z[i] + beta * d[i]
    return it


@numba.njit(cache=True)
def prox_g(z, c, v, tau):
    """argmin_w G_i(w) + (w - z)^2 / (2 tau): a soft threshold with slopes c (w > 0) and c - v (w < 0)."""
    if z - tau * c > 0.0:
        return z - tau * c
    if z - tau * (c - v) < 0.0:
        return z - tau * (c - v)
    return 0.0


@numba.njit(cache=True)
def admm_sweep(u, w, lam, p, F, g, fwd, c, v, up, gamma, rho_w, rho_p, relax):
    """Pointwise half of an ALG2 iteration after the u-solve: prox of H and G, multiplier steps.

    ``relax`` in (0, 2) over-relaxes (Eckstein & Bertsekas): the splits see
    ``relax * (D u) + (1 - relax) * p_old`` instead of ``D u``.
    Returns max |p_new - p_old| (the dual residual's scale) and max |D u - p| (primal).
    """
    grad(u, fwd, g)
    k0, k1, k2 = up[0], up[1], up[2]
    dp = 0.0
    res = 0.0
    for b in range(u.shape[0]):
        m0 = fwd[b, 0] >= 0
        m1 = fwd[b, 1] >= 0
        m2 = fwd[b, 2] >= 0
        a0 = relax * g[b, 0] + (1.0 - relax) * p[b, 0]
        a1 = relax * g[b, 1] + (1.0 - relax) * p[b, 1]
        a2 = relax * g[b, 2] + (1.0 - relax) * p[b, 2]
        ga = (a0, a1, a2)
        q0 = a0 + F[b, 0] / rho_p
        q1 = a1 + F[b, 1] / rho_p
        q2 = a2 + F[b, 2] / rho_p
        r0, r1, r2 = project(q0, q1, q2, k0, k1, k2, gamma, m0, m1, m2)
        pn = (r0 if m0 else 0.0, r1 if m1 else 0.0, r2 if m2 else 0.0)
        for a in range(3):
            if fwd[b, a] >= 0:
                dp = max(dp, abs(pn[a] - p[b, a]))
                p[b, a] = pn[a]
                res = max(res, abs(g[b, a] - pn[a]))
                f = F[b, a] + rho_p * (ga[a] - pn[a])
                F[b, a] = f if abs(f) > TINY else 0.0
            else:
                p[b, a] = 0.0
                F[b, a] = 0.0
        ur = relax * u[b] + (1.0 - relax) * w[b]
        wb = prox_g(ur + lam[b] / rho_w, c[b], v[b], 1.0 / rho_w)
        dp = max(dp, abs(wb - w[b]))
        w[b] = wb
        res = max(res, abs(u[b] - wb))
        lb = lam[b] + rho_w * (ur - wb)
        lam[b] = lb if abs(lb) > TINY else 0.0
    return dp, res


@numba.njit(cache=True)
def admm_rhs(w, lam, p, F, fwd, bwd, rho_w, rho_p, tmp, out):
    """rho_w w - lam + D^T (rho_p p - F)."""
    for b in range(w.shape[0]):
        for a in range(3):
            tmp[b, a] = rho_p * p[b, a] - F[b, a]
    grad_t(tmp, fwd, bwd, out)
    for b in range(w.shape[0]):
        out[b] += rho_w * w[b] - lam[b]


@numba.njit(cache=True)
def optimality(u, F, fwd, bwd, c, v, up, gamma, g, div):
    """Measured optimality of (u, F): box violation of c + D^T F, dual infeasibility of D u, objectives.

    Returns (box_violation, dual_infeasibility, primal_objective, dual_G, dissipation, moved)
    where ``primal_objective = sum sigma(F)``, ``dual_G = G(u)`` (the duality gap is their sum),
    ``dissipation = gamma sum |P_perp F|`` and ``moved = sum |D^T F| / 2``.
    """
    k0, k1, k2 = up[0], up[1], up[2]
    grad(u, fwd, g)
    grad_t(F, fwd, bwd, div)
    box = 0.0
    dual = 0.0
    prim = 0.0
    gval = 0.0
    diss = 0.0
    moved = 0.0
    for b in range(u.shape[0]):
        cn = c[b] + div[b]
        box = max(box, -cn, cn - v[b])
        moved += abs(div[b])
        m0 = fwd[b, 0] >= 0
        m1 = fwd[b, 1] >= 0
        m2 = fwd[b, 2] >= 0
        r0, r1, r2 = project(g[b, 0], g[b, 1], g[b, 2], k0, k1, k2, gamma, m0, m1, m2)
        d = 0.0
        if m0:
            d += (g[b, 0] - r0) ** 2
        if m1:
            d += (g[b, 1] - r1) ** 2
        if m2:
            d += (g[b, 2] - r2) ** 2
        dual = max(dual, math.sqrt(d))
        f0, f1, f2 = F[b, 0], F[b, 1], F[b, 2]
        along = f0 * k0 + f1 * k1 + f2 * k2
        h0, h1, h2 = f0 - along * k0, f1 - along * k1, f2 - along * k2
        fr = gamma * math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
        prim += along + fr
        diss += fr
        ub = u[b]
        gval += c[b] * ub - v[b] * min(ub, 0.0)
    return max(box, 0.0), dual, prim, gval, diss, 0.5 * moved
