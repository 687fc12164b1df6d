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
scaling, Mehrotra's predictor-corrector, as in CVXOPT and ECOS, with ``CORRECTORS`` of
Gondzio's centrality correctors an iteration at most, each a band solve on the same
factor, taken where it lengthens the step): each iteration factors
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

from . import nested_dissection as ND
from .band_cholesky import TILE, band_cholesky, band_solve
from .rest import level_sweep, segment_balance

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
def level_new(ptr, vol, fill, nbr, h, new, sweeps):
    """Heights for the full and empty segments among ``new`` (no warm start of their own), after their neighbours'.

    ``h`` holds ``settle``'s heights for them (a full segment at its top, an empty one at
    its bottom), which can lie tens of cells from their neighbours' surface; any height
    above the top (below the bottom) is as settled, so ``sweeps`` sweeps of ``rest.level_sweep``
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
            level_sweep(h, nbr, hlo, hhi, which)


# -- the method: a primal-dual interior-point method on second-order cones -----------------
#
# Each constraint j (a segment's quadrant with at least one neighbour) is the cone
# (gamma, g_j) in Q3, g_j = G_j h = (h_s - h_a, h_s - h_b) (a missing neighbour's row is
# zero), with the slack s_j = (gamma, g_j) and the dual z_j = (|flux|, -flux) in Q3.  Each
# iteration is a Mehrotra predictor-corrector step (Nesterov-Todd scaling W_j, as in
# CVXOPT and ECOS; Gondzio's centrality correctors after it, ``_centrality_u``) on
#
#     F'(h) - sum_j G_j^T z_j1 = 0,   s_j = (gamma, G_j h),   s_j o z_j = mu e,
#
# reduced to an S x S system (F'' + sum_j G_j^T [W_j^-2]_11 G_j) dh = rhs: a weighted 9-point
# Laplacian on the lattice of segments, factored by a Cholesky of its band in tiles of
# 8 x 8.  Slopes stay linear in h, so a step never overshoots them (the smooth constraints
# c_j = (|g|^2 - gamma^2) / (2 gamma) <= 0 see no slope where g = 0, and a Newton step from a
# flat start on them jumps to slopes far beyond gamma and stalls).

#: the floating-point licences of the per-cone kernels: none.  With reassociation a kernel compiled in the running
#: process rounded otherwise than the same kernel loaded from numba's cache, so a scene's first run (the one that
#: compiles) and its later runs gave different answers at round-off.  Without it LLVM vectorises no loop that sums
#: floating-point numbers, so every sum runs in a loop of its own, in a fixed order (the cones' s . z after
#: ``_cone_terms``' arithmetic; each segment's sums over its cells across the segments, ``_cell_sums``), and the
#: arithmetic around it vectorises.  Those kernels
#: divide by zero as IEEE arithmetic does (``error_model="numpy"``: an infinity or NaN, which the finiteness tests
#: catch, rather than a test and a branch on every division, which keeps their loops from vectorising)
FAST = False
#: the start of a solve: each cone's slack START gamma beyond the steeper of gamma and its warm slope, each dual
#: (START + |flux|, -flux) from the warm flux
START = 0.03
#: a warm start (the cones a solve with the same constraints ended on) whose first affine step is shorter than this is
#: recentred: its slacks and duals moved ``RECENTRE * START`` along their cones' axes (see ``interior_point``)
RECENTRE_BELOW = 0.2
#: a warm start whose mass balance is off by more than this (times ``tol_mass``) is recentred at once, without the
#: trial affine step: nearly all such starts fail the trial (the re-placed cells moved that much material), and the
#: trial costs a factorisation
RECENTRE_MASS = 100.0
#: how far such a warm start is moved, in units of ``START``: a tenth of a fresh start's margin, enough to lengthen the
#: steps, little enough to keep what the warm cones know (moved as far as a fresh start, some solves stalled as a
#: fresh start does)
RECENTRE = 0.1
#: Gondzio's centrality correctors an iteration at most (each one more band solve and cone pass, no factorisation):
#: the corrected direction is taken where it lengthens the step by ``CORRECTOR_GAIN``, else the iteration goes on with
#: the last one taken (see ``interior_point``).  One: more save factorisations but cost as much in band solves, and
#: their longer steps cross more of F's kinks (a final solve of the pyramid that converges with one cycled across a
#: kink with three)
CORRECTORS = 1
#: how much longer than the direction's own step the trial step each corrector aims at is
CORRECTOR_REACH = 0.2
#: the band of the cones' scaled complementarity a corrector aims at: within ``[sigma mu / BETA, BETA sigma mu]``
CORRECTOR_BETA = 10.0
#: a corrected direction is taken where its step is at least this many times the one before
CORRECTOR_GAIN = 1.01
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
def _constraint_count(nbr):
    """How many quadrant constraints the segments' neighbours ``nbr`` make: the quadrants with at least one neighbour."""
    m = 0
    for s in range(nbr.shape[0]):
        for q in range(4):
            if nbr[s, 0 if q < 2 else 1] >= 0 or nbr[s, 2 if q % 2 == 0 else 3] >= 0:
                m += 1
    return m


@numba.njit(cache=True)
def _constraints(nbr):
    """The quadrant constraints with at least one neighbour.

    Returns (segment, west or east neighbour, south or north neighbour (-1: none), quadrant) per constraint.
    """
    S = nbr.shape[0]
    m = _constraint_count(nbr)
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
def _lattice_coordinates(nbr):
    """The segments' lattice coordinates from their neighbours: (x, y, pocket, pockets), by a breadth-first walk,
    each pocket of connected segments after the other, x and y from 0."""
    S = nbr.shape[0]
    x = np.zeros(S, np.int64)
    y = np.zeros(S, np.int64)
    comp = np.full(S, -1, np.int64)
    queue = np.empty(S, np.int64)
    nc = np.int64(0)  # not the literal 0: _stable_order would also be compiled for nc typed as that literal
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
    if S > 0:
        x -= x.min()
        y -= y.min()
    return x, y, comp, nc


@numba.njit(cache=True)
def _lattice_order(nbr, js, ja, jb):
    """Positions of the segments in rows of the lattice, along whichever axis gives the narrower band.

    The lattice coordinates come from the neighbours (``_lattice_coordinates``).  Returns
    (position of each segment, the band's width in tiles).  Rows along the shorter axis: the
    band is then about one lattice row wide, where the segments' own order can make it as
    wide as the matrix.
    """
    S = nbr.shape[0]
    x, y, comp, nc = _lattice_coordinates(nbr)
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


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _smooth_clip(u, eps):
    """``clip(u, 0, 1)`` with its kinks rounded over ``|u| < eps`` and ``|u - 1| < eps`` (quadratics), and its slope.

    ``F_s'`` sums ``vol clip(u, 0, 1)`` over the window cells; its kinks (a cell filling up
    or emptying) made Newton's steps cycle between the two sides of a kink (no convergence
    in 100 iterations from some starts).  Rounded over a width that shrinks with the
    iteration's ``mu`` they do not: ``eps = max(sqrt(mu), 2 tol_mass)``, which moves a cell's
    fill by at most ``vol eps / 4``, half the mass tolerance (the floor also saves the
    final solves an iteration or so: the kinks need not be resolved below the tolerance).
    """
    # every case computed and the answer selected (the cases exclude each other, eps <= 0.25), so that a loop of
    # these vectorises
    above = 1.0 + eps - u
    below = u + eps
    v = 1.0 - above * above / (4.0 * eps) if u > 1.0 - eps else u
    dv = above / (2.0 * eps) if u > 1.0 - eps else 1.0
    v = below * below / (4.0 * eps) if u < eps else v
    dv = below / (2.0 * eps) if u < eps else dv
    v = 1.0 if u >= 1.0 + eps else v
    dv = 0.0 if u >= 1.0 + eps else dv
    v = 0.0 if u <= -eps else v
    dv = 0.0 if u <= -eps else dv
    return v, dv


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

    Per constraint (ss, aa, bb, sa, sb, ab); where a neighbour is missing, the place of ss
    (the assembly adds a zero there: ``_linearise`` adds without branching); and the
    diagonal of each of the ``n`` rows (the segments at their positions, then the padding).
    """
    m = js.shape[0]
    ent = np.empty((m, 6), np.int64)
    for j in range(m):
        ps = pos[js[j]]
        for k in range(6):
            ent[j, k] = _flat(P, ncols, ps, ps)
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


#: the rows of the cones' arrays (structure of arrays, x[row, j] for cone j).  ``K``: the slack s, the dual z, and
#: 1.0 where the west or east (``MA``) and the south or north (``MB``) neighbour exists, else 0.0
S0, Z0, MA, MB = 0, 3, 6, 7
#: ``D``, made by ``_cone_terms`` at each iterate: the residual rp = s - (gamma, G h), vr = W^-1 rp, the scaling
#: ``(w0, w1, w2, eta, 1 / (1 + w0), 1 / eta)``, lam = W z, and from ``OUT`` on the terms ``_linearise`` scatters
RP, VR, SC, LAM, OUT = 0, 3, 6, 12, 15
#: ``D``'s rows: after the terms ``_linearise`` scatters (``OUT`` to ``OUT + 8``), each cone's s . z (``OUT + 9``)
D_ROWS = OUT + 10
#: ``E`` (one for each direction): ds, dz, v = W^-1 (A dh + rp) and the cone's step limit
DS, DZ, WV, LIMIT = 0, 3, 6, 9


@numba.njit(cache=True)
def _cone_indices(js, ja, jb, pos, K):
    """Per constraint, the indices its kernels gather and scatter through, made once a solve: its west or east and
    south or north neighbour, its own segment where one is missing (so that a difference to it is an exact zero and
    an update to it adds zero: no branch in the loops), and the Newton matrix's positions of the three segments;
    ``K[MA]``, ``K[MB]`` receive 1.0 where the neighbour exists, else 0.0 (where ``K`` has a column a constraint).
    Returns ``(jA, jB, pjs, pjA, pjB)``."""
    m = js.shape[0]
    jA = np.empty(m, np.int64)
    jB = np.empty(m, np.int64)
    pjs = np.empty(m, np.int64)
    pjA = np.empty(m, np.int64)
    pjB = np.empty(m, np.int64)
    for j in range(m):
        jA[j] = ja[j] if ja[j] >= 0 else js[j]
        jB[j] = jb[j] if jb[j] >= 0 else js[j]
        if K.shape[1] == m:
            K[MA, j] = 1.0 if ja[j] >= 0 else 0.0
            K[MB, j] = 1.0 if jb[j] >= 0 else 0.0
        pjs[j] = pos[js[j]]
        pjA[j] = pos[jA[j]]
        pjB[j] = pos[jB[j]]
    return jA, jB, pjs, pjA, pjB


#: the header of a plan (``plan_size``): whether it is made (1, else -1), the number of constraints, the band's width
#: in tiles (a dissection plan: its blocks), the length of the float scratch the last solve with it needed
#: (``interior_point``'s ``scratch``), which factorisation it is for (``KIND``: ``DISSECTION``, else the band's),
#: and a dissection plan's sizes: its factor's entries, its blocks' rows, their runs of updates, the runs' places,
#: its padding columns
PLAN_HEADER = 10
KIND = 4
#: the factorisations of the Newton matrix: ``band_cholesky`` in the lattice's row order, or ``nested_dissection``'s
#: supernodal one in a nested-dissection order
BAND, DISSECTION = 0, 1
#: the largest part of the lattice a dissection leaves whole (one dense block of the factor)
LEAF = 16


@numba.njit(cache=True)
def plan_size(nbr):
    """The length of a plan for the segments' neighbours ``nbr``: an int64 array of that length filled with -1 is an
    unmade plan, which ``interior_point`` makes on its first iteration and a later solve with the same ``nbr`` hands
    back (``order``), so that what depends on the neighbours alone is made once (the step's loose and final solves
    have the same segments)."""
    S = nbr.shape[0]
    m = _constraint_count(nbr)
    NB = (S + TILE - 1) // TILE
    return PLAN_HEADER + S + NB + NB * TILE + 15 * m


@numba.njit(cache=True)
def _plan_parts(plan, S, m):
    """Views of a plan's parts: ``(js, ja, jb, jq, pos, first, ent, diag, jA, jB, pjs, pjA, pjB)`` (see ``_make_plan``)."""
    NB = (S + TILE - 1) // TILE
    o = PLAN_HEADER
    js = plan[o:o + m]
    ja = plan[o + m:o + 2 * m]
    jb = plan[o + 2 * m:o + 3 * m]
    jq = plan[o + 3 * m:o + 4 * m]
    o += 4 * m
    pos = plan[o:o + S]
    o += S
    first = plan[o:o + NB]
    o += NB
    ent = plan[o:o + 6 * m].reshape((m, 6))
    o += 6 * m
    diag = plan[o:o + NB * TILE]
    o += NB * TILE
    jA = plan[o:o + m]
    jB = plan[o + m:o + 2 * m]
    pjs = plan[o + 2 * m:o + 3 * m]
    pjA = plan[o + 3 * m:o + 4 * m]
    pjB = plan[o + 4 * m:o + 5 * m]
    return js, ja, jb, jq, pos, first, ent, diag, jA, jB, pjs, pjA, pjB


@numba.njit(cache=True)
def _keep_constraints(plan, S, js, ja, jb, jq, pos):
    """Write into ``plan`` (``_plan_parts``) the constraints ``js, ja, jb, jq`` (``_constraints``) and their cones'
    indices in the matrix's order ``pos`` (``_cone_indices``): the part of a plan both factorisations' plans share."""
    m = js.shape[0]
    jA, jB, pjs, pjA, pjB = _cone_indices(js, ja, jb, pos, np.empty((8, 0)))
    pjs_, pja_, pjb_, pjq_, _pos, _first, _ent, _diag, pjA_, pjB_, ppjs, ppjA, ppjB = _plan_parts(plan, S, m)
    for j in range(m):
        pjs_[j] = js[j]
        pja_[j] = ja[j]
        pjb_[j] = jb[j]
        pjq_[j] = jq[j]
        pjA_[j] = jA[j]
        pjB_[j] = jB[j]
        ppjs[j] = pjs[j]
        ppjA[j] = pjA[j]
        ppjB[j] = pjB[j]


@numba.njit(cache=True)
def _make_plan(plan, nbr, js, ja, jb, jq):
    """Fill the unmade plan ``plan`` for ``nbr``, whose constraints are ``js, ja, jb, jq`` (``_constraints``): the
    matrix's order and band (``_lattice_order``), its envelope (``_envelope``), the assembly's places (``_entries``)
    and the cones' indices (``_cone_indices``)."""
    S = nbr.shape[0]
    m = js.shape[0]
    NB = (S + TILE - 1) // TILE
    pos, P = _lattice_order(nbr, js, ja, jb)
    first = _envelope(pos, js, ja, jb, NB)
    ent, diag = _entries(pos, js, ja, jb, P, (P + 1) * TILE, NB * TILE)
    ppos, pfirst, pent, pdiag = _plan_parts(plan, S, m)[4:8]
    _keep_constraints(plan, S, js, ja, jb, jq, pos)
    for j in range(m):
        for k in range(6):
            pent[j, k] = ent[j, k]
    for i in range(S):
        ppos[i] = pos[i]
    for i in range(NB):
        pfirst[i] = first[i]
    for i in range(NB * TILE):
        pdiag[i] = diag[i]
    plan[1] = m
    plan[2] = P
    plan[0] = 1


@numba.njit(cache=True)
def _dissection_parts(plan, S, m):
    """Views of a dissection plan's own parts, after the band plan's (``_plan_parts``): ``(c0, rptr, rows, width,
    base, sptr, seg, relptr, rel, diag)`` (``nested_dissection.analyse``; ``diag``: where each row's diagonal lies
    in the factor, the segments' in their new order, then the padding columns').  Empty for a band plan."""
    NB = (S + TILE - 1) // TILE
    dissected = plan[KIND] == DISSECTION
    N = plan[2] if dissected else 0
    nrows = plan[6] if dissected else 0
    nseg = plan[7] if dissected else 0
    nrel = plan[8] if dissected else 0
    npad = plan[9] if dissected else 0
    o = PLAN_HEADER + S + NB + NB * TILE + 15 * m
    c0 = plan[o:o + N + 1]
    o += N + 1
    rptr = plan[o:o + N + 1]
    o += N + 1
    rows = plan[o:o + nrows]
    o += nrows
    width = plan[o:o + N]
    o += N
    base = plan[o:o + N]
    o += N
    sptr = plan[o:o + N + 1]
    o += N + 1
    seg = plan[o:o + 3 * nseg].reshape((nseg, 3))
    o += 3 * nseg
    relptr = plan[o:o + nseg + 1]
    o += nseg + 1
    rel = plan[o:o + nrel]
    o += nrel
    diag = plan[o:o + (S + npad if dissected else 0)]
    return c0, rptr, rows, width, base, sptr, seg, relptr, rel, diag


@numba.njit(cache=True)
def dissection_plan(nbr):
    """The made plan (see ``plan_size``) of the supernodal factorisation in a nested-dissection order
    (``nested_dissection``) for the segments' neighbours ``nbr``: the constraints, the segments' order
    (``nested_dissection.dissection`` of their lattice coordinates, parts of at most ``LEAF``), the factor's blocks
    and updates (``nested_dissection.analyse``), the assembly's places in the factor and the cones' indices.  Made
    at once, its length depending on the dissection (a band plan is made by the first solve that iterates)."""
    S = nbr.shape[0]
    js, ja, jb, jq = _constraints(nbr)
    m = js.shape[0]
    NB = (S + TILE - 1) // TILE
    x, y, comp, nc = _lattice_coordinates(nbr)
    new, c0 = ND.dissection(x, y, comp, nc, LEAF)
    pos = np.empty(S, np.int64)
    for i in range(S):
        pos[new[i]] = i
    adjptr, adj, slot = ND.neighbours(pos, js, ja, jb, S)
    rptr, rows, width, base, size, sptr, seg, relptr, rel = ND.analyse(adjptr, adj, c0)
    at, diag = ND.places_of(adjptr, adj, c0, rptr, rows, width, base)
    N = c0.shape[0] - 1
    npad = 0
    for J in range(N):
        npad += width[J] - (c0[J + 1] - c0[J])
    nseg = seg.shape[0]
    band = PLAN_HEADER + S + NB + NB * TILE + 15 * m
    plan = np.full(band + 5 * N + 3 + rows.shape[0] + 4 * nseg + 1 + rel.shape[0] + S + npad, -1, np.int64)
    plan[1] = m
    plan[2] = N
    plan[KIND] = DISSECTION
    plan[5] = size
    plan[6] = rows.shape[0]
    plan[7] = nseg
    plan[8] = rel.shape[0]
    plan[9] = npad
    ppos, pfirst, pent, pdiag = _plan_parts(plan, S, m)[4:8]
    _keep_constraints(plan, S, js, ja, jb, jq, pos)
    for j in range(m):
        # the places of (ss, aa, bb, sa, sb, ab); where a neighbour is missing, ss's (the assembly adds a zero there)
        ss = diag[pos[js[j]]]
        pent[j, 0] = ss
        pent[j, 1] = diag[pos[ja[j]]] if ja[j] >= 0 else ss
        pent[j, 2] = diag[pos[jb[j]]] if jb[j] >= 0 else ss
        for k in range(3):
            pent[j, 3 + k] = at[slot[j, k]] if slot[j, k] >= 0 else ss
    for i in range(S):
        ppos[i] = pos[i]
    qc0, qrptr, qrows, qwidth, qbase, qsptr, qseg, qrelptr, qrel, qdiag = _dissection_parts(plan, S, m)
    qc0[:] = c0
    qrptr[:] = rptr
    qrows[:] = rows
    qwidth[:] = width
    qbase[:] = base
    qsptr[:] = sptr
    qseg[:, :] = seg
    qrelptr[:] = relptr
    qrel[:] = rel
    for i in range(S):
        qdiag[i] = diag[i]
    k = S
    for J in range(N):
        for c in range(c0[J + 1] - c0[J], width[J]):
            qdiag[k] = base[J] + c * width[J] + c
            k += 1
    plan[0] = 1
    return plan


@numba.njit(cache=True)
def _scratch_size(S, m, factor, cells):
    """How many float64 an iteration's arrays take (``_carve``): S segments, m constraints, ``factor`` entries of the
    factor's storage (``_factor_shape``) and ``cells`` window cells."""
    NB = (S + TILE - 1) // TILE
    return m * (8 + D_ROWS + 10 + 10 + 3 + 3 + 2) + factor + 2 * NB * TILE + TILE + 10 * S + 3 * cells


@numba.njit(cache=True)
def _factor_shape(plan, S):
    """The shape of the Newton matrix's storage for ``plan``: the band's rows and their length, or (1, the
    dissection factor's entries)."""
    if plan[KIND] == DISSECTION:
        return 1, plan[5]
    NB = (S + TILE - 1) // TILE
    return NB * TILE, (plan[2] + 1) * TILE


@numba.njit(cache=True)
def _carve(buf, S, m, nrows, ncols, cells):
    """The iteration's float arrays as views of ``buf`` (at least ``_scratch_size`` long), so that a solve's arrays
    are the last solve's memory rather than fresh pages (the pages a solve's new arrays are first written to cost
    the system as much as the iterations' arithmetic): ``(K, D, E, Ea, u, u2, U, L, Lf, inv, rhs, curv, rd, kty, dh,
    dh2, A, C, mass)``, ``L`` the factor's storage (``nrows`` x ``ncols``, ``_factor_shape``), ``Lf`` its memory
    flat, ``inv`` the band factor's diagonal's inverses (the dissection's solve's scratch: a tile longer than the
    rows).  Their contents are whatever was there: each is written
    before it is read.  The arrays of a row per constraint are rows of one 2-D view, those of a row per segment rows of
    another: four ``reshape``s rather than one an array (each compiles its own checks and error paths)."""
    NB = (S + TILE - 1) // TILE
    n = NB * TILE
    rows = 8 + D_ROWS + 10 + 10 + 3 + 3 + 2
    o = 0
    Q = buf[o:o + rows * m].reshape((rows, m))
    o += rows * m
    K = Q[0:8]
    D = Q[8:8 + D_ROWS]
    r = 8 + D_ROWS
    E = Q[r:r + 10]
    Ea = Q[r + 10:r + 20]
    u = Q[r + 20:r + 23]
    u2 = Q[r + 23:r + 26]
    U = Q[r + 26:r + 28]
    Lf = buf[o:o + nrows * ncols]
    L = Lf.reshape((nrows, ncols))
    o += nrows * ncols
    inv = buf[o:o + n + TILE]
    rhs = buf[o + n + TILE:o + 2 * n + TILE]
    o += 2 * n + TILE
    V = buf[o:o + 10 * S].reshape((10, S))
    o += 10 * S
    curv = V[0]
    rd = V[1]
    kty = V[2]
    dh = V[3]
    A = V[4:8]
    mass = V[8]
    dh2 = V[9]
    C = buf[o:o + 3 * cells].reshape((3, cells))
    return K, D, E, Ea, u, u2, U, L, Lf, inv, rhs, curv, rd, kty, dh, dh2, A, C, mass


@numba.njit(cache=True)
def _neighbour_masks(ja, jb, K):
    """``K[MA]``, ``K[MB]``: 1.0 where the constraint's west or east (south or north) neighbour exists, else 0.0."""
    for j in range(ja.shape[0]):
        K[MA, j] = 1.0 if ja[j] >= 0 else 0.0
        K[MB, j] = 1.0 if jb[j] >= 0 else 0.0


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _cone_terms(U, K, gamma, D):
    """Each cone's share of a Newton step and of the stopping test at (h, s, z), one loop of arithmetic alone.

    ``U`` (2, m) holds the slopes ``g = G h``, ``K`` the cones (rows ``S0``, ``Z0``, ``MA``,
    ``MB``).  The cones' arrays are laid out by fields, ``x[row, j]`` (structure of
    arrays), nothing is gathered or scattered, and the loop reads two arrays and writes one
    (LLVM checks at run time that the rows it cannot tell apart do not overlap, and gives
    up beyond a few of them: ``band_cholesky.MEMORY_CHECKS``), so it vectorises: square roots and
    divisions four cones at a time.  Writes into ``D`` the residual ``rp = s - (gamma, g)``, the Nesterov-Todd
    scaling of s / |s| and z / |z| (|x| = sqrt(x0^2 - x1^2 - x2^2)), ``lam = W z`` and
    ``vr = W^-1 rp``, and from row ``OUT`` on what ``_linearise`` scatters: the stopping test's
    flux ``-z_1`` where the cone is active (else zero; rows 0, 1), the dual's flux ``-z_1``
    on existing differences (2, 3), the Newton matrix's ``[W^-2]_11 = (I + 2 w1 w1^T) /
    eta^2`` on existing differences (xx, yy, xy: 4-6), the slope's square ``|g|^2`` (7: the
    stopping test's slope excess is ``sqrt(max |g|^2) - gamma``, the largest ``|g| - gamma`` to the last bit
    since a rounded square root and subtraction are monotone, for one square root a cone fewer)
    and the friction gap ``gamma |y| - y . g`` of the stopping test's flux (8), and each
    cone's s . z (9).  Returns the sum of s . z, in the cones' order.
    """
    for j in range(K.shape[1]):
        ux = U[0, j]
        uy = U[1, j]
        s0 = K[S0, j]
        s1 = K[S0 + 1, j]
        s2 = K[S0 + 2, j]
        z0 = K[Z0, j]
        z1 = K[Z0 + 1, j]
        z2 = K[Z0 + 2, j]
        hasa = K[MA, j] > 0.0
        hasb = K[MB, j] > 0.0
        active = z0 > s0 - math.sqrt(s1 * s1 + s2 * s2)
        y0 = -z1 if active else 0.0
        y1 = -z2 if active else 0.0
        cx = y0 if hasa else 0.0
        cy = y1 if hasb else 0.0
        D[OUT + 0, j] = y0
        D[OUT + 1, j] = y1
        D[OUT + 2, j] = -z1 if hasa else 0.0
        D[OUT + 3, j] = -z2 if hasb else 0.0
        D[OUT + 7, j] = ux * ux + uy * uy
        D[OUT + 8, j] = gamma * math.sqrt(cx * cx + cy * cy) - (cx * ux + cy * uy)
        r0 = s0 - gamma
        r1 = s1 - ux
        r2 = s2 - uy
        D[RP, j] = r0
        D[RP + 1, j] = r1
        D[RP + 2, j] = r2
        sz = s0 * z0 + s1 * z1 + s2 * z2
        D[OUT + 9, j] = sz
        ss = s0 * s0 - s1 * s1 - s2 * s2
        zz = z0 * z0 - z1 * z1 - z2 * z2
        sn = math.sqrt(1e-300 if ss < 1e-300 else ss)
        zn = math.sqrt(1e-300 if zz < 1e-300 else zz)
        isn = 1.0 / sn
        izn = 1.0 / zn
        qq = 0.5 * (1.0 + sz * isn * izn)
        h2q = 0.5 / math.sqrt(1e-300 if qq < 1e-300 else qq)
        w0 = (s0 * isn + z0 * izn) * h2q
        w1 = (s1 * isn - z1 * izn) * h2q
        w2 = (s2 * isn - z2 * izn) * h2q
        eta = math.sqrt(sn * izn)
        k1 = 1.0 / (1.0 + w0)
        ie = math.sqrt(zn * isn)
        D[SC, j] = w0
        D[SC + 1, j] = w1
        D[SC + 2, j] = w2
        D[SC + 3, j] = eta
        D[SC + 4, j] = k1
        D[SC + 5, j] = ie
        # lam = W z
        k = z0 + (w1 * z1 + w2 * z2) * k1
        D[LAM, j] = eta * (w0 * z0 + w1 * z1 + w2 * z2)
        D[LAM + 1, j] = eta * (z1 + k * w1)
        D[LAM + 2, j] = eta * (z2 + k * w2)
        # vr = W^-1 rp
        k = r0 - (w1 * r1 + w2 * r2) * k1
        D[VR, j] = (w0 * r0 - w1 * r1 - w2 * r2) * ie
        D[VR + 1, j] = (r1 - k * w1) * ie
        D[VR + 2, j] = (r2 - k * w2) * ie
        e2 = zn * isn  # 1 / eta^2
        D[OUT + 4, j] = (1.0 + 2.0 * w1 * w1) * e2 if hasa else 0.0
        D[OUT + 5, j] = (1.0 + 2.0 * w2 * w2) * e2 if hasb else 0.0
        D[OUT + 6, j] = 2.0 * w1 * w2 * e2 if (hasa and hasb) else 0.0
    # the sum in a loop of its own, in the cones' order: summed in the loop above it keeps that loop scalar (a
    # vectorised sum is a reassociated one, whose rounding numba's cache does not reproduce)
    mu = 0.0
    for j in range(K.shape[1]):
        mu += D[OUT + 9, j]
    return mu


#: the rows of the cells' array laid out by ``_cell_rows``: each cell's bottom, height (its width) and open volume
C_LO, C_WIDTH, C_VOL = 0, 1, 2


@numba.njit(cache=True)
def _cell_rows(ptr, lo, width, vol, fill, cells, mass):
    """The window cells laid out for sums over each segment's cells that vectorise across the segments, once a solve.

    The segments are ranked by decreasing number of cells (ties in index order); row ``c``
    of the layout, ``[rows[c], rows[c + 1])``, holds the ``c``-th cell of every segment
    with more than ``c`` cells, in rank order, so that rank ``r``'s cell ``c`` is at
    ``rows[c] + r``.  A loop over the ranks inside a loop over the rows then adds each
    segment's cells in their order (the sums of the loop over a segment's cells, to the
    last bit) while its inner loop runs across segments, elementwise: a sum over a
    segment's cells in an inner loop vectorises only reassociated.  Returns ``(cells (3,
    n): C_LO, C_WIDTH, C_VOL; rank (S): the segment of each rank; rows; mass (S): each
    rank's material, summed in its cells' order)``; ``cells`` and ``mass`` are written into
    the arrays given where they have that shape, else made.
    """
    S = ptr.shape[0] - 1
    longest = 0
    for s in range(S):
        longest = max(longest, ptr[s + 1] - ptr[s])
    key = np.empty(S, np.int64)
    more = np.zeros(longest + 2, np.int64)  # more[c]: segments with at least c cells
    for s in range(S):
        n = ptr[s + 1] - ptr[s]
        key[s] = longest - n
        more[n] += 1
    for c in range(longest - 1, -1, -1):
        more[c] += more[c + 1]
    rank = _counting_pass(np.arange(S), key, longest + 1)
    rows = np.zeros(longest + 1, np.int64)
    for c in range(longest):
        rows[c + 1] = rows[c] + more[c + 1]
    if cells.shape[1] != ptr[S] or mass.shape[0] != S:
        cells = np.empty((3, ptr[S]))
        mass = np.empty(S)
    for r in range(S):
        k0 = ptr[rank[r]]
        total = 0.0
        for c in range(ptr[rank[r] + 1] - k0):
            q = rows[c] + r
            cells[C_LO, q] = lo[k0 + c]
            cells[C_WIDTH, q] = width[k0 + c]
            cells[C_VOL, q] = vol[k0 + c]
            total += fill[k0 + c]
        mass[r] = total
    return cells, rank, rows, mass


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _cell_sums(cells, rows, hr, eps, held, slope, balance):
    """Per rank ``r`` of ``_cell_rows``' layout, at the height ``hr[r]``: ``V_s(h)`` with F's kinks rounded over ``eps``
    (``_smooth_clip``) into ``held``, its derivative ``V_s'(h)`` (``F''``) into ``slope`` and ``V_s(h)`` without the
    rounding (the stopping test's) into ``balance``, in cell volumes.  Each segment's sums run over its cells in their
    order; the inner loop runs across the segments, arithmetic alone, so it vectorises."""
    for r in range(hr.shape[0]):
        held[r] = 0.0
        slope[r] = 0.0
        balance[r] = 0.0
    for c in range(rows.shape[0] - 1):
        b = rows[c]
        for r in range(rows[c + 1] - b):
            q = b + r
            iw = 1.0 / cells[C_WIDTH, q]
            x = (hr[r] - cells[C_LO, q]) * iw
            v, dv = _smooth_clip(x, eps)
            w = cells[C_VOL, q]
            held[r] += w * v
            slope[r] += w * iw * dv
            balance[r] += w * (0.0 if x <= 0.0 else (1.0 if x >= 1.0 else x))


@numba.njit(cache=True)
def _within_span(ptr, lo, width, i, h):
    """Whether height ``h`` lies strictly inside the span of segment ``i``'s cells."""
    a = math.inf
    b = -math.inf
    for k in range(ptr[i], ptr[i + 1]):
        a = min(a, lo[k])
        b = max(b, lo[k] + width[k])
    return a < h < b


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _linearise(h, K, js, jA, jB, jq, pos, ptr, lo, width, cells, rank, rows, mass, gamma, eps, curv, rd, D, Lf, ent,
               diag, bridge_above, y, kty, U, A):
    """Everything a Newton step needs at (h, s, z), and the stopping test there.

    The residuals ``rd = F'(h) - sum G^T z_1`` (F's kinks rounded over ``eps``; ``F''`` in
    curv) and ``rp = s - (gamma, G h)``; each cone's Nesterov-Todd scaling ``(w, eta)``
    (``W = eta [[w0, w1^T], [w1, I + w1 w1^T / (1 + w0)]]``, w0^2 - |w1|^2 = 1) and
    ``lam = W z``; the Newton matrix ``F'' + sum G^T [W^-2]_11 G`` into ``L``, where
    ``[W^-2]_11 = (I + 2 w1 w1^T) / eta^2``, at the flat places ``ent`` and ``diag``
    (``_entries``); ``vr = W^-1 rp``, which both of the iteration's directions use (the
    cones' in ``D``, rows ``RP``, ``VR``, ``SC``, ``LAM``).

    Three loops over the cones: the slopes gathered from the heights into ``U``, the
    cones' arithmetic (``_cone_terms``, vectorised), and the scatter of its results into
    the segments' sums and the matrix (``jA``, ``jB``, ``ent``: ``_cone_indices``); the
    segments' sums over their cells (``_cell_sums`` on the layout ``cells``, ``rank``,
    ``rows``, ``mass`` of ``_cell_rows``, ``A`` (4, S) its scratch: vectorised across the
    segments, each sum in its cells' order), then one loop over the segments.

    The stopping test rides along: the flux of every constraint into ``y`` (``-z_1``
    where its cone is active, else zero, as ``_flux``; ``y``'s quadrants without a
    constraint must hold zeros) and ``measure``'s mass balance, slope excess and friction
    gap of (h, y), ``kty`` (S) its scratch: the same quantities, measured in these passes
    rather than in three more.  Returns (the mean of s . z, mass balance, slope excess,
    friction gap), the last three infinite if any height or flux is not finite.
    """
    for i in range(Lf.shape[0]):
        Lf[i] = 0.0
    S = h.shape[0]
    m = js.shape[0]
    for i in range(S):
        rd[i] = 0.0
        kty[i] = 0.0
    for j in range(m):
        t = js[j]
        U[0, j] = h[t] - h[jA[j]]
        U[1, j] = h[t] - h[jB[j]]
    mu = _cone_terms(U, K, gamma, D)
    # the scatters in loops of their own, one destination each, each destination's sums in the cones' order (what
    # one loop over the cones adds, bit for bit): one loop writing through all their indices ran slower
    finite = True
    gap = 0.0
    for j in range(m):
        y0 = D[OUT + 0, j]
        y1 = D[OUT + 1, j]
        y[js[j], jq[j], 0] = y0
        y[js[j], jq[j], 1] = y1
        finite = finite & math.isfinite(y0) & math.isfinite(y1)
    steepest = 0.0
    for j in range(m):
        steepest = max(steepest, D[OUT + 7, j])
        gap = max(gap, D[OUT + 8, j])
    top = math.sqrt(steepest) - gamma
    for j in range(m):
        cx = D[OUT + 0, j] * K[MA, j]
        cy = D[OUT + 1, j] * K[MB, j]
        kty[js[j]] += cx + cy
        kty[jA[j]] -= cx
        kty[jB[j]] -= cy
    for j in range(m):
        fx = D[OUT + 2, j]
        fy = D[OUT + 3, j]
        rd[js[j]] += fx + fy
        rd[jA[j]] -= fx
        rd[jB[j]] -= fy
    for j in range(m):
        mxx = D[OUT + 4, j]
        myy = D[OUT + 5, j]
        mxy = D[OUT + 6, j]
        Lf[ent[j, 0]] += mxx + 2.0 * mxy + myy
        Lf[ent[j, 1]] += mxx
        Lf[ent[j, 3]] -= mxx + mxy
        Lf[ent[j, 2]] += myy
        Lf[ent[j, 4]] -= mxy + myy
        Lf[ent[j, 5]] += mxy
    for r in range(S):
        A[3, r] = h[rank[r]]
    _cell_sums(cells, rows, A[3], eps, A[0], A[1], A[2])
    stat = 0.0
    for r in range(S):
        i = rank[r]
        hi = h[i]
        finite = finite and math.isfinite(hi)
        d = A[1, r]
        g = A[0, r] - mass[r]
        curv[i] = d
        rd[i] += g
        stat = max(stat, abs(A[2, r] - mass[r] + kty[i]))
        res = rd[i]  # the whole residual F_s' - (K^T z)_s: what the step has to remove
        if d < GAP_CURVATURE and abs(res) > bridge_above and _within_span(ptr, lo, width, i, hi):
            # h sits in a gap between its window's cells (their unit intervals need not meet), where F_s is flat:
            # the Newton matrix takes the curvature whose step alone would carry h across the gap to the kink the
            # residual points to (just past it, into the rounding), so that h leaves the gap there instead of
            # jumping across it or crawling.  The residual with the flux, not F_s' alone: where the flux balances
            # F_s' the height may rest in the gap, and a curvature from F_s' would hold it there so stiffly that the
            # flux took only a part of each step's correction (such solves crawled for tens of iterations)
            below = -math.inf  # the nearest kink below h (a cell's top) and above it (a cell's bottom)
            above = math.inf
            for k in range(ptr[i], ptr[i + 1]):
                if below < lo[k] + width[k] <= hi:
                    below = lo[k] + width[k]
                if hi <= lo[k] < above:
                    above = lo[k]
            reach = (hi - below if res > 0.0 else above - hi) + eps
            d = max(d, abs(res) / reach)
        Lf[diag[pos[i]]] += d + REGULARISATION
    for i in range(S, diag.shape[0]):
        Lf[diag[i]] += 1.0  # the padding of the last tile
    mu /= max(m, 1)
    if not finite:
        return mu, math.inf, math.inf, math.inf
    return mu, stat, max(top, 0.0), gap


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _cone_limit(x0, x1, x2, d0, d1, d2):
    """The largest t in [0, 1] keeping x + t d in the second-order cone (x interior), without branches.

    1 where x + d is inside (the cone is convex); else the first root beyond 0 of
    ``|x + t d|^2 = a t^2 + 2 b t + c`` and of ``x0 + t d0``.  Every case is computed and
    the answer selected, so that a loop of these over the cones vectorises (divisions by
    zero are selected away).
    """
    y0 = x0 + d0
    y1 = x1 + d1
    y2 = x2 + d2
    inside = (y0 > 0.0) & (y0 * y0 - y1 * y1 - y2 * y2 > 0.0)
    a = d0 * d0 - d1 * d1 - d2 * d2
    b = x0 * d0 - x1 * d1 - x2 * d2
    c = x0 * x0 - x1 * x1 - x2 * x2
    axis = -x0 / d0
    best = axis if (d0 < 0.0) & (axis < 1.0) else 1.0
    # a == 0: the one root of 2 b t + c
    linear = -c / (2.0 * b)
    flat = linear if (b < 0.0) & (linear < best) else best
    disc = b * b - a * c
    r = math.sqrt(0.0 if disc < 0.0 else disc)
    q = -(b + (r if b >= 0.0 else -r))
    t1 = q / a
    t2 = c / q
    curved = t1 if (t1 > 0.0) & (t1 < best) else best
    curved = t2 if (q != 0.0) & (t2 > 0.0) & (t2 < curved) else curved
    curved = best if disc < 0.0 else curved
    limit = flat if a == 0.0 else curved
    return 1.0 if inside else limit


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _corrector_rc(D, Ea, sigma_mu, u):
    """The corrector's ``u = lam \\ rc``, ``rc = lam o lam + (W^-1 ds_aff) o (W dz_aff) - sigma mu e``.

    From the predictor's ``v = W^-1 (A dh_aff + rp)`` in ``Ea[WV]``: ``W^-1 ds_aff = -v`` and
    ``W dz_aff = v - lam`` (instead of two scalings a cone).  (The predictor's ``rc`` is
    ``lam o lam``, so its ``u`` is ``lam`` itself.)
    """
    for j in range(D.shape[1]):
        l0 = D[LAM, j]
        l1 = D[LAM + 1, j]
        l2 = D[LAM + 2, j]
        a0 = -Ea[WV, j]
        a1 = -Ea[WV + 1, j]
        a2 = -Ea[WV + 2, j]
        b0 = -a0 - l0
        b1 = -a1 - l1
        b2 = -a2 - l2
        r0 = l0 * l0 + l1 * l1 + l2 * l2 + a0 * b0 + a1 * b1 + a2 * b2 - sigma_mu
        r1 = 2.0 * l0 * l1 + a0 * b1 + b0 * a1
        r2 = 2.0 * l0 * l2 + a0 * b2 + b0 * a2
        # (guarded: lam on its cone's boundary, to round-off, must not stop the run)
        ll = l0 * l0 - l1 * l1 - l2 * l2
        u0 = (l0 * r0 - l1 * r1 - l2 * r2) / (1e-300 if ll < 1e-300 else ll)
        il0 = 1.0 / (1e-300 if l0 < 1e-300 else l0)
        u[0, j] = u0
        u[1, j] = (r1 - u0 * l1) * il0
        u[2, j] = (r2 - u0 * l2) * il0


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _centrality_u(D, E, u, reach, low, high, out):
    """Gondzio's centrality corrector on the cones (Gondzio 1996, for second-order cones as in Colombo and Gondzio
    2008): ``out = u - lam \\ dv``, the ``u`` of a direction aiming at the products ``lam o lam - rc + dv``.

    ``E`` holds a direction made with ``u`` (``_direction``: ``v = W^-1 (A dh + rp)`` in ``E[WV]``).  At the trial
    step ``reach`` along it each cone's scaled slack and dual are ``lam - reach v`` and ``lam + reach (v - u)``
    (``W^-1 ds = -v``, ``W dz = v - u``); ``dv`` moves the two spectral values of their Jordan product,
    ``p0 +- |p_1:2|``, into ``[low, high]`` along the product's own frame (a decrease capped at ``high``, so that a
    cone far above the band does not steer the direction), zero for a cone already inside.  Arithmetic alone, so the
    loop vectorises.
    """
    for j in range(D.shape[1]):
        l0 = D[LAM, j]
        l1 = D[LAM + 1, j]
        l2 = D[LAM + 2, j]
        v0 = E[WV, j]
        v1 = E[WV + 1, j]
        v2 = E[WV + 2, j]
        s0 = l0 - reach * v0
        s1 = l1 - reach * v1
        s2 = l2 - reach * v2
        z0 = l0 + reach * (v0 - u[0, j])
        z1 = l1 + reach * (v1 - u[1, j])
        z2 = l2 + reach * (v2 - u[2, j])
        p0 = s0 * z0 + s1 * z1 + s2 * z2
        p1 = s0 * z1 + z0 * s1
        p2 = s0 * z2 + z0 * s2
        r = math.sqrt(p1 * p1 + p2 * p2)
        e1 = p0 + r
        e2 = p0 - r
        d1 = low - e1 if e1 < low else (high - e1 if e1 > high else 0.0)
        d2 = low - e2 if e2 < low else (high - e2 if e2 > high else 0.0)
        d1 = -high if d1 < -high else d1
        d2 = -high if d2 < -high else d2
        dv0 = 0.5 * (d1 + d2)
        q = 0.5 * (d1 - d2) / (1e-300 if r < 1e-300 else r)
        dv1 = q * p1
        dv2 = q * p2
        # (guarded as in _corrector_rc)
        ll = l0 * l0 - l1 * l1 - l2 * l2
        w0 = (l0 * dv0 - l1 * dv1 - l2 * dv2) / (1e-300 if ll < 1e-300 else ll)
        il0 = 1.0 / (1e-300 if l0 < 1e-300 else l0)
        out[0, j] = u[0, j] - w0
        out[1, j] = u[1, j] - (dv1 - w0 * l1) * il0
        out[2, j] = u[2, j] - (dv2 - w0 * l2) * il0


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _rhs_terms(D, u, K, T):
    """The cones' share of the direction's right-hand side, ``W^-1 (W^-1 rp - u)`` on each difference, into ``T``
    (2, m); zero on a missing difference.  Arithmetic alone, so the loop vectorises."""
    for j in range(D.shape[1]):
        v0 = D[VR, j] - u[0, j]
        v1 = D[VR + 1, j] - u[1, j]
        v2 = D[VR + 2, j] - u[2, j]
        w1 = D[SC + 1, j]
        w2 = D[SC + 2, j]
        e = D[SC + 5, j]
        k = v0 - (w1 * v1 + w2 * v2) * D[SC + 4, j]
        T[0, j] = (v1 - k * w1) * e if K[MA, j] > 0.0 else 0.0
        T[1, j] = (v2 - k * w2) * e if K[MB, j] > 0.0 else 0.0


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _cone_steps(D, u, K, T, E):
    """From the slopes' change ``T = -G dh`` (2, m), into ``E``: each cone's ``v = W^-1 (A dh + rp)``, ``dz = W^-1
    (v - u)``, ``ds = -rp - A dh`` and the longest step in [0, 1] that keeps its s and z in their cones
    (``_cone_limit``).  Arithmetic alone, two arrays read and two written, so the loop vectorises."""
    for j in range(D.shape[1]):
        e1 = T[0, j]
        e2 = T[1, j]
        w0 = D[SC, j]
        w1 = D[SC + 1, j]
        w2 = D[SC + 2, j]
        k1 = D[SC + 4, j]
        ie = D[SC + 5, j]
        r0 = D[RP, j]
        r1 = D[RP + 1, j] + e1
        r2 = D[RP + 2, j] + e2
        k = r0 - (w1 * r1 + w2 * r2) * k1
        v0 = (w0 * r0 - w1 * r1 - w2 * r2) * ie
        v1 = (r1 - k * w1) * ie
        v2 = (r2 - k * w2) * ie
        E[WV, j] = v0
        E[WV + 1, j] = v1
        E[WV + 2, j] = v2
        p0 = v0 - u[0, j]
        p1 = v1 - u[1, j]
        p2 = v2 - u[2, j]
        k = p0 - (w1 * p1 + w2 * p2) * k1
        d0 = (w0 * p0 - w1 * p1 - w2 * p2) * ie
        d1 = (p1 - k * w1) * ie
        d2 = (p2 - k * w2) * ie
        E[DZ, j] = d0
        E[DZ + 1, j] = d1
        E[DZ + 2, j] = d2
        f0 = -r0
        f1 = -r1
        f2 = -r2
        E[DS, j] = f0
        E[DS + 1, j] = f1
        E[DS + 2, j] = f2
        ls = _cone_limit(K[S0, j], K[S0 + 1, j], K[S0 + 2, j], f0, f1, f2)
        lz = _cone_limit(K[Z0, j], K[Z0 + 1, j], K[Z0 + 2, j], d0, d1, d2)
        E[LIMIT, j] = ls if ls < lz else lz


@numba.njit(cache=True, fastmath=FAST, error_model="numpy")
def _direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh, u, E, T, dissection, Lf, c0, rptr,
               rows, width, base):
    """A Newton step for ``lam o (W dz + W^-1 ds) = -rc``, ``ds = -rp - A dh`` (A h = (0, -G h)), ``u = lam \\ rc``.

    Returns the longest step that keeps s and z in their cones.

    ``(F'' + A^T W^-2 A) dh = -rd - A^T W^-1 (W^-1 rp - u)`` and
    ``dz = W^-1 (W^-1 (A dh + rp) - u)``; ``v = W^-1 (A dh + rp)`` is left in ``E[WV]``,
    from which the corrector's ``u`` is made (``_corrector_rc``).  One function for both
    directions (``u`` is ``lam`` for the predictor), so it is compiled once.  The cones'
    arithmetic runs in loops of its own (``_rhs_terms``, ``_cone_steps``: vectorised), the
    gathers and scatters through the segments in loops of theirs; ``T`` (2, m) is scratch.  The
    matrix's factor is the band's (``L``, ``P``, ``first``, ``inv``) or the supernodal one in
    ``Lf`` where ``dissection`` is not None (``c0`` to ``base``: the
    dissection plan's, ``inv`` scratch; ``None`` is told apart at compile time, so the band's
    path compiles without the other).
    """
    for i in range(rhs.shape[0]):
        rhs[i] = 0.0
    for i in range(rd.shape[0]):
        rhs[pos[i]] = -rd[i]
    _rhs_terms(D, u, K, T)
    for j in range(js.shape[0]):
        fx = T[0, j]
        fy = T[1, j]
        rhs[pjs[j]] += fx + fy
        rhs[pjA[j]] -= fx
        rhs[pjB[j]] -= fy
    if dissection is None:
        band_solve(L, P, first, inv, rhs)
    else:
        ND.supernodal_solve(Lf, c0, rptr, rows, width, base, rhs, inv)
    for i in range(dh.shape[0]):
        dh[i] = rhs[pos[i]]
    for j in range(js.shape[0]):
        t = js[j]
        T[0, j] = dh[jA[j]] - dh[t]
        T[1, j] = dh[jB[j]] - dh[t]
    _cone_steps(D, u, K, T, E)
    step = 1.0
    for j in range(js.shape[0]):
        step = min(step, E[LIMIT, j])
    return step


@numba.njit(cache=True, fastmath=FAST)
def _take_lam(u, D):
    """``u = lam`` (the predictor's), as a loop (see ``_assign``)."""
    for r in range(3):
        for j in range(u.shape[1]):
            u[r, j] = D[LAM + r, j]


@numba.njit(cache=True, fastmath=FAST)
def _advance(K, E, step):
    """``s += step ds``, ``z += step dz``, as a loop (see ``_assign``)."""
    for r in range(3):
        for j in range(K.shape[1]):
            K[S0 + r, j] += step * E[DS + r, j]
            K[Z0 + r, j] += step * E[DZ + r, j]


@numba.njit(cache=True, fastmath=FAST)
def _complementarity(K, E, step):
    """``sum (s + step ds) . (z + step dz)`` over the cones."""
    total = 0.0
    for r in range(3):
        for j in range(K.shape[1]):
            total += (K[S0 + r, j] + step * E[DS + r, j]) * (K[Z0 + r, j] + step * E[DZ + r, j])
    return total


@numba.njit(cache=True)
def _recentre(K, gamma):
    """Every cone's slack and dual moved ``RECENTRE * START`` along its axis (see ``interior_point``); returns the mean
    complementarity there."""
    m = K.shape[1]
    mu = 0.0
    for j in range(m):
        K[S0, j] += RECENTRE * START * gamma
        K[Z0, j] += RECENTRE * START
        for r in range(3):
            mu += K[S0 + r, j] * K[Z0 + r, j]
    return mu / m


@numba.njit(cache=True)
def _finite(h, y):
    """Whether every entry of ``h`` (1-D) and ``y`` (3-D) is finite, as loops: ``np.isfinite(a).all()`` compiles a
    ufunc and a reduction for each kind of array."""
    for i in range(h.shape[0]):
        if not math.isfinite(h[i]):
            return False
    for i in range(y.shape[0]):
        for k in range(y.shape[1]):
            for r in range(y.shape[2]):
                if not math.isfinite(y[i, k, r]):
                    return False
    return True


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
def _flux(js, jq, K, y):
    """The flux down every quadrant: ``-z_1`` where its cone is active (``z_0`` above the slope's slack), else zero."""
    _zero3(y)
    for j in range(js.shape[0]):
        if K[Z0, j] > K[S0, j] - math.sqrt(K[S0 + 1, j] ** 2 + K[S0 + 2, j] ** 2):
            y[js[j], jq[j], 0] = -K[Z0 + 1, j]
            y[js[j], jq[j], 1] = -K[Z0 + 2, j]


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
        stat = max(stat, abs(segment_balance(h[s], s, ptr, lo, width, vol, fill) + kty[s]))
    if not _finite(h, y):
        return math.inf, math.inf, math.inf
    return stat, max(top, 0.0), gap


@numba.njit(cache=True)
def interior_point(h, y, ptr, lo, width, vol, fill, nbr, gamma, tol_mass, tol_slope, max_iterations, out, cones,
                   order, scratch, dissection=None):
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
    took tens of short steps, some the whole budget.  A warm start whose mass balance is
    off by more than ``RECENTRE_MASS * tol_mass`` is recentred at once, without that trial.

    ``order`` carries what depends on ``nbr`` alone from one solve to the next with the
    same ``nbr``: a plan (``plan_size(nbr)`` integers, -1 until made: the constraints, the
    matrix's order and band, its envelope, the assembly's places and the cones' indices,
    made on the first iteration and read by later solves).  One kind of ``order`` only, so
    that the iteration compiles once.
    ``scratch`` (float64, 1-D) holds the iteration's arrays where it is long enough
    (``_scratch_size``; ``order[3]`` receives the length this solve needed), else
    they are made: a solve that reuses the last one's memory saves the system the fresh
    pages (empty: always made).
    ``dissection``: None for a band plan (``plan_size``), True for a dissection plan
    (``dissection_plan``: the supernodal factorisation in a nested-dissection order).  None
    is told apart at compile time: the band's iteration compiles without the other's kernels.
    """
    S = h.shape[0]
    tol_gap = tol_mass * tol_slope
    h_start = h.copy()
    y_start = y.copy()
    planned = order[0] > 0
    if planned:
        js, ja, jb, jq = _plan_parts(order, S, order[1])[:4]
    else:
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
        NB = (S + TILE - 1) // TILE
        # a plan (plan_size): made here on its first use, handed back by later solves with the same nbr
        if not planned:
            _make_plan(order, nbr, js, ja, jb, jq)
        P = order[2]
        dissected = order[KIND] == DISSECTION
        nrows, ncols = _factor_shape(order, S)
        need = _scratch_size(S, m, nrows * ncols, ptr[S])
        order[3] = need
        # the cones' arrays by fields, x[row, j] (structure of arrays: the kernels' loops over j vectorise)
        K, D, E, Ea, u, u2, U, L, Lf, inv, rhs, curv, rd, kty, dh, dh2, A, C, M = _carve(
            scratch if scratch.shape[0] >= need else np.empty(need), S, m, nrows, ncols, ptr[S])
        js, ja, jb, jq, pos, first, ent, diag, jA, jB, pjs, pjA, pjB = _plan_parts(order, S, m)
        if dissection is None:
            if dissected:
                raise ValueError("a dissection plan needs interior_point's dissection=True")
            # the band's iteration reads none of the dissection's parts: empty views of the same type, so that
            # _dissection_parts is not compiled for it
            c0 = rptr = brows = bwidth = base = sptr = relptr = rel = order[0:0]
            seg = order[0:0].reshape((0, 3))
        else:
            c0, rptr, brows, bwidth, base, sptr, seg, relptr, rel, ndiag = _dissection_parts(order, S, m)
            if dissected:
                diag = ndiag
        _neighbour_masks(ja, jb, K)
        cells, rank, rows, mass = _cell_rows(ptr, lo, width, vol, fill, C, M)
        mu = 0.0
        for j in range(m):
            t = js[j]
            a = ja[j]
            b = jb[j]
            ux = h[t] - h[a] if a >= 0 else 0.0
            uy = h[t] - h[b] if b >= 0 else 0.0
            fx = y[t, jq[j], 0] if a >= 0 else 0.0
            fy = y[t, jq[j], 1] if b >= 0 else 0.0
            K[S0, j] = max(gamma, math.sqrt(ux * ux + uy * uy)) + START * gamma
            K[S0 + 1, j] = ux
            K[S0 + 2, j] = uy
            K[Z0, j] = START + math.sqrt(fx * fx + fy * fy)
            K[Z0 + 1, j] = -fx
            K[Z0 + 2, j] = -fy
            mu += K[S0, j] * K[Z0, j] + K[S0 + 1, j] * K[Z0 + 1, j] + K[S0 + 2, j] * K[Z0 + 2, j]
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
                        K[S0 + r, j] = cones[j, r]
                        K[Z0 + r, j] = cones[j, 3 + r]
                        mu += K[S0 + r, j] * K[Z0 + r, j]
        mu /= m
        if warm and stat > RECENTRE_MASS * tol_mass:
            mu = _recentre(K, gamma)
            warm = False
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
            mu, stat, top, gap = _linearise(h, K, js, jA, jB, jq, pos, ptr, lo, width, cells, rank, rows, mass, gamma,
                                            eps, curv, rd, D, Lf, ent, diag, tol_mass, y, kty, U, A)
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
            if dissection is None:
                factored = band_cholesky(L, P, first, inv)
            else:
                factored = ND.supernodal_cholesky(Lf, c0, rptr, brows, bwidth, base, sptr, seg, relptr, rel)
            if not factored:
                _flux(js, jq, K, y)
                stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
                break
            # predictor: the affine step; corrector: centred by sigma = (mu_aff / mu)^3, with the second-order term
            _take_lam(u, D)
            step = _direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh, u, Ea, U,
                              dissection, Lf, c0, rptr, brows, bwidth, base)
            if warm and it == 0 and step < RECENTRE_BELOW:
                # the warm cones are too near their boundaries for this problem (the final solve's columns differ
                # from the loose solve's): each slack and dual moved RECENTRE * START along its cone's axis, and the
                # iteration linearised again there
                mu = _recentre(K, gamma)
                warm = False
                it += 1
                continue
            mu_aff = _complementarity(K, Ea, step)
            sigma = (mu_aff / m / mu) ** 3
            # the complementarity need not go far below the friction gap's tolerance: at mu ~ 1e-15 the cones'
            # weights outgrow double precision and the factor fails
            sigma = max(sigma, 1e-3 * tol_gap / mu)
            _corrector_rc(D, Ea, sigma * mu, u)
            full = _direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh, u, E, U,
                              dissection, Lf, c0, rptr, brows, bwidth, base)
            # centrality correctors: each aims the cones a trial step further along the direction at products within
            # a band about sigma mu, and is taken where it lengthens the step (the predictor's Ea is free now: the
            # trial directions go there, and a direction taken swaps places with the last one)
            Eb = Ea
            for _ in range(CORRECTORS):
                if full >= 1.0:
                    break
                _centrality_u(D, E, u, min(1.0, full + CORRECTOR_REACH), sigma * mu / CORRECTOR_BETA,
                              CORRECTOR_BETA * sigma * mu, u2)
                trial = _direction(pos, js, jA, jB, pjs, pjA, pjB, K, D, rd, L, P, first, inv, rhs, dh2, u2, Eb, U,
                                   dissection, Lf, c0, rptr, brows, bwidth, base)
                if trial < CORRECTOR_GAIN * full:
                    break
                full = trial
                E, Eb = Eb, E
                dh, dh2 = dh2, dh
                u, u2 = u2, u
            Ea = Eb  # the buffer not holding the direction taken
            step = TO_BOUNDARY * full
            reach = 0.0
            for i in range(S):
                reach = max(reach, abs(dh[i]))
            if step * reach > MAX_MOVE:
                step = MAX_MOVE / reach
            if since >= STALL:
                step *= 0.5 ** (1 + (since - STALL) % 4)
            for i in range(S):
                h[i] += step * dh[i]
            _advance(K, E, step)
            it += 1
        kept = np.empty((m, 6))
        for j in range(m):
            for r in range(3):
                kept[j, r] = K[S0 + r, j]
                kept[j, 3 + r] = K[Z0 + r, j]
        if not converged and best < max(stat / tol_mass, top / tol_slope, gap / tol_gap):
            _assign(h, h_best)
            _assign3(y, y_best)
            kept = np.empty((0, 6))  # the cones of the last iterate, not of this one
            stat, top, gap = measure(h, y, ptr, lo, width, vol, fill, nbr, gamma)
    else:
        kept = np.empty((0, 6))
    finite = _finite(h, y)
    for j in range(kept.shape[0]):
        for r in range(6):
            finite = finite and math.isfinite(kept[j, r])
    if not finite:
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
