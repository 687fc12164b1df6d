"""The reduced form's heights: one free-surface height per column segment, projected onto slopes of at most gamma.

The dual of the paper's Eq. 14 (Elperin & Vikhansky, Physica A 303 (2002)) on the vertical
segments of the container (``docs/physics.md``, section "The reduced form (solver
newton)").  For segments ``s`` with the volume ``V_s(h)`` their window holds below height
``h`` (nondecreasing, piecewise linear: each window cell's open volume spread over its
height interval) and the material ``m_s`` they hold, a step is

    minimise  sum_s F_s(h_s),   F_s(h) = integral of (V_s(h) - m_s) dh,
    subject to  |grad h| <= gamma  at every segment,

``F_s`` convex and continued linearly beyond the segment (a full or an empty segment).
The stationarity condition ``V_s(h_s) - m_s = (what the slope bound moves)`` is the mass
balance of the step: the bound is invariant under adding a constant to ``h``, so the
optimum keeps every pocket's material by itself.  All lengths are in cells, volumes in
cell volumes.

**The slope bound, discretised.**  At each segment the four one-sided gradients
``(h_s - h_a, h_s - h_b)``, ``a`` its west or east neighbour and ``b`` its south or north
one, each have length at most gamma.  Exact for a plane of any tilt and azimuth (each
one-sided gradient of a plane is its gradient), mirror-symmetric in both lattice axes (no
upwind bias, the lesson of the 3-D solver's octants), and it bounds every neighbouring
difference by gamma (a cliff relaxes to slope gamma column by column).  Each constraint
is the second-order cone ``(gamma, g) in Q3``, linear in ``h``.  A missing neighbour (a
wall) drops that difference.

**The method.**  A primal-dual interior-point method on these cones (Nesterov-Todd
scaling, Mehrotra's predictor-corrector, as in CVXOPT and ECOS): each iteration factors
one S x S matrix, a weighted 9-point Laplacian on the lattice of segments, by a Cholesky
of its band in tiles of 8 x 8 (``band_cholesky``).  An interior-point method because the
problem is degenerate at the angle of repose: on a plane at that slope the four quadrant
constraints of a segment are all at their bound together, and full or empty segments
have no curvature of their own, which makes the active set of a (semismooth) Newton
method on an augmented Lagrangian switch between iterations and stall; Newton's method
on the barrier problem minds neither.  Its iteration count does not grow with the grid
(a first-order method's does), and it ends on a certified optimum of heights and fluxes,
not on feasibility alone.  The kinks of ``F_s'`` (a cell filling up or emptying) are
rounded over a width that shrinks with the iteration (``_smooth_clip``).  The methods
measured against it are in ``docs/numerics-details.md`` (section "Design history").

**Stopping** on measured optimality in cell units (``measure``): the mass balance
``F_s'(h_s) + (K^T y)_s`` of every segment, full and empty ones too (cell volumes,
``tol_mass``), the slope excess ``|g| - gamma`` (cells per cell, ``tol_slope``) and the
friction gap ``gamma |y| - y . g`` (``tol_mass * tol_slope``).  The flux ``y`` of a
quadrant moves ``|y|`` cell volumes one cell sideways, so its work of friction is
``gamma |y|``; the gap is the work it does beyond the potential energy it releases,
zero where material runs down a slope of gamma.  The test runs on every iterate, in the
passes that linearise the problem there (``_linearise``), and a solve that runs out of
iterations hands on the best iterate it met.

**Safeguards for thin layers and narrow containers** (each from a solve that stalled
without it): a segment no constraint reaches is settled on its own before the iteration
(``settle``); no height moves more than ``MAX_MOVE`` cells in one iteration, so a pocket
whose heights have all left their windows' cells (its Newton matrix then the
regularisation alone along the pocket's constant mode) cannot be thrown far away; and
the Newton matrix's diagonal carries ``REGULARISATION`` (a proximal term on the
direction, not on the problem), so that an empty segment with a small residual does not
ask for a huge step that holds every other height still.  The balance of full and empty
segments is measured too: measured only where the surface crosses, a pocket whose
heights had all left their windows would pass with material made up.  When no iterate
has improved on the best for ``STALL`` iterations the step is halved (to 1/16, in turn):
a height sitting in a gap of its segment's cross-section (its cells' unit intervals need
not meet, as in a long thin box) otherwise cycles across the gap's kinks for good.  And a
height in such a gap whose balance is off by more than ``tol_mass`` gets, in the Newton
matrix only, the curvature whose step would carry it to the gap's edge its residual
points to (``_linearise``), so that it leaves the gap there instead of jumping across it
(with the cell's own, near-zero cross-section it would crawl, a residual's worth of
height an iteration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .band_cholesky import TILE, band_cholesky, band_solve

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
    friction_gap: float = 0.0  # largest gamma |y| - y . g over the quadrants, cell volumes times cells per cell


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

    Between empty and full, ``height_of`` of the segment's own material.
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
    return height_of(ptr, lo, width, vol, s, m)


@numba.njit(cache=True)
def height_of(ptr, lo, width, vol, s, target):
    """A height where segment ``s``'s window holds ``target`` below it (``V_s(h) = target``, 0 < target < total).

    Bisection on the breakpoints, then exact on the linear piece; ``V_s`` is
    nondecreasing, so ``V_s >= target`` above the height returned and ``<= target`` below.
    """
    a = math.inf
    b = -math.inf
    for k in range(ptr[s], ptr[s + 1]):
        a = min(a, lo[k])
        b = max(b, lo[k] + width[k])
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
        e = v - target
        if d > 0.0:
            guess = mid - e / d
            ok = a <= guess <= b
            for k in range(ptr[s], ptr[s + 1]):
                for bp in (lo[k], lo[k] + width[k]):
                    if (mid < bp < guess) or (guess < bp < mid):
                        ok = False
            if ok:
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


@numba.njit(cache=True)
def settled_heights(ptr, lo, width, vol, fill, segments, h):
    """``settle`` of each of ``segments`` (from its height in ``h``), as an array."""
    out = np.empty(segments.shape[0])
    for i in range(segments.shape[0]):
        out[i] = settle(ptr, lo, width, vol, fill, segments[i], h[segments[i]])
    return out


@numba.njit(cache=True)
def rest_heights(ptr, lo, width, vol, fill, nbr, gamma, tau, h, sweeps):
    """Heights within ``tau`` of every segment's own material and no steeper than gamma, if some are found.

    Segment ``s`` may stand anywhere in ``[lo_s, hi_s]``, where its window holds between
    ``m_s - tau`` and ``m_s + tau`` below it (a full segment anywhere above, an empty one
    anywhere below: its ``F_s'`` is zero there).  ``h`` holds a guess on entry; it starts
    each segment at its own settled height (``settle``), one whose range is open above or
    below (full or empty, to within ``tau``) at the guess clipped to its range, then
    Gauss-Seidel sweeps (``_level``) set each height to the mean, clipped to its range, of
    the midpoints of its neighbours along each lattice axis that has both (else of the
    neighbour there is), which a plane keeps, until no quadrant is steeper than ``gamma``
    or after ``sweeps`` sweeps.  Returns the steepest quadrant (``steepest``) of the
    heights left in ``h``.
    """
    S = h.shape[0]
    hlo = np.empty(S)
    hhi = np.empty(S)
    for s in range(S):
        m = 0.0
        total = 0.0
        for k in range(ptr[s], ptr[s + 1]):
            m += fill[k]
            total += vol[k]
        hlo[s] = -math.inf if m - tau <= 0.0 else height_of(ptr, lo, width, vol, s, m - tau)
        hhi[s] = math.inf if m + tau >= total else height_of(ptr, lo, width, vol, s, m + tau)
        if hlo[s] > -math.inf and hhi[s] < math.inf:
            h[s] = settle(ptr, lo, width, vol, fill, s, h[s])
        h[s] = min(max(h[s], hlo[s]), hhi[s])
    steep = steepest(h, nbr)
    every = np.ones(S, np.bool_)
    for _ in range(sweeps):
        if steep <= gamma:
            break
        _level(h, nbr, hlo, hhi, every)
        steep = steepest(h, nbr)
    return steep


@numba.njit(cache=True)
def _level(h, nbr, hlo, hhi, which):
    """A Gauss-Seidel sweep over the segments ``which``: each height to the mean, clipped to ``[hlo, hhi]``, of the
    midpoints of its neighbours along each lattice axis that has both (else of the neighbour there is)."""
    for s in range(h.shape[0]):
        if not which[s]:
            continue
        total = 0.0
        count = 0
        for axis in range(2):
            a = nbr[s, 2 * axis]
            b = nbr[s, 2 * axis + 1]
            if a >= 0 and b >= 0:
                total += 0.5 * (h[a] + h[b])
                count += 1
            elif a >= 0:
                total += h[a]
                count += 1
            elif b >= 0:
                total += h[b]
                count += 1
        if count > 0:
            h[s] = min(max(total / count, hlo[s]), hhi[s])


@numba.njit(cache=True)
def level_new(ptr, vol, fill, nbr, h, new, sweeps):
    """Heights for the full and empty segments among ``new`` (no warm start of their own), after their neighbours'.

    ``h`` holds ``settle``'s heights for them (a full segment at its top, an empty one at
    its bottom), which can lie tens of cells from their neighbours' surface; any height
    above the top (below the bottom) is as settled, so ``sweeps`` sweeps of ``_level``
    move them to their neighbours' level within that range.  The interior-point method
    started from such slopes took two or three short steps first.
    """
    S = h.shape[0]
    hlo = np.full(S, -math.inf)
    hhi = np.full(S, math.inf)
    which = np.zeros(S, np.bool_)
    for s in range(S):
        if not new[s] or ptr[s + 1] == ptr[s]:
            continue
        m = 0.0
        total = 0.0
        for k in range(ptr[s], ptr[s + 1]):
            m += fill[k]
            total += vol[k]
        if m >= total:
            hlo[s] = h[s]
            which[s] = True
        elif m <= 0.0:
            hhi[s] = h[s]
            which[s] = True
    if which.any():
        for _ in range(sweeps):
            _level(h, nbr, hlo, hhi, which)


@numba.njit(cache=True)
def steepest(h, nbr):
    """The largest length of the one-sided gradients ``(h_s - h_a, h_s - h_b)`` of the slope bound (0: none)."""
    top = 0.0
    for s in range(h.shape[0]):
        for q in range(4):
            a = nbr[s, 0] if q < 2 else nbr[s, 1]
            b = nbr[s, 2] if q % 2 == 0 else nbr[s, 3]
            ux = h[s] - h[a] if a >= 0 else 0.0
            uy = h[s] - h[b] if b >= 0 else 0.0
            top = max(top, ux * ux + uy * uy)
    return math.sqrt(top)


# -- the method: a primal-dual interior-point method on second-order cones -----------------
#
# Each constraint j (a segment's quadrant with at least one neighbour) is the cone
# (gamma, g_j) in Q3, g_j = G_j h = (h_s - h_a, h_s - h_b) (a missing neighbour's row is
# zero), with the slack s_j = (gamma, g_j) and the dual z_j = (|flux|, -flux) in Q3.  Each
# iteration is a Mehrotra predictor-corrector step (Nesterov-Todd scaling W_j, as in
# CVXOPT and ECOS) on
#
#     F'(h) - sum_j G_j^T z_j1 = 0,   s_j = (gamma, G_j h),   s_j o z_j = mu e,
#
# reduced to an S x S system (F'' + sum_j G_j^T [W_j^-2]_11 G_j) dh = rhs: a weighted 9-point
# Laplacian on the lattice of segments, factored by a Cholesky of its band in tiles of
# 8 x 8.  Slopes stay linear in h, so a step never overshoots them (the smooth constraints
# c_j = (|g|^2 - gamma^2) / (2 gamma) <= 0 see no slope where g = 0, and a Newton step from a
# flat start on them jumps to slopes far beyond gamma and stalls).

#: the floating-point licences of the per-cone kernels: reassociation, reciprocals, contraction to FMA, fast
#: library functions, but not the assumption of no NaN or infinity (the guards must stay)
FAST = {"nsz", "arcp", "contract", "afn", "reassoc"}
#: the start of a solve: each cone's slack START gamma beyond the steeper of gamma and its warm slope, each dual
#: (START + |flux|, -flux) from the warm flux
START = 0.03
#: a warm start (the cones a solve with the same constraints ended on) whose first affine step is shorter than this is
#: recentred: its slacks and duals moved ``RECENTRE * START`` along their cones' axes (see ``interior_point``)
RECENTRE_BELOW = 0.2
#: how far such a warm start is moved, in units of ``START``: a tenth of a fresh start's margin, enough to lengthen the
#: steps, little enough to keep what the warm cones know (moved as far as a fresh start, some solves stalled as a
#: fresh start does)
RECENTRE = 0.1
#: the fraction of the way to the cones' boundaries an iteration may go
TO_BOUNDARY = 0.99
#: the width of the rounding of F's kinks, relative to the square root of the mean complementarity
SMOOTHING = 1.0
#: the weight of the diagonal added to the Newton matrix: keeps a pocket without a crossed segment definite and a
#: lone empty segment's step finite (at 1e-9 the empty segments of a thin drum asked for steps of 1e6 cells)
REGULARISATION = 1e-6
#: below this curvature a height inside its window's span is in a gap between the cells (see ``_linearise``)
GAP_CURVATURE = 1e-6
#: the most a height moves in one iteration, cells (see ``interior_point``)
MAX_MOVE = 4.0
#: iterations without a better iterate after which the steps are damped
STALL = 8


@numba.njit(cache=True)
def _constraints(nbr):
    """The quadrant constraints with at least one neighbour.

    Returns (segment, west or east neighbour, south or north neighbour (-1: none), quadrant) per constraint.
    """
    S = nbr.shape[0]
    m = 0
    for s in range(S):
        for q in range(4):
            if nbr[s, 0 if q < 2 else 1] >= 0 or nbr[s, 2 if q % 2 == 0 else 3] >= 0:
                m += 1
    js = np.empty(m, np.int64)
    ja = np.empty(m, np.int64)
    jb = np.empty(m, np.int64)
    jq = np.empty(m, np.int64)
    j = 0
    for s in range(S):
        for q in range(4):
            a = nbr[s, 0 if q < 2 else 1]
            b = nbr[s, 2 if q % 2 == 0 else 3]
            if a >= 0 or b >= 0:
                js[j] = s
                ja[j] = a
                jb[j] = b
                jq[j] = q
                j += 1
    return js, ja, jb, jq


@numba.njit(cache=True)
def _counting_pass(order, key, size):
    """``order`` stably sorted by ``key[order]`` (integers in [0, size)): one counting-sort pass."""
    count = np.zeros(size + 1, np.int64)
    for i in range(order.shape[0]):
        count[key[order[i]] + 1] += 1
    for k in range(size):
        count[k + 1] += count[k]
    out = np.empty_like(order)
    for i in range(order.shape[0]):
        k = key[order[i]]
        out[count[k]] = order[i]
        count[k] += 1
    return out


@numba.njit(cache=True)
def _stable_order(comp, major, minor, ncomp, span):
    """The indices sorted by (comp, major, minor), ties in index order: the stable argsort of
    ``(comp * span + major) * span + minor``, by three counting-sort passes (a numba-compiled ``np.argsort`` costs more
    than a second of compile time)."""
    order = np.arange(comp.shape[0])
    order = _counting_pass(order, minor, span)
    order = _counting_pass(order, major, span)
    return _counting_pass(order, comp, ncomp)


@numba.njit(cache=True)
def _lattice_order(nbr, js, ja, jb):
    """Positions of the segments in rows of the lattice, along whichever axis gives the narrower band.

    The lattice coordinates come from the neighbours (a breadth-first walk, each pocket of
    connected segments after the other).  Returns (position of each segment, the band's
    width in tiles).  Rows along the shorter axis: the band is then about one lattice row
    wide, where the segments' own order can make it as wide as the matrix.
    """
    S = nbr.shape[0]
    x = np.zeros(S, np.int64)
    y = np.zeros(S, np.int64)
    comp = np.full(S, -1, np.int64)
    queue = np.empty(S, np.int64)
    nc = 0
    for s0 in range(S):
        if comp[s0] >= 0:
            continue
        comp[s0] = nc
        head = 0
        tail = 1
        queue[0] = s0
        while head < tail:
            s = queue[head]
            head += 1
            for d in range(4):
                t = nbr[s, d]
                if t >= 0 and comp[t] < 0:
                    comp[t] = nc
                    x[t] = x[s] + (-1 if d == 0 else (1 if d == 1 else 0))
                    y[t] = y[s] + (-1 if d == 2 else (1 if d == 3 else 0))
                    queue[tail] = t
                    tail += 1
        nc += 1
    x -= x.min()
    y -= y.min()
    span = max(x.max(), y.max()) + 1
    best = np.arange(S)
    best_width = S
    pos = np.empty(S, np.int64)
    for major in range(2):
        order = _stable_order(comp, y if major == 0 else x, x if major == 0 else y, nc, span)
        for i in range(S):
            pos[order[i]] = i
        width = 0
        for j in range(js.shape[0]):
            ps = pos[js[j]]
            pa = pos[ja[j]] if ja[j] >= 0 else ps
            pb = pos[jb[j]] if jb[j] >= 0 else ps
            width = max(width, abs(ps // TILE - pa // TILE), abs(ps // TILE - pb // TILE), abs(pa // TILE - pb // TILE))
        if width < best_width:
            best_width = width
            for i in range(S):
                best[i] = pos[i]
    return best, best_width


@numba.njit(cache=True)
def _envelope(pos, js, ja, jb, NB):
    """The first tile column of every tile row of the Newton matrix (its envelope, which the Cholesky factor keeps).

    Every pair of a constraint's segments is an entry: (s, a), (s, b) and (a, b).
    """
    first = np.arange(NB)
    for j in range(js.shape[0]):
        ps = pos[js[j]]
        pa = pos[ja[j]] if ja[j] >= 0 else ps
        pb = pos[jb[j]] if jb[j] >= 0 else ps
        for p, q in ((ps, pa), (ps, pb), (pa, pb)):
            hi = max(p, q) // TILE
            first[hi] = min(first[hi], min(p, q) // TILE)
    return first


@numba.njit(cache=True, fastmath=FAST)
def _smooth_clip(u, eps):
    """``clip(u, 0, 1)`` with its kinks rounded over ``|u| < eps`` and ``|u - 1| < eps`` (quadratics), and its slope.

    ``F_s'`` sums ``vol clip(u, 0, 1)`` over the window cells; its kinks (a cell filling up
    or emptying) made Newton's steps cycle between the two sides of a kink (no convergence
    in 100 iterations from some starts).  Rounded over a width that shrinks with the
    iteration's ``mu`` they do not: ``eps = max(sqrt(mu), 2 tol_mass)``, which moves a cell's
    fill by at most ``vol eps / 4``, half the mass tolerance (the floor also saves the
    final solves an iteration or so: the kinks need not be resolved below the tolerance).
    """
    if u <= -eps:
        return 0.0, 0.0
    if u >= 1.0 + eps:
        return 1.0, 0.0
    if u < eps:
        return (u + eps) * (u + eps) / (4.0 * eps), (u + eps) / (2.0 * eps)
    if u > 1.0 - eps:
        return 1.0 - (1.0 + eps - u) * (1.0 + eps - u) / (4.0 * eps), (1.0 + eps - u) / (2.0 * eps)
    return u, 1.0


@numba.njit(cache=True)
def _flat(P, ncols, p, q):
    """Where entry (p, q) of the symmetric matrix stored by rows of its band lies in the flat ``L`` (its lower part:
    row p from column ``(p // TILE - P) * TILE`` on)."""
    if p < q:
        p, q = q, p
    return p * ncols + q - (p // TILE - P) * TILE


@numba.njit(cache=True)
def _entries(pos, js, ja, jb, P, ncols, n):
    """The flat places in ``L`` of every entry the assembly adds to, computed once a solve.

    Per constraint (ss, aa, bb, sa, sb, ab), -1 where a neighbour is missing; and the
    diagonal of each of the ``n`` rows (the segments at their positions, then the padding).
    """
    m = js.shape[0]
    ent = np.full((m, 6), -1, np.int64)
    for j in range(m):
        ps = pos[js[j]]
        ent[j, 0] = _flat(P, ncols, ps, ps)
        if ja[j] >= 0:
            pa = pos[ja[j]]
            ent[j, 1] = _flat(P, ncols, pa, pa)
            ent[j, 3] = _flat(P, ncols, ps, pa)
        if jb[j] >= 0:
            pb = pos[jb[j]]
            ent[j, 2] = _flat(P, ncols, pb, pb)
            ent[j, 4] = _flat(P, ncols, ps, pb)
            if ja[j] >= 0:
                ent[j, 5] = _flat(P, ncols, pos[ja[j]], pb)
    diag = np.empty(n, np.int64)
    for i in range(n):
        diag[i] = _flat(P, ncols, i, i)
    return ent, diag


@numba.njit(cache=True, fastmath=FAST)
def _linearise(h, s, z, js, ja, jb, jq, pos, ptr, lo, width, vol, fill, gamma, eps, curv, rd, rp, vr, sc, lam, Lf,
               ent, diag, bridge_above, y, kty):
    """Everything a Newton step needs at (h, s, z), and the stopping test there, in one pass over the cones and one
    over the segments.

    The residuals ``rd = F'(h) - sum G^T z_1`` (F's kinks rounded over ``eps``; ``F''`` in
    curv) and ``rp = s - (gamma, G h)``; each cone's Nesterov-Todd scaling ``sc = (w, eta)``
    (``W = eta [[w0, w1^T], [w1, I + w1 w1^T / (1 + w0)]]``, w0^2 - |w1|^2 = 1) and
    ``lam = W z``; the Newton matrix ``F'' + sum G^T [W^-2]_11 G`` into ``L``, where
    ``[W^-2]_11 = (I + 2 w1 w1^T) / eta^2``, at the flat places ``ent`` and ``diag``
    (``_entries``); ``vr = W^-1 rp``, which both of the iteration's directions use.

    The stopping test rides along: the flux of every constraint into ``y`` (``-z_1``
    where its cone is active, else zero, as ``_flux``; ``y``'s quadrants without a
    constraint must hold zeros) and ``measure``'s mass balance, slope excess and friction
    gap of (h, y), ``kty`` (S) its scratch: the same quantities, measured in these two
    passes rather than in three more.  Returns (the mean of s . z, mass balance, slope
    excess, friction gap), the last three infinite if any height or flux is not finite.
    """
    for i in range(Lf.shape[0]):
        Lf[i] = 0.0
    S = h.shape[0]
    for i in range(S):
        rd[i] = 0.0
        kty[i] = 0.0
    finite = True
    top = 0.0
    gap = 0.0
    mu = 0.0
    for j in range(js.shape[0]):
        t = js[j]
        a = ja[j]
        b = jb[j]
        ux = h[t] - h[a] if a >= 0 else 0.0
        uy = h[t] - h[b] if b >= 0 else 0.0
        s0 = s[j, 0]
        s1 = s[j, 1]
        s2 = s[j, 2]
        z0 = z[j, 0]
        z1 = z[j, 1]
        z2 = z[j, 2]
        # the stopping test's flux (-z_1 where the cone is active) and its share of the measures
        active = z0 > s0 - math.sqrt(s1 * s1 + s2 * s2)
        y0 = -z1 if active else 0.0
        y1 = -z2 if active else 0.0
        y[t, jq[j], 0] = y0
        y[t, jq[j], 1] = y1
        finite = finite and math.isfinite(y0) and math.isfinite(y1)
        cx = y0 if a >= 0 else 0.0
        cy = y1 if b >= 0 else 0.0
        kty[t] += cx + cy
        if a >= 0:
            kty[a] -= cx
        if b >= 0:
            kty[b] -= cy
        top = max(top, math.sqrt(ux * ux + uy * uy) - gamma)
        gap = max(gap, gamma * math.sqrt(cx * cx + cy * cy) - (cx * ux + cy * uy))
        # the residuals, the scaling and the cone's share of the Newton matrix
        rp[j, 0] = s0 - gamma
        rp[j, 1] = s1 - ux
        rp[j, 2] = s2 - uy
        fx = -z1 if a >= 0 else 0.0
        fy = -z2 if b >= 0 else 0.0
        rd[t] += fx + fy
        if a >= 0:
            rd[a] -= fx
        if b >= 0:
            rd[b] -= fy
        mu += s0 * z0 + s1 * z1 + s2 * z2
        # the scaling point w of s / |s| and z / |z| (|x| = sqrt(x0^2 - x1^2 - x2^2))
        sn = math.sqrt(max(s0 * s0 - s1 * s1 - s2 * s2, 1e-300))
        zn = math.sqrt(max(z0 * z0 - z1 * z1 - z2 * z2, 1e-300))
        isn = 1.0 / sn
        izn = 1.0 / zn
        q = math.sqrt(max(0.5 * (1.0 + (s0 * z0 + s1 * z1 + s2 * z2) * isn * izn), 1e-300))
        h2q = 0.5 / q
        w0 = (s0 * isn + z0 * izn) * h2q
        w1 = (s1 * isn - z1 * izn) * h2q
        w2 = (s2 * isn - z2 * izn) * h2q
        sc[j, 0] = w0
        sc[j, 1] = w1
        sc[j, 2] = w2
        sc[j, 3] = math.sqrt(sn * izn)  # eta
        sc[j, 4] = 1.0 / (1.0 + w0)
        sc[j, 5] = math.sqrt(zn * isn)  # 1 / eta
        lam[j, 0], lam[j, 1], lam[j, 2] = _w_times(sc, j, z0, z1, z2)
        vr[j, 0], vr[j, 1], vr[j, 2] = _winv_times(sc, j, rp[j, 0], rp[j, 1], rp[j, 2])
        e2 = zn * isn  # 1 / eta^2
        mxx = (1.0 + 2.0 * w1 * w1) * e2 if a >= 0 else 0.0
        myy = (1.0 + 2.0 * w2 * w2) * e2 if b >= 0 else 0.0
        mxy = 2.0 * w1 * w2 * e2 if (a >= 0 and b >= 0) else 0.0
        Lf[ent[j, 0]] += mxx + 2.0 * mxy + myy
        if a >= 0:
            Lf[ent[j, 1]] += mxx
            Lf[ent[j, 3]] -= mxx + mxy
        if b >= 0:
            Lf[ent[j, 2]] += myy
            Lf[ent[j, 4]] -= mxy + myy
        if a >= 0 and b >= 0:
            Lf[ent[j, 5]] += mxy
    stat = 0.0
    for i in range(S):
        finite = finite and math.isfinite(h[i])
        g = 0.0
        d = 0.0
        balance = 0.0  # the stopping test's V_s(h) - m_s, the kinks not rounded
        span_lo = math.inf
        span_hi = -math.inf
        below = -math.inf  # the nearest kink below h (a cell's top) and above it (a cell's bottom)
        above = math.inf
        for k in range(ptr[i], ptr[i + 1]):
            x = (h[i] - lo[k]) / width[k]
            v, dv = _smooth_clip(x, eps)
            g += vol[k] * v - fill[k]
            d += vol[k] / width[k] * dv
            balance += vol[k] * (0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x)) - fill[k]
            span_lo = min(span_lo, lo[k])
            span_hi = max(span_hi, lo[k] + width[k])
            if below < lo[k] + width[k] <= h[i]:
                below = lo[k] + width[k]
            if h[i] <= lo[k] < above:
                above = lo[k]
        curv[i] = d
        rd[i] += g
        stat = max(stat, abs(balance + kty[i]))
        if d < GAP_CURVATURE and abs(g) > bridge_above and span_lo < h[i] < span_hi:
            # h sits in a gap between its window's cells (their unit intervals need not meet), where F_s is flat:
            # the Newton matrix takes the curvature whose step alone would carry h across the gap to the kink its
            # residual points to (just past it, into the rounding), so that h leaves the gap there instead of
            # jumping across it or crawling (g, the residual without the flux, is F_s' itself)
            reach = (h[i] - below if g > 0.0 else above - h[i]) + eps
            d = max(d, abs(g) / reach)
        Lf[diag[pos[i]]] += d + REGULARISATION
    for i in range(S, diag.shape[0]):
        Lf[diag[i]] += 1.0  # the padding of the last tile
    mu /= max(js.shape[0], 1)
    if not finite:
        return mu, math.inf, math.inf, math.inf
    return mu, stat, max(top, 0.0), gap


@numba.njit(cache=True, fastmath=FAST)
def _cone_step(x0, x1, x2, d0, d1, d2, bound):
    """The largest t in [0, bound] keeping x + t d in the second-order cone (x interior).

    ``bound`` itself when x + bound d is inside (the cone is convex): no division for the
    many cones that do not limit the step.
    """
    y0 = x0 + bound * d0
    if y0 > 0.0 and y0 * y0 - (x1 + bound * d1) ** 2 - (x2 + bound * d2) ** 2 > 0.0:
        return bound
    # the first root of |x + t d|^2 = a t^2 + 2 b t + c (and of x0 + t d0) beyond 0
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


@numba.njit(cache=True, fastmath=FAST)
def _w_times(sc, j, v0, v1, v2):
    """``W_j v`` from the scaling ``sc[j] = (w0, w1, w2, eta, 1 / (1 + w0), 1 / eta)``."""
    w0 = sc[j, 0]
    w1 = sc[j, 1]
    w2 = sc[j, 2]
    eta = sc[j, 3]
    k = v0 + (w1 * v1 + w2 * v2) * sc[j, 4]
    return eta * (w0 * v0 + w1 * v1 + w2 * v2), eta * (v1 + k * w1), eta * (v2 + k * w2)


@numba.njit(cache=True, fastmath=FAST)
def _winv_times(sc, j, v0, v1, v2):
    """``W_j^-1 v`` (the scaling of w = (w0, -w1, -w2), divided by eta)."""
    w0 = sc[j, 0]
    w1 = sc[j, 1]
    w2 = sc[j, 2]
    e = sc[j, 5]
    k = v0 - (w1 * v1 + w2 * v2) * sc[j, 4]
    return (w0 * v0 - w1 * v1 - w2 * v2) * e, (v1 - k * w1) * e, (v2 - k * w2) * e


@numba.njit(cache=True, fastmath=FAST)
def _corrector_rc(lam, wv, sigma_mu, u):
    """The corrector's ``u = lam \\ rc``, ``rc = lam o lam + (W^-1 ds_aff) o (W dz_aff) - sigma mu e``.

    From the predictor's ``v = W^-1 (A dh_aff + rp)`` in ``wv``: ``W^-1 ds_aff = -v`` and
    ``W dz_aff = v - lam`` (instead of two scalings a cone).  (The predictor's ``rc`` is
    ``lam o lam``, so its ``u`` is ``lam`` itself.)
    """
    for j in range(lam.shape[0]):
        l0 = lam[j, 0]
        l1 = lam[j, 1]
        l2 = lam[j, 2]
        a0 = -wv[j, 0]
        a1 = -wv[j, 1]
        a2 = -wv[j, 2]
        b0 = wv[j, 0] - l0
        b1 = wv[j, 1] - l1
        b2 = wv[j, 2] - l2
        r0 = l0 * l0 + l1 * l1 + l2 * l2 + a0 * b0 + a1 * b1 + a2 * b2 - sigma_mu
        r1 = 2.0 * l0 * l1 + a0 * b1 + b0 * a1
        r2 = 2.0 * l0 * l2 + a0 * b2 + b0 * a2
        # (guarded: lam on its cone's boundary, to round-off, must not stop the run)
        u0 = (l0 * r0 - l1 * r1 - l2 * r2) / max(l0 * l0 - l1 * l1 - l2 * l2, 1e-300)
        il0 = 1.0 / max(l0, 1e-300)
        u[j, 0] = u0
        u[j, 1] = (r1 - u0 * l1) * il0
        u[j, 2] = (r2 - u0 * l2) * il0


@numba.njit(cache=True, fastmath=FAST)
def _direction(pos, js, ja, jb, sc, rd, rp, vr, s, z, L, P, first, inv, rhs, dh, ds, dz, u, wv):
    """A Newton step for ``lam o (W dz + W^-1 ds) = -rc``, ``ds = -rp - A dh`` (A h = (0, -G h)), ``u = lam \\ rc``.

    Returns the longest step that keeps s and z in their cones.

    ``(F'' + A^T W^-2 A) dh = -rd - A^T W^-1 (W^-1 rp - u)`` and
    ``dz = W^-1 (W^-1 (A dh + rp) - u)``; ``v = W^-1 (A dh + rp)`` is left in ``wv``, from
    which the corrector's ``u`` is made (``_corrector_rc``).  One function for both
    directions (``u`` is ``lam`` for the predictor), so it is compiled once.
    """
    for i in range(rhs.shape[0]):
        rhs[i] = 0.0
    for i in range(rd.shape[0]):
        rhs[pos[i]] = -rd[i]
    for j in range(js.shape[0]):
        _, t1, t2 = _winv_times(sc, j, vr[j, 0] - u[j, 0], vr[j, 1] - u[j, 1], vr[j, 2] - u[j, 2])
        a = ja[j]
        b = jb[j]
        fx = t1 if a >= 0 else 0.0
        fy = t2 if b >= 0 else 0.0
        rhs[pos[js[j]]] += fx + fy
        if a >= 0:
            rhs[pos[a]] -= fx
        if b >= 0:
            rhs[pos[b]] -= fy
    band_solve(L, P, first, inv, rhs)
    for i in range(dh.shape[0]):
        dh[i] = rhs[pos[i]]
    step = 1.0
    for j in range(js.shape[0]):
        t = js[j]
        a = ja[j]
        b = jb[j]
        e1 = -(dh[t] - dh[a]) if a >= 0 else 0.0
        e2 = -(dh[t] - dh[b]) if b >= 0 else 0.0
        v0, v1, v2 = _winv_times(sc, j, rp[j, 0], e1 + rp[j, 1], e2 + rp[j, 2])
        wv[j, 0] = v0
        wv[j, 1] = v1
        wv[j, 2] = v2
        dz[j, 0], dz[j, 1], dz[j, 2] = _winv_times(sc, j, v0 - u[j, 0], v1 - u[j, 1], v2 - u[j, 2])
        ds[j, 0] = -rp[j, 0]
        ds[j, 1] = -rp[j, 1] - e1
        ds[j, 2] = -rp[j, 2] - e2
        step = _cone_step(s[j, 0], s[j, 1], s[j, 2], ds[j, 0], ds[j, 1], ds[j, 2], step)
        step = _cone_step(z[j, 0], z[j, 1], z[j, 2], dz[j, 0], dz[j, 1], dz[j, 2], step)
    return step


@numba.njit(cache=True)
def _assign(dst, src):
    """``dst[:] = src`` for 1-D arrays, as a loop: a slice assignment compiles its shape checks and error paths, which
    cost more compile time than the copy costs run time."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@numba.njit(cache=True)
def _assign3(dst, src):
    """``dst[:] = src`` for 3-D arrays of the same shape, as a loop (see ``_assign``)."""
    for i in range(dst.shape[0]):
        for k in range(dst.shape[1]):
            for r in range(dst.shape[2]):
                dst[i, k, r] = src[i, k, r]


@numba.njit(cache=True)
def _zero3(dst):
    """``dst[:] = 0`` for a 3-D array, as a loop (see ``_assign``)."""
    for i in range(dst.shape[0]):
        for k in range(dst.shape[1]):
            for r in range(dst.shape[2]):
                dst[i, k, r] = 0.0


@numba.njit(cache=True)
def _flux(js, jq, s, z, y):
    """The flux down every quadrant: ``-z_1`` where its cone is active (``z_0`` above the slope's slack), else zero."""
    _zero3(y)
    for j in range(js.shape[0]):
        if z[j, 0] > s[j, 0] - math.sqrt(s[j, 1] ** 2 + s[j, 2] ** 2):
            y[js[j], jq[j], 0] = -z[j, 1]
            y[js[j], jq[j], 1] = -z[j, 2]


@numba.njit(cache=True)
def measure(h, y, ptr, lo, width, vol, fill, nbr, gamma):
    """The optimality of heights and fluxes, in cell units: (mass balance, slope excess, friction gap).

    mass balance: the largest ``|V_s(h_s) - m_s + (K^T y)_s|`` over all segments, full
    and empty ones too (measured only where the surface crosses, a pocket whose heights
    had all left their windows would pass with material made up); slope excess: the
    largest ``|g| - gamma``;
    friction gap: the largest ``gamma |y| - y . g`` over the quadrants, the work of friction
    a flux does beyond the potential energy it releases (zero where material runs down a
    slope of gamma; with the other two zero, (h, y) is optimal).  The gap is what makes
    the test certify the optimum: mass balance and slope excess alone accept heights a
    fraction of a cell from it.  Returns infinities if any height or flux is not finite.
    """
    S = h.shape[0]
    kty = np.zeros(S)
    top = 0.0
    gap = 0.0
    for s in range(S):
        for q in range(4):
            a = nbr[s, 0] if q < 2 else nbr[s, 1]
            b = nbr[s, 2] if q % 2 == 0 else nbr[s, 3]
            ux = h[s] - h[a] if a >= 0 else 0.0
            uy = h[s] - h[b] if b >= 0 else 0.0
            fx = y[s, q, 0] if a >= 0 else 0.0
            fy = y[s, q, 1] if b >= 0 else 0.0
            kty[s] += fx + fy
            if a >= 0:
                kty[a] -= fx
            if b >= 0:
                kty[b] -= fy
            top = max(top, math.sqrt(ux * ux + uy * uy) - gamma)
            gap = max(gap, gamma * math.sqrt(fx * fx + fy * fy) - (fx * ux + fy * uy))
    stat = 0.0
    for s in range(S):
        v = 0.0
        for k in range(ptr[s], ptr[s + 1]):
            u = (h[s] - lo[k]) / width[k]
            u = 0.0 if u <= 0.0 else (1.0 if u >= 1.0 else u)
            v += vol[k] * u - fill[k]
        stat = max(stat, abs(v + kty[s]))
    if not (np.isfinite(h).all() and np.isfinite(y).all()):
        return math.inf, math.inf, math.inf
    return stat, max(top, 0.0), gap


@numba.njit(cache=True)
def interior_point(h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass, tol_slope, max_iterations, out, cones,
                   order):
    """Heights and fluxes of the step, in place in ``h`` and ``y`` (S, 4, 2), from their warm start.

    Stops when ``measure`` finds the mass balance within ``tol_mass``, the slope excess
    within ``tol_slope`` and the friction gap within ``tol_mass * tol_slope``; the warm start
    itself is accepted when it passes (a step where nothing slides costs no iteration).
    Each iteration: the residuals, the scaling, the Newton matrix and its factor, a
    predictor and a corrector solve.  ``out`` receives (iterations, mass balance, slope
    excess, converged, friction gap).

    Returns the cones' slacks and duals at the end, (m, 6), or an empty array where no
    iteration ran.  ``cones``, such an array from a solve with the same ``nbr`` and these
    ``h``, is the start of the cones instead of one made from ``h`` and ``y`` (empty: none):
    the final solve of a step then goes on from where its loose solve ended rather than
    restarting the complementarity from scratch.  Where those cones are too near their
    boundaries for this problem (the final solve's columns are built with the loose solve's
    slope, which moves material between segments), the first affine step is short; below
    ``RECENTRE_BELOW`` every slack and dual is moved ``RECENTRE * START`` along its cone's
    axis and the iteration begins again there (counted as one).  Without it such solves
    took tens of short steps, some the whole budget.

    ``order`` (S + 1 integers) is the segments' order in the Newton matrix and its band
    (``_lattice_order``: positions, then the band's width in tiles), which depends on
    ``nbr`` alone: where its last entry is negative it is computed and written there, so
    that a later solve with the same ``nbr`` can hand it back instead of computing it again.
    """
    S = h.shape[0]
    tol_gap = tol_mass * tol_slope
    h_start = h.copy()
    y_start = y.copy()
    js, ja, jb, jq = _constraints(nbr)
    m = js.shape[0]
    # a segment no constraint reaches settles on its own, exactly: left to the iteration, its Newton row is the
    # regularisation alone wherever its height is off its window's cells, and its step of |F'| / REGULARISATION
    # cells holds every other height still
    linked = np.zeros(S, np.bool_)
    for j in range(m):
        linked[js[j]] = True
        if ja[j] >= 0:
            linked[ja[j]] = True
        if jb[j] >= 0:
            linked[jb[j]] = True
    for i in range(S):
        if not linked[i]:
            h[i] = settle(ptr, lo, width, vol, fill, i, h[i])
    stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
    it = 0
    converged = stat <= tol_mass and top <= tol_slope and gap <= tol_gap
    if not converged and m == 0:
        # no segment has a neighbour: each has settled on its own (above), and no flux moves
        _zero3(y)
        stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
        converged = stat <= tol_mass and top <= tol_slope and gap <= tol_gap
    if not converged and m > 0:
        if order[S] < 0:
            pos, P = _lattice_order(nbr, js, ja, jb)
            for i in range(S):
                order[i] = pos[i]
            order[S] = P
        pos = order[:S]
        P = order[S]
        NB = (S + TILE - 1) // TILE
        first = _envelope(pos, js, ja, jb, NB)
        L = np.zeros((NB * TILE, (P + 1) * TILE))
        Lf = L.reshape(L.size)  # the same memory, flat
        ent, diag = _entries(pos, js, ja, jb, P, L.shape[1], L.shape[0])
        inv = np.empty(NB * TILE)
        rhs = np.zeros(NB * TILE)
        curv = np.empty(S)
        rd = np.empty(S)
        kty = np.empty(S)
        dh = np.empty(S)
        s = np.empty((m, 3))
        z = np.empty((m, 3))
        rp = np.empty((m, 3))
        vr = np.empty((m, 3))
        ds = np.empty((m, 3))
        dz = np.empty((m, 3))
        ds_aff = np.empty((m, 3))
        dz_aff = np.empty((m, 3))
        u = np.empty((m, 3))
        wv = np.empty((m, 3))
        lam = np.empty((m, 3))
        sc = np.empty((m, 6))
        mu = 0.0
        for j in range(m):
            t = js[j]
            a = ja[j]
            b = jb[j]
            ux = h[t] - h[a] if a >= 0 else 0.0
            uy = h[t] - h[b] if b >= 0 else 0.0
            fx = y[t, jq[j], 0] if a >= 0 else 0.0
            fy = y[t, jq[j], 1] if b >= 0 else 0.0
            s[j, 0] = max(gamma, math.sqrt(ux * ux + uy * uy)) + START * gamma
            s[j, 1] = ux
            s[j, 2] = uy
            z[j, 0] = START + math.sqrt(fx * fx + fy * fy)
            z[j, 1] = -fx
            z[j, 2] = -fy
            mu += s[j, 0] * z[j, 0] + s[j, 1] * z[j, 1] + s[j, 2] * z[j, 2]
        warm = False
        if cones.shape[0] == m:
            inside = True
            for j in range(m):
                inside = inside and cones[j, 0] ** 2 > cones[j, 1] ** 2 + cones[j, 2] ** 2 and cones[j, 0] > 0.0
                inside = inside and cones[j, 3] ** 2 > cones[j, 4] ** 2 + cones[j, 5] ** 2 and cones[j, 3] > 0.0
            if inside:
                warm = True
                mu = 0.0
                for j in range(m):
                    for r in range(3):
                        s[j, r] = cones[j, r]
                        z[j, r] = cones[j, 3 + r]
                        mu += s[j, r] * z[j, r]
        mu /= m
        best = math.inf
        since = 0
        h_best = h.copy()
        y_best = y.copy()
        _zero3(y)  # the quadrants without a constraint carry no flux; _linearise writes the others
        while True:
            eps = min(max(SMOOTHING * math.sqrt(mu), 2.0 * tol_mass), 0.25)
            # with the stopping test on every iterate (O(S), folded into the linearisation's passes): an iterate
            # can pass it before the complementarity mu is down to tol_gap, and a solve that then wanders off again
            # hands on the best it met
            mu, stat, top, gap = _linearise(h, s, z, js, ja, jb, jq, pos, ptr, lo, width, vol, fill, gamma, eps,
                                            curv, rd, rp, vr, sc, lam, Lf, ent, diag, tol_mass, y, kty)
            converged = stat <= tol_mass and top <= tol_slope and gap <= tol_gap
            score = max(stat / tol_mass, top / tol_slope, gap / tol_gap)
            if score < best:
                best = score
                _assign(h_best, h)
                _assign3(y_best, y)
                since = 0
            else:
                since += 1
            if converged or it >= max_iterations:
                break
            factored = band_cholesky(L, P, first, inv)
            if not factored:
                _flux(js, jq, s, z, y)
                stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
                break
            # predictor: the affine step; corrector: centred by sigma = (mu_aff / mu)^3, with the second-order term
            for j in range(m):
                for r in range(3):
                    u[j, r] = lam[j, r]
            step = _direction(pos, js, ja, jb, sc, rd, rp, vr, s, z, L, P, first, inv, rhs, dh, ds_aff, dz_aff, u, wv)
            if warm and it == 0 and step < RECENTRE_BELOW:
                # the warm cones are too near their boundaries for this problem (the final solve's columns differ
                # from the loose solve's): each slack and dual moved RECENTRE * START along its cone's axis, and the
                # iteration linearised again there
                mu = 0.0
                for j in range(m):
                    s[j, 0] += RECENTRE * START * gamma
                    z[j, 0] += RECENTRE * START
                    for r in range(3):
                        mu += s[j, r] * z[j, r]
                mu /= m
                warm = False
                it += 1
                continue
            mu_aff = 0.0
            for j in range(m):
                for r in range(3):
                    mu_aff += (s[j, r] + step * ds_aff[j, r]) * (z[j, r] + step * dz_aff[j, r])
            sigma = (mu_aff / m / mu) ** 3
            # the complementarity need not go far below the friction gap's tolerance: at mu ~ 1e-15 the cones'
            # weights outgrow double precision and the factor fails
            sigma = max(sigma, 1e-3 * tol_gap / mu)
            _corrector_rc(lam, wv, sigma * mu, u)
            step = TO_BOUNDARY * _direction(pos, js, ja, jb, sc, rd, rp, vr, s, z, L, P, first, inv, rhs, dh, ds, dz, u,
                                            wv)
            reach = 0.0
            for i in range(S):
                reach = max(reach, abs(dh[i]))
            if step * reach > MAX_MOVE:
                step = MAX_MOVE / reach
            if since >= STALL:
                step *= 0.5 ** (1 + (since - STALL) % 4)
            for i in range(S):
                h[i] += step * dh[i]
            for j in range(m):
                for r in range(3):
                    s[j, r] += step * ds[j, r]
                    z[j, r] += step * dz[j, r]
            it += 1
        kept = np.empty((m, 6))
        for j in range(m):
            for r in range(3):
                kept[j, r] = s[j, r]
                kept[j, 3 + r] = z[j, r]
        if not converged and best < max(stat / tol_mass, top / tol_slope, gap / tol_gap):
            _assign(h, h_best)
            _assign3(y, y_best)
            kept = np.empty((0, 6))  # the cones of the last iterate, not of this one
            stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
    else:
        kept = np.empty((0, 6))
    if not (np.isfinite(h).all() and np.isfinite(y).all() and np.isfinite(kept).all()):
        # never hand on what round-off broke: the warm start, reported as not converged with its own residuals (the
        # broken iterate's are infinite)
        _assign(h, h_start)
        _assign3(y, y_start)
        kept = np.empty((0, 6))
        stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
        converged = False
    out[0] = it
    out[1] = stat
    out[2] = top
    out[3] = 1.0 if converged else 0.0
    out[4] = gap
    return kept
