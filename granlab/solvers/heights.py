"""The reduced form's heights: one free-surface height per column segment, projected onto slopes of at most gamma.

PHYSICS.md section 2.  For segments ``s`` with the volume ``V_s(h)`` their window holds
below height ``h`` (nondecreasing, piecewise linear: each window cell's open volume spread
over its height interval) and the material ``m_s`` they hold, a step is

    minimise  sum_s F_s(h_s),   F_s(h) = integral of (V_s(h) - m_s) dh,
    subject to  |grad h| <= gamma  at every segment,

``F_s`` convex and continued linearly beyond the segment (a full or an empty segment).
The stationarity condition ``V_s(h_s) - m_s = (what the slope bound moves)`` is the mass
balance of the step: the bound is invariant under adding a constant to ``h``, so the
optimum keeps every pocket's material by itself.

**The slope bound, discretised.**  At each segment the four one-sided gradients
``(h_s - h_a, h_s - h_b)``, ``a`` its west or east neighbour and ``b`` its south or north
one, each have length at most gamma.  Exact for a plane of any tilt and azimuth (each
one-sided gradient of a plane is its gradient), mirror-symmetric in both lattice axes (no
upwind bias, the lesson of the 3-D solver's octants), and it bounds every neighbouring
difference by gamma (a cliff relaxes to slope gamma column by column).  Written as
``c = (|g|^2 - gamma^2) / (2 gamma) <= 0`` each constraint is a smooth convex quadratic
whose gradient at the bound is that of ``|g|``.  A missing neighbour (a wall) drops that
difference.

**The method.**  The diagonally preconditioned primal-dual method of Chambolle and Pock
(Pock & Chambolle 2011 steps): the dual variables are the fluxes down each quadrant's two
differences (a shrink onto the slope bound), the primal step is each segment's exact
proximal step of ``F_s`` (a monotone piecewise-linear equation), both warm-started from
the previous step, whose flowing set and fluxes change little.  Why not Newton: a
semismooth Newton method on an augmented Lagrangian of the same constraints was built
and measured here first; on a plane at the angle of repose the four quadrant constraints
of a segment are all at their bound together (the problem is degenerate), and segments
that are full or empty have no curvature of their own, so its active set switched
between iterations and it stalled at a residual of 1e-3 to 1e-2 in the sphere (it
converged in the drum, ~20 iterations a step).  The first-order method is indifferent
to both.

**Stopping** on measured optimality in cell units: the mass balance ``F_s'(h_s) + (K^T y)_s``
of every segment the surface crosses (cell volumes, ``tol_mass``) and the slope excess
``|g| - gamma`` (cells per cell, ``tol_slope``).  The flux ``y`` of a quadrant moves
``|y|`` cell volumes one cell sideways, so its work of friction is ``gamma |y|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

#: quadrants of a segment's neighbours: (west or east, south or north) as indices into nbr[s, :]
QUADRANTS = ((0, 2), (0, 3), (1, 2), (1, 3))


@dataclass
class HeightResult:
    """What a solve of the heights returns (in cell units)."""

    h: np.ndarray
    flux: np.ndarray  # (S, 4, 2) dual variables: the flux down each quadrant's two differences
    iterations: int
    stationarity: float  # largest |gradient of the Lagrangian|, cell volumes
    slope_excess: float  # largest |g| - gamma over the constraints, cells per cell
    converged: bool


@numba.njit(cache=True)
def excess(h, ptr, lo, width, vol, fill, value, grad, curv):
    """Per segment: ``F_s(h_s)`` (value), ``V_s(h_s) - m_s`` (grad) and the cross-section ``V_s'(h_s)`` (curv)."""
    for s in range(h.shape[0]):
        f = 0.0
        g = 0.0
        d = 0.0
        for k in range(ptr[s], ptr[s + 1]):
            w = width[k]
            x = (h[s] - lo[k]) / w
            if x <= 0.0:
                r = 0.0
                c = 0.0
            elif x >= 1.0:
                r = x - 0.5
                c = 1.0
            else:
                r = 0.5 * x * x
                c = x
                d += vol[k] / w
            f += vol[k] * w * r - fill[k] * h[s]
            g += vol[k] * c - fill[k]
        value[s] = f
        grad[s] = g
        curv[s] = d
    return value.sum()


@numba.njit(cache=True)
def settle(ptr, lo, width, vol, fill, s, h0):
    """The height segment ``s``'s own material reaches: a zero of ``V_s(h) - m_s`` (nearest ``h0`` if an interval).

    Bisection on the breakpoints then exact on the linear piece.
    """
    m = 0.0
    bottom = math.inf
    top = -math.inf
    for k in range(ptr[s], ptr[s + 1]):
        m += fill[k]
        bottom = min(bottom, lo[k])
        top = max(top, lo[k] + width[k])
    if ptr[s + 1] == ptr[s]:
        return h0
    total = 0.0
    for k in range(ptr[s], ptr[s + 1]):
        total += vol[k]
    if m <= 0.0:
        return min(h0, bottom)
    if m >= total:
        return max(h0, top)
    a = bottom
    b = top
    for _ in range(200):
        mid = 0.5 * (a + b)
        v = 0.0
        d = 0.0
        for k in range(ptr[s], ptr[s + 1]):
            x = (mid - lo[k]) / width[k]
            if x >= 1.0:
                v += vol[k]
            elif x > 0.0:
                v += vol[k] * x
                d += vol[k] / width[k]
        e = v - m
        if d > 0.0:
            guess = mid - e / d
            # the linear piece around mid holds the zero when guess stays within it
            ok = True
            for k in range(ptr[s], ptr[s + 1]):
                for bp in (lo[k], lo[k] + width[k]):
                    if (mid < bp < guess) or (guess < bp < mid):
                        ok = False
            if ok and a <= guess <= b:
                return guess
        if e > 0.0:
            b = mid
        elif e < 0.0:
            a = mid
        else:
            return mid
        if b - a < 1e-14:
            break
    return 0.5 * (a + b)


# -- a first-order method: diagonally preconditioned primal-dual (Chambolle-Pock) ----------


@numba.njit(cache=True)
def _prox_segment(ptr, lo, width, vol, fill, s, z, tau, h0):
    """The height ``x`` with ``tau (V_s(x) - m_s) + x = z``: the proximal step of ``F_s`` (exact, by Newton on pieces)."""
    x = h0
    for _ in range(60):
        v = 0.0
        d = 0.0
        for k in range(ptr[s], ptr[s + 1]):
            u = (x - lo[k]) / width[k]
            if u >= 1.0:
                v += vol[k] - fill[k]
            elif u > 0.0:
                v += vol[k] * u - fill[k]
                d += vol[k] / width[k]
            else:
                v -= fill[k]
        r = tau * v + x - z
        if abs(r) <= 1e-15 * (1.0 + abs(z)):
            return x
        x_new = x - r / (tau * d + 1.0)
        if x_new == x:
            return x
        x = x_new
    return x


#: over-relaxation of the primal-dual iterates (1 is the plain method; below 2): 1.8 took half the
#: iterations of the plain method on a flowing step of the pyramid at 60 columns (1450 against 2750 at 1.9)
RELAXATION = 1.8


@numba.njit(cache=True)
def _transpose(y, nbr, kty):
    """``K^T y``: the net flux out of every segment."""
    for s in range(kty.shape[0]):
        kty[s] = 0.0
    for s in range(kty.shape[0]):
        for q in range(4):
            ia = nbr[s, 0] if q < 2 else nbr[s, 1]
            ib = nbr[s, 2] if q % 2 == 0 else nbr[s, 3]
            if ia >= 0:
                kty[s] += y[s, q, 0]
                kty[ia] -= y[s, q, 0]
            if ib >= 0:
                kty[s] += y[s, q, 1]
                kty[ib] -= y[s, q, 1]


@numba.njit(cache=True)
def primal_dual(h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass, tol_slope, max_iterations, check_every, out):
    """Chambolle-Pock on ``min sum F_s(h_s) + indicator(|K_q h| <= gamma)`` with Pock-Chambolle diagonal steps.

    ``y`` (S, 4, 2) holds the dual variables of the four quadrant gradients; they are the
    flux of material down each difference.  Stops when the slope excess and the
    stationarity of ``F'(h) + K^T y`` are within the tolerances.  ``out`` receives
    (iterations, stationarity, slope excess, converged).
    """
    S = h.shape[0]
    # row sums of |K|: each quadrant row is (e_s - e_a) (2 entries, or 1 where the neighbour is missing)
    tau = np.zeros(S)
    for s in range(S):
        for q in range(4):
            ia = nbr[s, 0] if q < 2 else nbr[s, 1]
            ib = nbr[s, 2] if q % 2 == 0 else nbr[s, 3]
            tau[s] += 2.0
            if ia >= 0:
                tau[ia] += 1.0
            if ib >= 0:
                tau[ib] += 1.0
    for s in range(S):
        tau[s] = 1.0 / tau[s]
    sigma = 0.5
    kty = np.zeros(S)
    trial = np.zeros(S)  # the primal step before relaxation
    extrapolated = np.zeros(S)
    stationarity = math.inf
    excess_max = math.inf
    it = 0
    converged = False
    _transpose(y, nbr, kty)
    while it < max_iterations:
        # primal step: the prox of tau F at h - tau K^T y, and its extrapolation 2 trial - h
        for s in range(S):
            trial[s] = _prox_segment(ptr, lo, width, vol, fill, s, h[s] - tau[s] * kty[s], tau[s], h[s])
            extrapolated[s] = 2.0 * trial[s] - h[s]
        # dual step: y <- prox of sigma g* at y + sigma K (extrapolated) (g* = gamma |.|: shrink each
        # 2-vector), over-relaxed, as is the primal step
        for s in range(S):
            for q in range(4):
                ia = nbr[s, 0] if q < 2 else nbr[s, 1]
                ib = nbr[s, 2] if q % 2 == 0 else nbr[s, 3]
                gx = extrapolated[s] - extrapolated[ia] if ia >= 0 else 0.0
                gy = extrapolated[s] - extrapolated[ib] if ib >= 0 else 0.0
                vx = y[s, q, 0] + sigma * gx
                vy = y[s, q, 1] + sigma * gy
                nrm = math.sqrt(vx * vx + vy * vy)
                shrink = 0.0 if nrm <= sigma * gamma else 1.0 - sigma * gamma / nrm
                vx = y[s, q, 0] + RELAXATION * (vx * shrink - y[s, q, 0])
                vy = y[s, q, 1] + RELAXATION * (vy * shrink - y[s, q, 1])
                # flush tiny values to zero: denormals slow the loop down tenfold (PHYSICS.md section 2)
                y[s, q, 0] = vx if abs(vx) >= 1e-300 else 0.0
                y[s, q, 1] = vy if abs(vy) >= 1e-300 else 0.0
        for s in range(S):
            h[s] += RELAXATION * (trial[s] - h[s])
        _transpose(y, nbr, kty)
        it += 1
        if it % check_every == 0 or it == max_iterations:
            stationarity = 0.0
            for s in range(S):
                v = 0.0
                section = 0.0
                for k in range(ptr[s], ptr[s + 1]):
                    u = (h[s] - lo[k]) / width[k]
                    if 0.0 < u < 1.0:
                        section += vol[k]
                    u = 0.0 if u <= 0.0 else (1.0 if u >= 1.0 else u)
                    v += vol[k] * u - fill[k]
                # the mass balance where the surface crosses the segment; a full or an empty segment's
                # height does not enter the fill, and what its balance lacks the pocket repair puts back
                if section > 0.0:
                    stationarity = max(stationarity, abs(v + kty[s]))
            excess_max = 0.0
            for s in range(S):
                for q in range(4):
                    ia = nbr[s, 0] if q < 2 else nbr[s, 1]
                    ib = nbr[s, 2] if q % 2 == 0 else nbr[s, 3]
                    gx = h[s] - h[ia] if ia >= 0 else 0.0
                    gy = h[s] - h[ib] if ib >= 0 else 0.0
                    excess_max = max(excess_max, math.sqrt(gx * gx + gy * gy) - gamma)
            if stationarity <= tol_mass and excess_max <= tol_slope:
                converged = True
                break
    out[0] = it
    out[1] = stationarity
    out[2] = max(excess_max, 0.0)
    out[3] = 1.0 if converged else 0.0
